"""``fdtsmc bench --quick`` runs and writes a valid file (figures are for bench/, not tests)."""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys


def test_bench_quick_writes_the_documented_shape(tmp_path: Path):
    out = tmp_path / 'bench.json'
    res = subprocess.run([sys.executable, '-m', 'fdtsmc_ros.cli', 'bench', '--quick', '--json',
                          str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    r = json.loads(out.read_text())
    for law in ('FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC', 'LQR'):
        assert r['controller_step_us'][law] > 0
    assert r['loop']['rate_hz'] == 1000.0
    assert r['loop']['period_err_p99_us'] > 0 and r['loop']['rclpy_timer_period_err_p99_us'] > 0
    assert r['latency_us']['p99'] >= r['latency_us']['p50'] > 0
    assert r['sim_realtime_factor'] > 0 and r['batch_rollout_steps_per_s'] > 0
    assert r['recorder']['msgs_per_s'] > 0 and r['recorder']['dropped'] >= 0
    assert r['recorder']['sent'] == r['recorder']['recorded'] + r['recorder']['dropped']
    assert r['can']['frames_per_s'] > 0
    assert 'controller_step_us.FDTSMC12' in res.stdout  # the printed table
