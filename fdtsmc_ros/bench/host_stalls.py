"""Host stall probe: a process beside a run that records when the host stopped it.

    python -m fdtsmc_ros.bench.host_stalls OUT [--threshold 0.02] [--period 0.002]

It sleeps ``period`` at a time on CLOCK_MONOTONIC (shared by every process on the host) and
appends ``start end`` (monotonic seconds) to OUT whenever one sleep took longer than
``threshold``: an interval in which a process at the probe's priority could not run (the VM
paused, or the two cores taken). The test suite's conftest.py starts it for the ``ros`` tier
and reads OUT to decide whether a failing test overlapped a measured stall
(docs/design/testing.md); ``fdtsmc bench`` runs one at the loop's priority beside each rig
rehearsal and reports the longest stall beside the chain's maximum (``worst_stall_us``).
It exits when its parent does, and after ``--lifetime`` seconds in any case.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
from pathlib import Path
import sys
import time

# A stall shorter than this is ordinary scheduling jitter: the tightest wall-clock bound the
# ros tier asserts is 20 ms (a 50 ms watchdog, a 20 ms tick bound), so 20 ms is the shortest
# stall that can by itself fail one of them.
THRESHOLD_S = 0.02
PERIOD_S = 0.002
READY = 'ready'


@dataclass(frozen=True)
class Stall:
    start: float
    end: float

    @property
    def length(self) -> float:
        return self.end - self.start

    def overlaps(self, t0: float, t1: float) -> bool:
        return self.start < t1 and self.end > t0


def is_ready(path: Path) -> bool:
    """Whether the probe at OUT has started measuring."""
    try:
        return path.read_text(encoding='ascii').startswith(READY)
    except FileNotFoundError:
        return False


def read_stalls(path: Path) -> list[Stall]:
    """The stalls OUT holds so far (a line being written is skipped)."""
    out: list[Stall] = []
    try:
        text = path.read_text(encoding='ascii')
    except FileNotFoundError:
        return out
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2:
            try:
                out.append(Stall(float(parts[0]), float(parts[1])))
            except ValueError:
                continue
    return out


def worst_overrun(stalls: list[Stall], period: float) -> float:
    """The longest time the probe was kept from running beyond its own sleep, s (0 if none)."""
    return max((s.length - period for s in stalls), default=0.0)


def run(out: Path, threshold: float, period: float, lifetime: float, parent: int) -> int:
    end_of_life = time.monotonic() + lifetime
    last = time.monotonic()
    with out.open('a', encoding='ascii') as f:
        f.write(f'{READY}\n')  # conftest.py waits for this: the loop is measuring from here
        f.flush()
        while last < end_of_life:
            time.sleep(period)
            now = time.monotonic()
            if now - last > threshold:
                f.write(f'{last:.6f} {now:.6f}\n')
                f.flush()
            last = now
            if os.getppid() != parent:
                return 0
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('out', type=Path)
    ap.add_argument('--threshold', type=float, default=THRESHOLD_S)
    ap.add_argument('--period', type=float, default=PERIOD_S)
    ap.add_argument('--lifetime', type=float, default=4 * 3600.0)
    ap.add_argument('--parent', type=int, default=os.getppid())
    a = ap.parse_args(argv)
    return run(a.out, a.threshold, a.period, a.lifetime, a.parent)


if __name__ == '__main__':
    sys.exit(main())
