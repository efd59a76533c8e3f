"""``fdtsmc excite`` end to end over ROS 2, its bag identified; Ctrl-C; the rig's refusal.

sim_node, recorder_node and the excite node as real processes; Ctrl-C ends in zero effort;
the rig path refuses a bridge that does not report a healthy, disarmed drive.

Run inside the private network namespace (README); each test starts real processes.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
import warnings

from host_stalls import THRESHOLD_S
import numpy as np
import pytest
from rosproc import ROOT
from test_can_bridge_safety import fault_window, loop_priority_probe
import yaml

from fdtsmc_ros.bag.replay import load_params
from fdtsmc_ros.cli.excite import default_sim_params
from fdtsmc_ros.ident.bagdata import read_record
from fdtsmc_ros.ident.emulated import EmulatedDrive
from fdtsmc_ros.ident.excitation import GUARD_END
from fdtsmc_ros.model.family import load_family
from fdtsmc_ros.nodes.excite_node import SETTLE_S, timing_fault

pytestmark = pytest.mark.ros


def sim_params(path: Path) -> dict:
    case = load_family().sample(3, 4)[2]
    p = case.plant
    v = default_sim_params()
    v.update(
        {
            k: float(x)
            for k, x in (
                ('m_c', p.m_c),
                ('m_p', p.m_p),
                ('L', p.L),
                ('cart_coulomb', p.cart_coulomb),
                ('cart_viscous', p.cart_viscous),
                ('pole_damping', p.pole_damping),
                ('actuation_delay', case.delay),
                ('actuation_lag', case.lag),
            )
        }
    )
    path.write_text(yaml.safe_dump({'cartpole_sim': {'ros__parameters': v}}))
    return v


EXCITE = [sys.executable, '-m', 'fdtsmc_ros.cli.excite']


def excite(args: list[str], env: dict, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*EXCITE, *args], env=env, capture_output=True, text=True, timeout=timeout
    )


def excite_started(args: list[str], env: dict) -> subprocess.Popen:
    """``fdtsmc excite`` running, its output piped as text for read_until."""
    return subprocess.Popen(
        [*EXCITE, *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_excite_in_simulation_then_identify(tmp_path, ros_env):
    sim_params(tmp_path / 'plant.yaml')
    bag = tmp_path / 'bag'
    r = excite(
        [
            '--duration',
            '25',
            '--short',
            '--bag',
            str(bag),
            '--sim-params',
            str(tmp_path / 'plant.yaml'),
            '--u-max',
            '4',
        ],
        ros_env,
    )
    print(r.stdout, r.stderr)
    assert r.returncode == 0, r.stderr
    assert 'done after 25' in r.stdout
    rec = read_record(bag)
    assert rec.description['kind'] == 'fdtsmc excite'
    assert rec.description['design']['u_max'] == 4.0
    assert rec.simulated
    # Bounds held: effort within u_max, the cart inside the guard (true positions too).
    assert np.max(np.abs(rec.u_cmd)) <= 4.0 + 1e-12
    assert rec.u_cmd[-1] == 0.0  # it ends in zero effort
    assert np.max(np.abs(rec.cart)) < GUARD_END * 0.35
    assert rec.duration > 20.0 and np.ptp(rec.cart) > 0.01
    assert np.max(np.abs(rec.pole - math.pi)) > 0.3
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    true_cart = []
    with open(next(bag.glob('*.mcap')), 'rb') as f:
        for _, _, _, m in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(['/cartpole_sim/ground_truth']):
            true_cart.append(m.position[0])
    assert len(true_cart) > 1000 and np.max(np.abs(true_cart)) < GUARD_END * 0.35
    assert (bag / 'excitation.json').is_file()
    # Identify it. 25 s is under the measured minimum (--short: a smoke test of the path,
    # not an identification), so what it pins depends on how many clean windows the host
    # leaves: offline (ident.rehearse, this plant at 25 s and 4 N, host stalls x1 and x2,
    # 4 seeds each) m_c came out identified with a 95 % half-width of 0.5-1.6 %, here once
    # at 0.5 %; in a CI run at load 4-8 (the sim publishing well under its 1 kHz, gaps
    # cutting windows) its interval was wider than the 5 % goal, as through ROS on family
    # seed 7 #2 at 30 s (11 windows at 205 Hz: half-width 27 %, the truth inside it, free-fit
    # error 5.2 %). So the bar is what identify promises for any record: a parameter called
    # identified meets the goal (the cart's and L, the best excited; the others depend on
    # the pole's windows and are asserted on seeded data in test_ident_fit.py), and every
    # other one is named in a note with its measured half-width and the duration (or the
    # harder excitation) that would pin it.
    out = tmp_path / 'ident.yaml'
    r = subprocess.run(
        [
            sys.executable,
            '-m',
            'fdtsmc_ros.cli.identify',
            str(bag),
            '--out',
            str(out),
            '--truth',
            str(tmp_path / 'plant.yaml'),
            '--summary',
            str(tmp_path / 's.json'),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    print(r.stdout, r.stderr)
    assert r.returncode == 0, r.stderr
    import json

    s = json.loads((tmp_path / 's.json').read_text())
    assert 'warning: this excitation ran 25 s, under the' in r.stdout, r.stdout
    unpinned = []
    for k, ok in s['within_goal'].items():
        if s['identified'][k] and k not in s['held']:
            if k in ('m_c', 'cart_coulomb', 'cart_viscous', 'L'):
                assert ok, (k, s['values'][k], s['truth'][k])
            elif not ok:
                warnings.warn(
                    f'excite/identify: {k} {s["values"][k]:.4g} against truth '
                    f'{s["truth"][k]:.4g}: outside the goal in this run',
                    stacklevel=1,
                )
            continue
        unpinned.append(k)
        (note,) = [
            n for n in s['notes'] if n.startswith((f'warning: {k} is not pinned', f'{k} held at'))
        ]
        if note.startswith(f'{k} held at') and 'held with m_p and L' in note:
            continue  # the pivot of a still pole: m_p's note gives the reason
        assert 'half-width' in note and 'the pole swung' in note, note
        advised = s['advice'][k]
        if math.isfinite(advised):
            assert advised > 25 and f'excite for about {advised:.0f} s' in note, note
        else:
            assert 'excite harder' in note or 'no length of this run' in note, note
    if unpinned:
        warnings.warn(
            f'excite/identify: {", ".join(unpinned)} not pinned by this 25 s run (noted)',
            stacklevel=1,
        )


def read_until(proc: subprocess.Popen, text: str, timeout: float = 120.0) -> None:
    """Read the command's output until a line holds ``text``; fail if it ends first."""
    end = time.monotonic() + timeout
    line = ''
    while text not in line and time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
    assert text in line, proc.stderr.read()


def test_ctrl_c_ends_in_zero_effort(tmp_path, ros_env):
    bag = tmp_path / 'bag'
    proc = excite_started(['--duration', '60', '--bag', str(bag)], ros_env)
    try:
        read_until(proc, 'exciting for')
        time.sleep(3.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert 'interrupted: zero effort' in err
    rec = read_record(bag)
    assert np.max(np.abs(rec.u_cmd)) > 0.5 and rec.u_cmd[-1] == 0.0


def test_rig_refuses_without_a_healthy_drive(tmp_path, ros_env):
    rig = yaml.safe_load(Path('config/rig.yaml').read_text())
    rig['/**/can_bridge']['ros__parameters'].update(
        {'interface': 'virtual', 'channel': f'h5_nodrive_{os.getpid()}'}
    )
    params = tmp_path / 'rig.yaml'
    params.write_text(yaml.safe_dump(rig))
    r = excite(
        ['--rig', '--duration', '5', '--short', '--bag', str(tmp_path / 'bag')]
        + ['--params', str(params)],
        ros_env,
    )
    assert r.returncode == 1, r.stdout + r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith('error:')]
    assert errors and 'refusing to start' in errors[0], r.stderr
    assert 'armed' not in r.stdout
    r = excite(['--rig', '--duration', '5', '--short', '--bag', str(tmp_path / 'b2')], ros_env)
    assert r.returncode == 2 and 'needs --params' in r.stderr
    assert not (tmp_path / 'b2').exists()
    r = excite(
        ['--duration', '5', '--short', '--bag', str(tmp_path / 'b3'), '--rearm', '2'], ros_env
    )
    assert r.returncode == 2 and '--rearm' in r.stderr and 'for --rig' in r.stderr
    assert not (tmp_path / 'b3').exists()


def test_timing_faults_are_the_only_ones_re_armed_after():
    """--rearm covers a stalled host as the bridge words it, never the rig's own faults."""
    from fdtsmc_ros.nodes.excite_node import timing_fault

    for reason in (
        'bridge stalled 135 ms, more than stall_ride_through 100 ms (host overloaded?)',
        'drive silent: no frame from nodes 0,1 for 52.0 ms (bus off, cable or drive power?)',
        'encoder replies stale: node 0 last count 51.2 ms ago (limit 50 ms)',
        'heartbeat lost: node 1 last heartbeat 260 ms ago (limit 250 ms)',
        'effort commands stale: last 50.1 ms ago (limit 50 ms); controller down?',
        'drive error: node 0: WATCHDOG_TIMER_EXPIRED',
    ):
        assert timing_fault(reason), reason
    for reason in (
        'cart at +0.381 m, past the track limit 0.38 m',
        'e-stop requested',
        'bus error: CAN controller bus-off (error frame)',
        'drive error: node 0: WATCHDOG_TIMER_EXPIRED|CONTROLLER_FAILED',
        'drive error: node 0: CONTROLLER_FAILED',
        'drive left closed loop: state IDLE',
        'second publisher on /effort_controller/commands',
    ):
        assert not timing_fault(reason), reason


#: A bridge log line of a fault: its ROS stamp (wall clock, s) and reason.
FAULT_LINE = re.compile(r'\[ERROR\] \[(\d+\.\d+)\] \[[^\]]*\]: FAULT: (.*): zero torque, IDLE')


def test_rig_path_over_the_can_hub(tmp_path, ros_env, host_stalls):
    """The emulated ODrive behind the pty hub, as fdtsmc hil runs it: the run completes.

    excite arms through the bridge's checks, excites for the whole duration, disarms; the
    bridge's last word is zero torque and IDLE. Every loop process runs SCHED_FIFO, yet
    this host's vCPUs stall for 50-300 ms now and then (docs/identification.md), which
    trips the bridge's 50 ms watchdogs; each such timing fault ends in zero torque and
    IDLE, and ``--rearm`` arms again through the bridge's checks and goes on, the
    excitation's clock waiting meanwhile. So the number of trips is not the bound: each one
    must be explained by a stall measured beside it, in the interval its reason says the
    evidence was missing (`fault_window`): by the probe at the loop's priority
    (test_can_bridge_safety.loop_priority_probe: every loop process held) or by the
    suite's, at the priority of the threads a real-time process starts at normal
    scheduling; and no more trips than the distinct stalls that explain them. That is the
    bound; --rearm only has to stay out of its way: one re-arm per SETTLE_S (the zero
    stream each re-arm begins with) of the excitation, 50 here. Measured: no trip in 4 runs;
    with the bridge's effort watchdog cut to 6 ms, 5 trips, none explained: it fails.
    """
    duration = 15.0
    budget = math.ceil(duration / SETTLE_S)  # not the bound: see above
    rig = EmulatedDrive(tmp_path, [], env=ros_env)
    try:
        with loop_priority_probe(tmp_path) as loop_stalls:
            r = excite(rig.excite_args(tmp_path, duration, budget, short=True), ros_env)
            wall_minus_mono = time.time() - time.monotonic()  # the logs' stamps -> probes'
            bridge_log = (tmp_path / 'can_bridge.log').read_text()
            trips = []
            for stamp, reason in FAULT_LINE.findall(bridge_log):
                t1 = float(stamp) - wall_minus_mono
                t0 = t1 - fault_window(reason) - THRESHOLD_S  # the probes' resolution
                trips.append((reason, loop_stalls(t0, t1), host_stalls(t0, t1)))
        print(r.stdout, r.stderr)
    finally:
        rig.stop()
    print((tmp_path / 'emulator.log').read_text()[-600:])
    for reason, at_loop, at_suite in trips:
        print(f'trip: {reason}; stalls: loop priority {at_loop}, suite {at_suite}')
    assert 'armed (' in r.stdout, r.stdout + r.stderr
    assert r.returncode == 0, r.stdout + r.stderr
    assert f'done after {duration:.1f} s' in r.stdout, r.stdout
    faults = bridge_log.count('FAULT: ')
    rearmed = r.stdout.count('re-arming (')
    assert faults == rearmed == len(trips), (faults, rearmed, len(trips))  # each re-armed after
    assert all(timing_fault(reason) for reason, _, _ in trips), trips
    unexplained = [reason for reason, at_loop, at_suite in trips if not (at_loop or at_suite)]
    assert not unexplained, (
        f'{len(unexplained)} of {len(trips)} trips without a stall: {unexplained}'
    )
    # no more trips than stalls to explain them: a bound measured beside the run
    explaining = {st for _, at_loop, at_suite in trips for st in (*at_loop, *at_suite)}
    assert len(trips) <= len(explaining), trips
    if rearmed:
        assert f're-armed after {rearmed} timing fault' in r.stdout
        warnings.warn(
            f'rig excitation: {rearmed} timing fault(s) re-armed after (host stalls)', stacklevel=1
        )
    assert bridge_log.count(': zero torque, IDLE') >= faults
    rec = read_record(tmp_path / 'bag')
    # The whole excitation is in the bag: joint states over >= the duration (their own
    # stamps) and every command excite says it sent. Not the commands' span: they carry no
    # stamp, their times are the recorder's (normal scheduling), and a recorder starved
    # 0.7 s by other jobs here wrote 3149 commands, all of them, within 14.26 s.
    sent = int(re.search(r'done after [\d.]+ s, (\d+) commands', r.stdout).group(1))
    rate = load_params(ROOT / 'config' / 'rig.yaml')['rate_hz']  # excite's command rate
    assert rec.duration >= duration and len(rec.u_cmd) >= sent >= duration * rate, sent
    assert len(rec.t_js) > 0.8 * 500 * duration  # the bridge's 500 Hz samples
    assert 2.0 < np.max(np.abs(rec.u_cmd)) <= 5.0
    assert rec.u_cmd[-1] == 0.0
    assert np.ptp(rec.cart) > 0.01 and np.max(np.abs(rec.cart)) < GUARD_END * 0.35
    # The bridge's own last word: zero torque and IDLE.
    assert 'zero torque and IDLE sent' in bridge_log
    # The pole hangs: the bridge reports it near +-pi (0 upright).
    assert abs(abs(rec.pole[0]) - math.pi) < 0.05


def test_rig_fault_of_the_drive_ends_the_run_even_with_rearm(tmp_path, ros_env):
    """A drive error mid-run (not a timing fault) ends it: exit 1, zero torque, IDLE.

    Undervoltage: an error Clear_Errors cannot clear. Armed, it is a drive-error fault;
    if it lands while excite re-arms after a host stall, the drive reports it and excite
    does not re-arm (or the bridge refuses): the run ends either way, naming it.
    """
    rig = EmulatedDrive(tmp_path, [], env=ros_env, control=True)
    try:
        proc = excite_started(rig.excite_args(tmp_path, 30.0, 10, short=True), ros_env)
        try:
            read_until(proc, 'armed (')
            time.sleep(2.0)
            rig.emu.proc.stdin.write('undervoltage\n')
            rig.emu.proc.stdin.flush()
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    finally:
        rig.stop()
    print(out, err)
    assert proc.returncode == 1, out + err
    errors = [ln for ln in err.splitlines() if ln.startswith('error: bridge fault')]
    assert errors and 'DC_BUS_UNDER_VOLTAGE' in errors[0], err
    bridge_log = (tmp_path / 'can_bridge.log').read_text()
    assert 'zero torque and IDLE sent' in bridge_log
    assert 'drive error: node 0: DC_BUS_UNDER_VOLTAGE' in bridge_log or 're-arming' in out
    rec = read_record(tmp_path / 'bag')
    assert np.max(np.abs(rec.u_cmd)) > 0.5 and rec.u_cmd[-1] == 0.0
