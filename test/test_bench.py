"""``fdtsmc bench --quick`` runs and writes the documented keys with values that can be right.

Speed goals live in the bench's table (docs/results/benchmarks.md), never in tests, so a busy
machine cannot fail the suite; what is checked holds on any machine: percentiles in order,
no loop faster than its rate, CPU fractions a loop can have, positive tick costs.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

KEYS = (
    'latency_us.p50',
    'latency_us.p99',
    'latency_us.dds_floor.p50',
    'latency_us.dds_floor.p99',
    'loop.period_err_p99_us',
    'loop.rclpy_timer_period_err_p99_us',
    'controller_cpu_fraction',
    'rig_latency_us.p99',
    'tick_costs.sim_publish_message_us',
    'tick_costs.sim_publish_cdr_bytes_us',
)


def _has(d: dict, dotted: str) -> bool:
    for key in dotted.split('.'):
        if not isinstance(d, dict) or key not in d:
            return False
        d = d[key]
    return True


def _number_or_null(d: dict, dotted: str):
    for key in dotted.split('.'):
        d = d[key]
    assert d is None or isinstance(d, (int, float)), (dotted, d)
    return d


def test_bench_quick_writes_the_documented_keys(tmp_path: Path):
    out = tmp_path / 'bench.json'
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'bench', '--quick', '--json', str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,
    )  # any directory: no source tree
    assert res.returncode == 0, res.stdout + res.stderr
    r = json.loads(out.read_text())  # strict JSON (no NaN)
    for key in KEYS:
        assert _has(r, key), (key, sorted(r))
        _number_or_null(r, key)
    for law in ('FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC', 'LQR'):
        assert r['controller_step_us'][law] > 0
    cp = r['catch_predict_us']  # 2 s at 200 Hz: 400 steps at most
    assert cp['steps'] == 400 and 0 < cp['p50'] <= cp['p99'] <= cp['max'] and cp['n'] == 200
    assert r['loop']['rate_hz'] == 1000.0 and r['loop']['mode'] == 'sample'
    modes = r['loop']['by_rate'][0]['by_mode']
    assert sorted(modes) == ['deadline', 'rclpy', 'sample']  # every mode in one run
    rate = r['loop']['by_rate'][0]['rate_hz']
    for mode, run in modes.items():
        # No loop ticks faster than its rate, or uses more than its two threads' worth of
        # CPU, on any machine; how far below the rate a busy host holds it is the bench's
        # figure (a timed bound here would fail on a loaded host).
        assert 0.0 < run['ticks_per_s'] < 1.5 * rate, (mode, run)
        assert run['cpu_fraction'] is None or 0.0 < run['cpu_fraction'] <= 2.0, (mode, run)
    # Percentiles in order wherever both were measured.
    for head in ('latency_us', 'latency_us.dds_floor', 'rig_latency_us'):
        got = r
        for key in head.split('.'):
            got = got[key]
        if got.get('p50') is not None and got.get('p99') is not None:
            assert 0.0 < got['p50'] <= got['p99'], (head, got)
    assert r['latency_us']['p50'] is not None and r['latency_us']['p50'] > 0.0
    if r['controller_cpu_fraction'] is not None:
        assert 0.0 < r['controller_cpu_fraction'] <= 2.0
    for key in ('sim_publish_message_us', 'sim_publish_cdr_bytes_us'):
        assert r['tick_costs'][key] > 0.0, r['tick_costs']
    assert [b['rate_hz'] for b in r['loop']['by_rate'][:2]] == [1000.0, 500.0]
    if r['rig_latency_us']['p99'] is None:
        assert r['rig_latency_us']['why_null']  # says why
    # the rig rehearsals: two processes, composed as the rig launch runs it (pinned),
    # composed with SCHED_FIFO alone; each says how it was scheduled
    for key, scheduling in (
        ('rig_latency_us', 'fifo'),
        ('rig_latency_composed_us', 'pinned'),
        ('rig_latency_composed_unpinned_us', 'fifo'),
    ):
        rig = r[key]
        if rig.get('max') is None:
            continue
        assert rig['scheduling'] == scheduling and rig['hil_exit'] == 0, rig
        granted = rig['loop_scheduling']  # what each loop process ran at, as hil saw it
        assert isinstance(granted, dict) and set(granted) == {'bridge', 'controller'}, rig
        assert 0.0 < rig['p50'] <= rig['p99'] <= rig['max'] and rig['n'] > 0, rig
        # the probe beside the run: no sleep over its 1 ms threshold reads 0, any one at
        # least the threshold less its 0.5 ms sleep
        stalls, worst = rig['stalls_over_threshold'], rig['worst_stall_us']
        assert isinstance(stalls, int) and stalls >= 0, rig  # the probe measured the run
        # the file's stamps have 1 us resolution
        assert worst == 0.0 if stalls == 0 else worst >= 500.0 - 1.0, rig
        assert f'{key}.worst_stall_us' in res.stdout
    assert 'bag_writer' in r and 'recorder' in r and 'can' in r
    assert 'ratio latency p99 / floor p99' in res.stdout  # the printed table
    assert 'rig_latency_composed_unpinned_us.p99 / can.rtt_p99' in res.stdout
