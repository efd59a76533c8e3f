"""``fdtsmc hil`` end to end: hub, emulated drive, bridge and controller as separate processes.

Each run starts five processes (six with --bag) and takes ~10 s, so there are four: the
pole balanced on the realistic rig (the default) with a bag and a candump log, the same on
the family's worst corner, a controller crash, and Ctrl-C. The summary JSON carries the
numbers asserted here. On this shared 2-core machine a scheduling stall can trip a
watchdog on its own; a run whose only fault is such a stall is repeated once and the
repeat is reported as a warning; a second failure fails.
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

from fdtsmc_ros.cli.hil import parse_inject

pytestmark = pytest.mark.ros


def hil(tmp_path: Path, *args: str, timeout: float = 60.0) -> tuple[int, dict, str]:
    out = tmp_path / f'summary-{time.monotonic_ns()}.json'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'hil', *args, '--json', str(out)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )
    summary = json.loads(out.read_text()) if out.exists() else {}
    return proc.returncode, summary, proc.stdout + proc.stderr


def test_inject_parsing() -> None:
    assert parse_inject('controller-crash@2.5') == ('controller-crash', 2.5)
    for bad in ('controller-crash', 'meteor@1', 'bus-off@-1', 'bus-off@x'):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_inject(bad)


def arming_transient_pole_max(hold_s: float) -> float:
    """The core's largest pole angle in the 3 s after arming the realistic rig held at x0."""
    from fdtsmc_ros.model.family import realistic_rig
    from fdtsmc_ros.params.resources import config_file
    from fdtsmc_ros.studies.engage import engage_transient
    from fdtsmc_ros.studies.tune_family import read_params

    rig = realistic_rig()
    params = read_params(config_file('rig'))
    run = engage_transient(rig, params, hold_s, 3.0, held_angle=rig.x0[0], held_cart=rig.x0[2])
    return run['pole_max_rad']


def test_hil_balances_the_realistic_rig_over_the_cross_process_bus(tmp_path: Path) -> None:
    bag, log = tmp_path / 'bag', tmp_path / 'frames.log'
    code, s, out = hil(tmp_path, '--duration', '8', '--bag', str(bag), '--can-log', str(log))
    assert code == 0, out
    print(
        {
            k: s.get(k)
            for k in (
                'pole_max_abs_rad',
                'pole_rms_rad',
                'cart_max_abs_m',
                'tail_pole_max_counts',
                'tail_cart_max_abs_m',
                'tail_effort_tv_n_per_s',
            )
        }
    )
    assert s['plant']['case'] == 'realistic' and s['plant']['cart_coulomb'] == 0.5
    assert 'hil: rig realistic: m_c 0.411' in out
    assert s['armed'] and s['balanced'] and s['balanced_s'] >= 7.9, s
    assert s['tight'], s  # RIG_GOAL over the last 4 s
    # The arming transient is the core's own (simulate_rig, held then armed), a known defect
    # (docs/results/hil.md): while the hand holds the pole the observer's model lets it fall,
    # so the law answers the arming hard (FDTSMC13 0.144 rad after a 0.5 s hold, 0.156 after
    # 0.8 s or more; armed without a hold 0.060). hil arms after 0.5 s engaged or more; five
    # runs measured 0.155-0.187 (-0.002 to +0.030 over the 1 s figure, the largest in a CI
    # run on a loaded host), so the CAN loop may add twice that at most. That cannot tell a
    # commanded-force observer (0.185 / 0.214 rad in the core) from the loop's spread; the
    # core's own check is test_engage. The transient must not grow past 0.2 rad until it is
    # fixed.
    low, high = arming_transient_pole_max(0.5), arming_transient_pole_max(1.0)
    assert high < 0.2, high
    assert low - 0.03 < s['pole_max_abs_rad'] < high + 0.06, (s['pole_max_abs_rad'], low, high)
    assert s['pole_rms_rad'] < 0.05
    assert s['cart_max_abs_m'] < 0.2
    assert s['samples'] > 700  # true state at 100 Hz for 8 s
    assert s['drive_final_state'] == 'IDLE' and s['drive_final_input_torque_nm'] == 0.0
    frames = list(can.CanutilsLogReader(log))
    torques = [f for f in frames if f.arbitration_id == 0x00E and not f.is_rx]
    counts = [
        f
        for f in frames
        if f.arbitration_id in (0x00A, 0x02A) and f.is_rx and not f.is_remote_frame
    ]
    # torque on each effort (the controller's 200 Hz), counts polled at 500 Hz, for 8 s
    assert len(torques) > 1400 and len(counts) > 6400
    assert (bag / 'metadata.yaml').exists() and list(bag.glob('*.mcap'))


def test_hil_balances_the_worst_corner_of_the_family(tmp_path: Path) -> None:
    """The family's hardest corner (core.family.worst_corner), balanced.

    Every friction, the delay and lag at their maxima, the cart heavy and the pole short and
    light, starting at the edge of the engage window.
    """
    code, s, out = hil(tmp_path, '--rig', 'worst', '--duration', '8')
    print(
        {
            k: s.get(k)
            for k in (
                'pole_max_abs_rad',
                'cart_max_abs_m',
                'tail_pole_max_counts',
                'tail_cart_max_abs_m',
                'tail_effort_tv_n_per_s',
                'tight',
            )
        }
    )
    assert code == 0, out
    assert s['plant']['case'] == 'worst' and s['plant']['cart_coulomb'] == 1.5
    assert s['plant']['actuation_delay'] == 0.006
    assert s['armed'] and s['balanced'] and s['balanced_s'] >= 7.9, s
    assert s['cart_max_abs_m'] < 0.35 and s['pole_max_abs_rad'] < 0.3  # 0.1 rad start, kick
    assert s['drive_final_state'] == 'IDLE' and s['drive_final_input_torque_nm'] == 0.0


@pytest.mark.parametrize('firmware', ('0.5', '0.6'))
def test_hil_controller_crash_ends_in_idle_within_100ms(tmp_path: Path, firmware: str) -> None:
    """The stale-effort watchdog, with the drive at each firmware (detected by the bridge)."""
    code, s, out = hil(
        tmp_path,
        '--duration',
        '3',
        '--inject',
        'controller-crash@1.5',
        '--firmware',
        firmware,
    )
    assert code == 0, out
    assert s['firmware'] == firmware and s['protocol'] == firmware, out
    print(
        f'controller-crash: fault to IDLE {s["fault_to_idle_ms"]:.1f} ms, '
        f'/diagnostics after {s["fault_to_diagnostics_ms"]:.1f} ms: '
        f'{s["diagnostics_reason"]}'
    )
    assert s['balanced'] and s['balanced_s'] >= 1.4, s  # balancing until the kill
    assert s['fault_to_idle_ms'] < 100.0
    assert s['fault_to_idle_ms'] > 45.0  # the 50 ms stale limit
    assert 'effort commands stale' in s['diagnostics_reason']
    assert s['idle_torque_nm'] == 0.0 and s['idle_input_torque_nm'] == 0.0
    assert s['drive_final_state'] == 'IDLE'


def test_hil_ctrl_c_leaves_the_drive_idle(tmp_path: Path) -> None:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'hil', '--duration', '30'],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=ROOT,
    )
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
    final = [ln.split()[1] for ln in out.splitlines() if ln.strip().startswith('drive_final_state')]
    assert final == ['IDLE'], out


def test_hil_swing_up_from_hanging_over_the_cross_process_bus(tmp_path: Path) -> None:
    """``fdtsmc hil --swing-up``: the emulated rig's pole hanging, stood up, caught, balanced."""
    # Run once: a host stall past a stale timeout is the rerun policy's (test/conftest.py);
    # a catch that runs into the track limit is a lost catch, and fails.
    code, s, out = hil(tmp_path, '--swing-up', '--duration', '15', timeout=90.0)
    print(
        {
            k: s.get(k)
            for k in (
                'time_to_upright_s',
                'swings',
                'peak_cart_m',
                'fall_backs',
                'tail_pole_max_counts',
                'tail_cart_max_abs_m',
                'tail_effort_tv_n_per_s',
                'swing_up_goal',
            )
        }
    )
    assert code == 0, out
    assert 'swing-up armed' in s['swing_up_armed']
    assert '[swing_up e ' in out and '[balance e ' in out, out  # the progress line
    assert 0.3 < s['first_push_s'] < 2.0  # after 0.5 s hanging still
    assert s['time_to_upright_s'] <= 10.0 and s['final_mode'] == 'balance', s
    assert s['fall_backs'] == 0 and s['peak_cart_m'] <= 0.30, s
    assert s['balanced'] and s['tight'] and s['swing_up_goal'], s
    assert s['drive_final_state'] == 'IDLE' and s['drive_final_input_torque_nm'] == 0.0


@pytest.mark.parametrize('mode', ('normal', 'pinned'))
def test_hil_scheduling_is_what_the_loop_runs_at(tmp_path: Path, mode: str) -> None:
    """--scheduling: what the rig process runs at, as granted.

    normal is SCHED_OTHER at nice 0 (not the FIFO parent's policy, which a child inherits);
    pinned is FIFO with the bridge's realtime option (memory locked, CPU 1). A host that
    refuses FIFO says so in the bridge's line, and the run goes on.
    """
    code, s, out = hil(tmp_path, '--composed', '--scheduling', mode, '--duration', '2')
    assert code == 0, out
    assert s['scheduling'] == mode and s['armed'] and s['drive_final_state'] == 'IDLE'
    lines = (Path(s['logs']) / 'rig.log').read_text().splitlines()
    said = [ln for ln in lines if '[can_bridge]: realtime ' in ln]
    granted = s['loop_scheduling']['bridge']
    if mode == 'normal':
        assert granted == 'other nice 0', s['loop_scheduling']
        assert said == [], said  # the bridge's realtime option stays off
    else:
        assert len(said) == 1, lines
        if 'realtime granted' in said[0]:
            assert 'CPUs 1' in said[0] and granted == 'fifo 10', (said, granted)
        else:
            assert 'refused' in said[0]
    if mode == 'pinned':
        bad = subprocess.run(
            [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'hil', '--scheduling', 'idle'],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert bad.returncode == 2 and "invalid choice: 'idle'" in bad.stderr
