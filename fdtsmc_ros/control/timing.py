"""A fixed-rate loop on absolute deadlines, for control and physics threads.

rclpy's ``create_timer`` wakes through the executor and drifts with its load (its p99
period error against this loop's: docs/results/benchmarks.md). This loop sleeps to just before
an absolute deadline and spins the last ``spin_s`` seconds, so the period does not
accumulate error; missed deadlines are counted and skipped, never bunched up.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import sys
import threading
import time

import numpy as np

SWITCH_INTERVAL_S = 1e-4


class PeriodStats:
    """Ring buffer of measured periods; percentiles of |period - nominal| in seconds."""

    def __init__(self, size: int = 10000) -> None:
        self._buf = np.zeros(size)
        self._n = 0
        self.overruns = 0

    def add(self, period: float) -> None:
        self._buf[self._n % self._buf.size] = period
        self._n += 1

    def periods(self) -> np.ndarray:
        out: np.ndarray = self._buf[: min(self._n, self._buf.size)].copy()
        return out

    def summary(self, nominal: float) -> dict[str, float]:
        p = self.periods()
        err = percentile_summary(np.abs(p - nominal) * 1e6, '_us')
        out = {'n': err.pop('n'), **err, 'mean_period_s': float(p.mean()) if p.size else math.nan}
        if p.size:
            out['overruns'] = self.overruns
        return out


def percentile_summary(values: np.ndarray, suffix: str = '') -> dict[str, float]:
    """p50, p99 and max of a sample (NaN when it is empty) and its size n.

    One summary of a spread of times, shared by the loop's period error, the bench's latencies
    and the rig's CAN-log latency; ``suffix`` names the unit in the keys (``'_us'``).
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {
            f'p50{suffix}': math.nan,
            f'p99{suffix}': math.nan,
            f'max{suffix}': math.nan,
            'n': 0,
        }
    return {
        f'p50{suffix}': float(np.percentile(v, 50)),
        f'p99{suffix}': float(np.percentile(v, 99)),
        f'max{suffix}': float(v.max()),
        'n': int(v.size),
    }


class FixedRateLoop:
    """Call ``step(now)`` every 1/rate seconds from a daemon thread until ``stop()``."""

    def __init__(
        self,
        rate_hz: float,
        step: Callable[[float], None],
        spin_s: float = 2e-4,
        name: str = 'fixed-rate-loop',
    ) -> None:
        self.period = 1.0 / rate_hz
        self.spin_s = spin_s
        self.stats = PeriodStats()
        self._step = step
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.error: BaseException | None = None

    def set_rate(self, rate_hz: float) -> None:
        """Takes effect from the next deadline."""
        self.period = 1.0 / rate_hz

    def start(self) -> None:
        """Run in a daemon thread (tests, tools); nodes use ``run_here`` instead."""
        # The loop thread must get the GIL back within microseconds of its deadline; with
        # CPython's default 5 ms switch interval another thread can hold it that long.
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._thread.start()

    def run_here(self, idle: Callable[[float], object], should_stop: Callable[[], bool]) -> None:
        """Run in the calling thread, calling ``idle(seconds)`` while waiting for a deadline.

        A node passes its executor's ``spin_once``: callbacks run in the gaps between
        ticks, in the same thread, so the tick never waits for the GIL (measured: a loop
        thread beside an executor thread had a p99 period error of about 2 ms at 1 kHz).
        Exceptions from ``step`` propagate to the caller, which fails safe.
        """
        self._loop(idle, should_stop)

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        try:
            self._loop(self._stop.wait, self._stop.is_set)
        except BaseException as exc:  # surfaced by the owner, which decides to fail safe
            self.error = exc

    def _loop(self, idle: Callable[[float], object], should_stop: Callable[[], bool]) -> None:
        clock = time.perf_counter
        deadline = clock()
        last = None
        while not should_stop() and not self._stop.is_set():
            now = clock()
            if last is not None:
                self.stats.add(now - last)
            last = now
            self._step(now)
            deadline += self.period
            now = clock()
            if now > deadline:  # overrun: skip the missed deadlines
                missed = int((now - deadline) / self.period) + 1
                self.stats.overruns += missed
                deadline += missed * self.period
            # Idle (callbacks may run) until just before the deadline, then spin to it.
            while (remaining := deadline - clock() - self.spin_s) > 0:
                idle(remaining)
            while clock() < deadline:
                pass
