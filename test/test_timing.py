"""The fixed-rate loop, its phase shift, and the phase error that locks ticks to samples."""
from __future__ import annotations

import time

import numpy as np
import pytest

from fdtsmc_ros.core.supervisor import phase_error
from fdtsmc_ros.core.timing import FixedRateLoop, PeriodStats


def test_phase_error_wraps_to_half_a_period():
    assert phase_error(0.0005, 0.001, 0.00015) == pytest.approx(0.00035)
    assert phase_error(0.0009, 0.001, 0.00015) == pytest.approx(-0.00025)  # early for the next
    assert phase_error(0.00015, 0.001, 0.00015) == pytest.approx(0.0)
    assert phase_error(0.0004, 0.0, 0.00015) == 0.0


def test_loop_keeps_its_rate_and_counts_periods():
    ticks: list[float] = []
    loop = FixedRateLoop(200.0, ticks.append, spin_s=2e-4)
    loop.start()
    time.sleep(1.0)
    loop.stop()
    assert 150 <= len(ticks) <= 202
    # Absolute deadlines: ticks stay on the grid t0 + k T (overruns skip whole periods).
    phase = (np.array(ticks) - ticks[0]) / 0.005
    assert np.median(np.abs(phase - np.round(phase))) < 0.05
    assert loop.stats.summary(0.005)['n'] == len(ticks) - 1


def test_shift_moves_phase_not_rate():
    ticks: list[float] = []
    loop = FixedRateLoop(100.0, ticks.append, spin_s=2e-4)
    loop.start()
    time.sleep(0.3)
    loop.shift(-0.5)          # clamped to a tenth of the period
    time.sleep(0.3)
    loop.stop()
    t = np.array(ticks)
    phase = ((t - t[0]) / 0.01) % 1.0
    late = phase[len(phase) // 2 + 3:]   # well after the shift
    assert np.median(np.abs(late - 0.9)) < 0.05   # 1 ms earlier on a 10 ms grid
    assert float(np.median(np.diff(t))) == pytest.approx(0.01, abs=5e-4)


def test_loop_error_is_kept_for_the_owner():
    def boom(now: float) -> None:
        raise RuntimeError('law blew up')
    loop = FixedRateLoop(100.0, boom)
    loop.start()
    time.sleep(0.1)
    assert not loop.running and isinstance(loop.error, RuntimeError)


def test_period_stats_percentiles():
    s = PeriodStats(size=4)
    for p in (0.001, 0.0011, 0.0009, 0.002, 0.001):
        s.add(p)
    summary = s.summary(0.001)
    assert summary['n'] == 4 and summary['max_us'] == pytest.approx(1000.0)
