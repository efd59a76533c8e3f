"""``rig_node``: the bridge and the controller composed in one process (issue 24), end to end.

Through ``fdtsmc hil --composed``: hub, emulated drive and one rig_node process (plus the
recorder with --bag). The rig balances with every topic still published, and each of the
two ways the composed process can fail ends with the motor's axis IDLE at zero torque: a
bug in the law (SIGUSR1's fault drill: the tick raises in the bus thread) within the
bridge's 100 ms, and the whole process killed within the drive's own watchdog. Live tuning
goes through the controller's parameter services in the same process.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

import can
import pytest
from rosproc import ROOT
from test_hil import hil

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bench.rig_latency import from_candump

pytestmark = pytest.mark.ros


def test_the_composed_rig_balances_with_every_topic_still_published(tmp_path: Path) -> None:
    bag, log = tmp_path / 'bag', tmp_path / 'frames.log'
    code, s, out = hil(
        tmp_path, '--composed', '--duration', '6', '--bag', str(bag), '--can-log', str(log)
    )
    assert code == 0, out
    assert s['armed'] and s['balanced'] and s['balanced_s'] >= 5.9, s
    assert s['tight'], s
    assert s['drive_final_state'] == 'IDLE' and s['drive_final_input_torque_nm'] == 0.0
    frames = list(can.CanutilsLogReader(log))
    torques = [f for f in frames if f.arbitration_id == 0x00E and not f.is_rx]
    # the law's 200 Hz on the bridge's 500 Hz samples: one torque per control instant
    assert 1050 < len(torques) < 1300, len(torques)
    chain = from_candump(log)
    assert chain['n'] > 1050  # every armed torque follows a complete sample
    with BagReader(bag) as reader:
        counts = {name: t.message_count for name, t in reader.topics.items()}
    # recording and monitoring see what the two-process rig publishes
    assert counts.get('/joint_states', 0) > 2500, counts  # 500 Hz for 6 s and more
    assert counts.get('/effort_controller/commands', 0) > 1100, counts
    assert counts.get('/fdtsmc_controller/status', 0) > 1100, counts


def test_a_bug_in_the_composed_law_ends_in_idle_within_100ms(tmp_path: Path) -> None:
    """SIGUSR1's drill: the tick raises in the bus thread; its fail-safe sends zero and IDLE."""
    code, s, out = hil(
        tmp_path, '--composed', '--duration', '3', '--inject', 'controller-crash@1.5'
    )
    keys = ('fault_to_idle_ms', 'diagnostics_reason', 'fault_handled', 'drive_final_state')
    assert code == 0, ({k: s.get(k) for k in keys}, out[-1500:])
    print(f'drill: fault to IDLE {s["fault_to_idle_ms"]:.1f} ms: {s["diagnostics_reason"]}')
    assert s['balanced'] and s['balanced_s'] >= 1.4, s
    assert s['fault_to_idle_ms'] < 100.0
    assert (
        'fault drill' in s['diagnostics_reason'] and 'bridge thread died' in s['diagnostics_reason']
    )
    assert s['idle_torque_nm'] == 0.0 and s['idle_input_torque_nm'] == 0.0
    assert s['drive_final_state'] == 'IDLE'


def test_killing_the_composed_process_is_caught_by_the_drives_watchdog(tmp_path: Path) -> None:
    """Nothing on the host is left to stop the motor: the drive's watchdog (0.15 s) must."""
    code, s, out = hil(tmp_path, '--composed', '--duration', '3', '--inject', 'rig-kill@1.5')
    assert code == 0, out
    print(f'rig-kill: fault to IDLE {s["fault_to_idle_ms"]:.1f} ms')
    assert s['idle_error'] == 'WATCHDOG_TIMER_EXPIRED', s
    assert 140.0 < s['fault_to_idle_ms'] < s['fault_limit_ms'] == 200.0, s
    assert s['idle_torque_nm'] == 0.0
    assert s['drive_final_state'] == 'IDLE'


@pytest.fixture
def rig_process(tmp_path: Path):
    """Hub, emulated drive and rig_node (autostart), disarmed; the rig_node's Child."""
    from fdtsmc_ros.emulator.emulator import process_command
    from fdtsmc_ros.params.resources import config_file
    from fdtsmc_ros.runs.procs import start, start_node, start_pty_hub

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    hub, paths = start_pty_hub(tmp_path, 2, env=env, cwd=ROOT)
    emu = start(
        'odrive_emulator',
        process_command(paths[1], interface='slcan-fast'),
        tmp_path,
        env=env,
        cwd=ROOT,
    )
    args = ['--params-file', str(config_file('rig.yaml'))]
    for p in ('interface:=slcan-fast', f'channel:={paths[0]}', 'autostart:=true'):
        args += ['-p', p]
    rig = start_node('rig_node', args, tmp_path, env=env)
    try:
        end = time.monotonic() + 30.0
        while 'active: disarmed' not in rig.output():
            assert rig.alive() and time.monotonic() < end, rig.output()[-2000:]
            time.sleep(0.05)
        yield rig
    finally:
        for child in (rig, emu, hub):
            child.stop()


def test_live_tuning_reaches_the_composed_law_and_bad_values_are_refused(
    rig_process, ros_node
) -> None:
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(ros_node, '/fdtsmc_controller')
    assert client.wait_for_services(15.0)

    def set_one(name: str, value) -> list:
        future = client.set_parameters([Parameter(name, value=value)])
        rclpy.spin_until_future_complete(ros_node, future, timeout_sec=10.0)
        return future.result().results

    ok = set_one('u_max', 8.0)
    assert ok[0].successful, ok[0].reason
    bad = set_one('u_max', -1.0)
    assert not bad[0].successful and 'u_max' in bad[0].reason
    future = client.get_parameters(['u_max'])
    rclpy.spin_until_future_complete(ros_node, future, timeout_sec=10.0)
    assert future.result().values[0].double_value == 8.0
    out = rig_process.output()
    assert 'clocked by the bridge' in out and 'parameter u_max set to 8.0' in out
    # the bridge's parameters are served by the same process (read-only ones refused)
    bridge = AsyncParameterClient(ros_node, '/can_bridge')
    assert bridge.wait_for_services(15.0)
    future = bridge.get_parameters(['rate_hz'])
    rclpy.spin_until_future_complete(ros_node, future, timeout_sec=10.0)
    assert future.result().values[0].double_value == 500.0


def test_the_composed_help_lists_both_nodes_tables() -> None:
    out = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.nodes.rig_node', '--help'],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    ).stdout
    assert 'node name: can_bridge' in out and 'node name: fdtsmc_controller' in out
    assert '  channel ' in out and '  lqr_q ' in out
