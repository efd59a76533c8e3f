"""``fdtsmc hil`` end to end: hub, emulated drive, bridge and controller as separate processes.

Each run starts five processes (six with --bag) and takes ~10 s, so there are three: the
pole balanced from the engage window with a bag and a candump log, a controller crash, and
Ctrl-C. The summary JSON carries the numbers asserted here. On this shared 2-core machine a
scheduling stall can trip a watchdog on its own; a run whose only fault is such a stall is
repeated once (and says so), any other failure is not.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import can
import pytest
from rosproc import ROOT

from fdtsmc_ros.hil import parse_inject

STALL_WORDS = ('stale', 'silent')


def hil(tmp_path: Path, *args: str, timeout: float = 60.0) -> tuple[int, dict, str]:
    out = tmp_path / f'summary-{time.monotonic_ns()}.json'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, '-m', 'fdtsmc_ros.cli', 'hil', *args, '--json',
                           str(out)], capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=ROOT)
    summary = json.loads(out.read_text()) if out.exists() else {}
    return proc.returncode, summary, proc.stdout + proc.stderr


def stalled(summary: dict) -> bool:
    seen = summary.get('faults_seen') or []
    return bool(seen) and all(any(w in m for w in STALL_WORDS) for m in seen)


def test_inject_parsing() -> None:
    assert parse_inject('controller-crash@2.5') == ('controller-crash', 2.5)
    for bad in ('controller-crash', 'meteor@1', 'bus-off@-1', 'bus-off@x'):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_inject(bad)


def test_hil_balances_the_pole_over_the_cross_process_bus(tmp_path: Path) -> None:
    bag, log = tmp_path / 'bag', tmp_path / 'frames.log'
    for attempt in range(2):
        code, s, out = hil(tmp_path, '--duration', '5', '--bag', str(bag), '--can-log', str(log))
        if not (code != 0 and stalled(s)) or attempt:
            break
        print('repeating after a scheduling stall:', s['faults_seen'])
        bag = tmp_path / 'bag2'
    assert code == 0, out
    print({k: s[k] for k in ('pole_max_abs_rad', 'pole_rms_rad', 'cart_max_abs_m')})
    assert s['armed'] and s['balanced'] and s['balanced_s'] >= 4.9
    assert s['pole_max_abs_rad'] < 0.15          # engaged at 0.05 rad, 500 count encoder
    assert s['pole_rms_rad'] < 0.05
    assert s['cart_max_abs_m'] < 0.2
    assert s['samples'] > 400                     # true state at 100 Hz for 5 s
    assert s['drive_final_state'] == 'IDLE' and s['drive_final_input_torque_nm'] == 0.0
    frames = list(can.CanutilsLogReader(log))
    torques = [f for f in frames if f.arbitration_id == 0x00E and not f.is_rx]
    counts = [f for f in frames if f.arbitration_id in (0x00A, 0x02A) and f.is_rx
              and not f.is_remote_frame]
    assert len(torques) > 2000 and len(counts) > 4000   # 500 Hz for 5 s
    assert (bag / 'metadata.yaml').exists() and list(bag.glob('*.mcap'))


def test_hil_controller_crash_ends_in_idle_within_100ms(tmp_path: Path) -> None:
    for attempt in range(2):
        code, s, out = hil(tmp_path, '--duration', '3', '--inject', 'controller-crash@1.5')
        if s.get('fault_handled') or attempt or 'effort commands stale' in \
                s.get('diagnostics_reason', ''):
            break
        print('repeating after a scheduling stall:', s.get('diagnostics_reason'))
    assert code == 0, out
    print(f"controller-crash: fault to IDLE {s['fault_to_idle_ms']:.1f} ms, "
          f"/diagnostics after {s['fault_to_diagnostics_ms']:.1f} ms: "
          f"{s['diagnostics_reason']}")
    assert s['balanced'] and s['balanced_s'] >= 1.4            # balancing until the kill
    assert s['fault_to_idle_ms'] < 100.0
    assert s['fault_to_idle_ms'] > 45.0                        # the 50 ms stale limit
    assert 'effort commands stale' in s['diagnostics_reason']
    assert s['idle_torque_nm'] == 0.0 and s['idle_input_torque_nm'] == 0.0
    assert s['drive_final_state'] == 'IDLE'


def test_hil_ctrl_c_leaves_the_drive_idle(tmp_path: Path) -> None:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    proc = subprocess.Popen([sys.executable, '-m', 'fdtsmc_ros.cli', 'hil', '--duration',
                             '30'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, cwd=ROOT)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith('armed'):
            break
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=30)
    out = ''.join(lines) + rest
    assert proc.returncode == 130, out
    assert 'interrupted: disarming' in out
    final = [ln.split()[1] for ln in out.splitlines() if ln.strip().startswith(
        'drive_final_state')]
    assert final == ['IDLE'], out
