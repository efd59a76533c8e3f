"""``fdtsmc bench [--quick] [--json FILE]``: runs the harness in the source tree's ``bench/``."""
from __future__ import annotations

import argparse
import sys

from fdtsmc_ros.resources import SOURCE_ROOT


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--quick', action='store_true', help='short runs (about a minute)')
    p.add_argument('--json', default=None, metavar='FILE', help='also write the figures here')
    p.add_argument('--no-ros', action='store_true', help='skip the ROS 2 loop, latency and '
                   'recorder figures')
    p.add_argument('--rt-priority', type=int, default=0, metavar='N',
                   help='run the controller SCHED_FIFO at N in the loop figures (needs root)')


def run(args: argparse.Namespace) -> int:
    if not (SOURCE_ROOT / 'bench' / 'harness.py').is_file():
        print('error: fdtsmc bench runs from a source checkout (bench/ not found)',
              file=sys.stderr)
        return 2
    if str(SOURCE_ROOT) not in sys.path:
        sys.path.insert(0, str(SOURCE_ROOT))
    from bench.harness import main
    return main(quick=args.quick, json_path=args.json, ros=not args.no_ros, rt=args.rt_priority)
