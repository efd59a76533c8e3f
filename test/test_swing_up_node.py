"""The controller node with ``swing_up: true`` over real DDS: arming, modes, status, diagnostics.

The sim (the realistic rig, the pole hanging at rest) and the controller as processes; this
test is the operator: ``~/swing_up_start`` and ``~/swing_up_stop`` through the services,
parameters through the parameter services.
"""

from __future__ import annotations

import math
from pathlib import Path
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosproc import CONTROLLER, SIM, ask, collect_status, nodes, spin_for, spin_until
from std_srvs.srv import Trigger

from fdtsmc_ros.cli.demo import swing_up_case
from fdtsmc_ros.control.swing_up_params import SWING_UP_NAMES
from fdtsmc_ros.model.joints import STATUS_FIELDS
from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.nodes.common import reliable_qos

pytestmark = pytest.mark.ros


def trigger(node, client) -> Trigger.Response:
    return ask(node, lambda: client.call_async(Trigger.Request()))


def test_armed_by_the_operator_modes_in_status_and_diagnostics(ros_node, tmp_path: Path):
    params = ['--params-file', str(swing_up_case('realistic', tmp_path).params)]
    status = collect_status(ros_node)
    diags: list[dict[str, str]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith('fdtsmc_controller'):
                diags.append(
                    {
                        'level': int.from_bytes(st.level, 'little')
                        if isinstance(st.level, bytes)
                        else int(st.level),
                        'message': st.message,
                        **{kv.key: kv.value for kv in st.values},
                    }
                )

    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, reliable_qos(10))
    start = ros_node.create_client(Trigger, '/fdtsmc_controller/swing_up_start')
    stop = ros_node.create_client(Trigger, '/fdtsmc_controller/swing_up_stop')
    with nodes((SIM, params), (CONTROLLER, params)) as procs:
        sim, ctl = procs
        pc = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(
            ros_node, lambda: pc.services_are_ready() and start.service_is_ready(), 30
        ), ctl.output()
        # Not armed: engaged (sensing fresh, the cart on the track) with the pole hanging,
        # yet disarmed and zero effort, for 2 s.
        assert spin_until(ros_node, lambda: any(s[F['engaged']] == 1.0 for s in status), 20)
        n0 = len(status)
        assert spin_until(ros_node, lambda: len(status) > n0 + 200, 10)
        idle = status[n0:]
        assert all(len(s) == len(STATUS_FIELDS) == 16 for s in idle)
        assert all(s[F['mode']] == 0.0 and s[F['u']] == 0.0 for s in idle)
        assert all(abs(abs(s[F['x1']]) - math.pi) < 0.05 for s in idle)  # hanging
        assert all(abs(s[F['energy']] + 2.0) < 0.01 for s in idle)  # e = -2
        assert spin_until(ros_node, lambda: any('swing_up_mode' in d for d in diags), 5)
        d = diags[-1]
        assert d['swing_up_mode'] == 'disarmed' and d['swing_up_armed'] == 'false'
        assert d['level'] == 1 and 'swing-up disarmed' in d['message']  # WARN
        assert d['swing_up_catches'] == '0' and d['swing_up_falls'] == '0'

        # Live parameters: the swing-up's own are refused by its rules, accepted by them.
        bad = ask(
            ros_node, lambda: pc.set_parameters([Parameter('swing_up_track_limit', value=0.35)])
        ).results[0]
        assert not bad.successful
        assert bad.reason == 'swing_up_track_limit must be < track_limit (0.35) (got 0.35)'
        ok = ask(
            ros_node, lambda: pc.set_parameters([Parameter('swing_up_accel', value=5.0)])
        ).results[0]
        assert ok.successful

        # Armed: wait for rest (0.5 s), then push.
        res = trigger(ros_node, start)
        assert res.success and 'swing-up armed' in res.message
        n1 = len(status)
        # (A host stall past the stale timeout sends it back to wait_rest: 5 s allows that.)
        assert spin_until(
            ros_node,
            lambda: any(s[F['mode']] == 2.0 and abs(s[F['u']]) > 1.0 for s in status[n1:]),
            5,
        ), ctl.output()
        assert all(s[F['u']] == 0.0 for s in status[n1:] if s[F['mode']] != 2.0)
        assert max(abs(s[F['u']]) for s in status) <= 10.0
        assert spin_until(ros_node, lambda: diags[-1].get('swing_up_mode') == 'swing_up', 3)

        # Disarmed by the operator: zero effort from the next tick.
        res = trigger(ros_node, stop)
        assert res.success and res.message == 'swing-up disarmed: zero effort'
        assert spin_until(ros_node, lambda: status[-1][F['mode']] == 0.0, 2)
        n2 = len(status)
        spin_for(ros_node, 0.5)
        assert status[n2:] and all(s[F['u']] == 0.0 for s in status[n2:])

        # Swing-up switched off live: nothing to start, and the mode fields go NaN.
        ok = ask(ros_node, lambda: pc.set_parameters([Parameter('swing_up', value=False)])).results[
            0
        ]
        assert ok.successful
        res = trigger(ros_node, start)
        assert not res.success and res.message == 'swing_up is false: nothing to start'
        # Rows the loop published before the change took effect may still be in flight
        # when the reply arrives (seen in CI on a loaded host): from the first NaN row on,
        # every row is NaN (the first within 5 s, a host stall included).
        n3 = len(status)
        assert spin_until(ros_node, lambda: any(math.isnan(s[F['mode']]) for s in status[n3:]), 5.0)
        first = next(i for i in range(n3, len(status)) if math.isnan(status[i][F['mode']]))
        spin_for(ros_node, 0.3)
        assert all(math.isnan(s[F['mode']]) for s in status[first:])
        assert len(status) > first + 20  # the loop kept publishing
    log = ctl.output()
    for text in (
        'swing-up on (track +-0.25 m): nothing pushed until ~/swing_up_start',
        'mode disarmed -> wait_rest: armed: waiting for the pole to hang still',
        'mode wait_rest -> swing_up: pole hung still for 0.5',  # 0.50-0.51 s: ticks
        'mode swing_up -> disarmed: not armed: zero effort',
        'parameter swing_up_accel set to 5.0',
    ):
        assert text in log, log
    assert 'swing-up catch prediction' not in log  # 400 steps at 200 Hz: no warning
    assert ctl.returncode == 0 and sim.returncode == 0


def test_a_prediction_longer_than_the_period_is_warned_about(ros_node, tmp_path: Path):
    """At 1 kHz the 2 s catch prediction is 2000 steps (docs/guides/swing_up.md: ~2 ms a call).

    Said at start, and again when a live change keeps it long; not when a change makes it
    short or touches something else.
    """
    params = [
        '--params-file',
        str(swing_up_case('realistic', tmp_path).params),
        '-p',
        'rate_hz:=1000.0',
    ]
    with nodes((CONTROLLER, params)) as procs:
        (ctl,) = procs
        pc = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, pc.services_are_ready, 30), ctl.output()
        for name, value in (
            ('swing_up_catch_predict', 0.5),
            ('swing_up_accel', 5.0),
            ('swing_up_catch_predict', 1.0),
        ):
            ok = ask(
                ros_node, lambda n=name, v=value: pc.set_parameters([Parameter(n, value=v)])
            ).results[0]
            assert ok.successful, ok.reason
    lines = [line for line in ctl.output().splitlines() if 'swing-up catch prediction' in line]
    assert len(lines) == 2, lines  # at start (2000 steps) and at 1.0 s (1000 steps)
    assert '2000 steps per pass near upright at 1000 Hz' in lines[0], lines
    assert '1000 steps per pass' in lines[1], lines


def test_help_lists_the_swing_up_parameters_and_tora_refuses_it() -> None:
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.nodes.controller_node', '--help'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0
    for name in SWING_UP_NAMES:
        assert name in res.stdout, name
    res = subprocess.run(
        [
            sys.executable,
            '-m',
            'fdtsmc_ros.nodes.controller_node',
            '--ros-args',
            '-p',
            'system:=tora',
            '-p',
            'swing_up:=true',
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    err = (res.stdout + res.stderr).strip().splitlines()
    assert any('swing_up must be false for system tora' in line for line in err), err
