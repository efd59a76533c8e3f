"""Regenerate the sample bags in ``bags/``: ``python -m fdtsmc_ros.bag.samples --out bags/``.

Starts recorder, controller and sim as separate processes (``python -m
fdtsmc_ros.nodes.<x>_node --ros-args --params-file config/cartpole_sim.yaml``), in that
order, and only starts the sim once the recorder has subscribed to the controller's topics.
The sim holds x0 until both the controller and the recorder listen to ``/joint_states``
(``wait_for_subscribers:=2``), so the bag holds every sample the controller used after the
release: that is what lets ``fdtsmc bag replay-controller`` reproduce the effort bit for bit.
Run it inside the private network namespace (README, "Bags"). No rclpy import here.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile
import time

from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.runs.procs import Child, start_node

SAMPLES = {
    # name: (params file, seconds after the sim starts)
    'cartpole_sim': ('cartpole_sim', 4.0),
}


def _wait_for(child: Child, text: str, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        child.log.flush()
        if all(t in child.log_path.read_text() for t in text.split('|')):
            return True
        if not child.alive():
            return False
        time.sleep(0.05)
    return False


def record(bag: Path, params: Path, seconds: float, logs: Path) -> None:
    """One sim run recorded to ``bag``; RuntimeError with the node's log tail if it fails."""
    base = ['--params-file', str(params)]
    children: list[Child] = []
    try:
        rec = start_node('recorder_node', base + ['-p', f'output:={bag}'], logs)
        children.append(rec)
        ctl = start_node('controller_node', base, logs)
        children.append(ctl)
        if not _wait_for(
            rec, 'recording /fdtsmc_controller/status|recording /effort_controller/commands', 30.0
        ):
            raise RuntimeError(f'recorder did not see the controller:\n{rec.tail()}')
        sim = start_node('sim_node', base + ['-p', 'wait_for_subscribers:=2'], logs)
        children.append(sim)
        if not _wait_for(sim, 'released from x0', 30.0):
            raise RuntimeError(f'sim was never released:\n{sim.tail()}')
        time.sleep(seconds)
    finally:
        # Controller first (its zero command gets recorded), recorder last.
        for child in sorted(
            children, key=lambda c: ['controller_node', 'sim_node', 'recorder_node'].index(c.name)
        ):
            code = child.stop()
            if code not in (0, None):
                print(f'warning: {child.name} exited with {code}: {child.tail()}', file=sys.stderr)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    parser.add_argument('--out', default='bags', help='directory for the sample bags (bags/)')
    parser.add_argument('--only', choices=sorted(SAMPLES), help='regenerate just this one')
    parser.add_argument(
        '--seconds',
        type=float,
        default=None,
        help='closed-loop seconds after the release (default per sample: 4)',
    )


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from fdtsmc_ros.bag.info import info_text

    for name, (params, seconds) in SAMPLES.items():
        if args.only and name != args.only:
            continue
        target = out / name
        with tempfile.TemporaryDirectory(prefix='fdtsmc-sample-') as tmp:
            bag = Path(tmp) / name
            try:
                record(bag, config_file(params), args.seconds or seconds, Path(tmp) / 'logs')
            except RuntimeError as exc:
                print(f'error: {name}: {exc}', file=sys.stderr)
                return 1
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(bag, target)
        print(f'{target}:{info_text(target)}')
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.bag.samples', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
