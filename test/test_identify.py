"""``fdtsmc identify`` end to end on real MCAP bags, its refusals, and its YAML.

The bags are written by the package's BagWriter and read through the mcap library; the
YAML must load into both nodes' configurations.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest
from rosproc import ask
import yaml

from fdtsmc_ros.cli import identify
from fdtsmc_ros.control.config import controller_config, sim_config
from fdtsmc_ros.ident.bagdata import Record
from fdtsmc_ros.ident.excitation import ExcitationDesign
from fdtsmc_ros.ident.rehearse import rehearse, write_bag
from fdtsmc_ros.model.family import realistic_rig

pytestmark = pytest.mark.ros


def run(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    identify.add_arguments(p)
    return identify.run(p.parse_args(argv))


@pytest.fixture(scope='module')
def excitation_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('ident') / 'bag'
    rec = rehearse(realistic_rig(), ExcitationDesign(duration=25.0), command_jitter=0.0005)
    write_bag(rec, path)
    return path


def test_identify_writes_table_yaml_and_png(excitation_bag, tmp_path, capsys):
    out = tmp_path / 'ident.yaml'
    assert (
        run(
            [
                str(excitation_bag),
                '--out',
                str(out),
                '--params',
                'config/rig.yaml',
                '--friction-compensation',
                '--summary',
                str(tmp_path / 's.json'),
                '--family-out',
                str(tmp_path / 'family.yaml'),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert 'cart mass m_c' in text and 'held-out' in text
    data = yaml.safe_load(out.read_text())
    ctl = data['/**/fdtsmc_controller']['ros__parameters']
    sim = data['/**/cartpole_sim']['ros__parameters']
    assert ctl['m_c'] == pytest.approx(0.411, rel=0.02)
    assert ctl['m_p'] == pytest.approx(0.078, rel=0.05)
    assert ctl['L'] == pytest.approx(0.175, rel=0.02)
    assert ctl['friction_coulomb'] == pytest.approx(0.9 * 0.5, rel=0.1)  # 90 %: report.py
    base = yaml.safe_load(Path('config/rig.yaml').read_text())['/**/fdtsmc_controller'][
        'ros__parameters'
    ]
    # The identified model is trusted at least as much as the base file did (ident.report):
    # 0.6 N, or the base's own smaller value (the shipped FDTSMC13 set's 0.068 N).
    assert ctl['observer_force'] == min(0.6, base['observer_force'])
    # The swing-up's friction compensation is this rig's, not the family's middle.
    assert ctl['swing_up_friction_coulomb'] == pytest.approx(0.5, rel=0.1)
    assert ctl['swing_up_friction_viscous'] == pytest.approx(1.0, rel=0.1)
    assert ctl['law'] == base['law']  # the base file's other values are kept
    assert '/**/can_bridge' in data  # the base file's keys kept
    # Loadable directly: both configurations validate what was written.
    controller_config(ctl)
    cfg = sim_config(sim)
    assert cfg.plant.m_c == pytest.approx(ctl['m_c'])
    assert sim['actuation_delay'] == pytest.approx(0.0025 + 0.0005 + 0.00075, abs=0.001)
    from fdtsmc_ros.model.family import load_family

    fam = load_family(tmp_path / 'family.yaml')  # validated as the tuner reads it
    assert fam.nominal['m_c'] == pytest.approx(ctl['m_c'], rel=1e-4)
    lo, hi = fam.ranges['cart_coulomb']
    assert lo <= 0.5 <= hi and hi - lo < 0.1
    png = (tmp_path / 'ident.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10000


def _bag(tmp_path, t, u, pole=None, cart=None, name='bad'):
    n = len(t)
    rec = Record(
        t,
        np.full(n, math.pi) if pole is None else pole,
        np.zeros(n) if cart is None else cart,
        t[::5],
        u[::5],
        {},
        name,
    )
    path = tmp_path / name
    write_bag(rec, path)
    return path


def test_bad_input_is_one_error_line_and_exit_1(tmp_path, capsys):
    out = str(tmp_path / 'x.yaml')
    t = np.arange(0.0, 20.0, 1e-3)
    cases = [
        (tmp_path / 'nothing', 'no such bag'),
        (
            _bag(tmp_path, t[:4000], np.sin(t[:4000]), cart=0.01 * np.sin(t[:4000]), name='short'),
            'too short',
        ),
        (_bag(tmp_path, t, np.zeros_like(t), name='still'), 'no excitation'),
        (
            _bag(
                tmp_path,
                t,
                5.0 * np.sign(np.sin(3 * t) + 1e-9),
                cart=0.1 * np.sin(t),
                name='saturated',
            ),
            'saturated throughout',
        ),
    ]
    for path, text in cases:
        assert run([str(path), '--out', out]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith('error:') and text in err[0], err
    assert not (tmp_path / 'x.yaml').exists()


def test_a_bag_without_the_effort_topic(tmp_path, capsys):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from fdtsmc_ros.bag import BagWriter

    path = tmp_path / 'js_only'
    with BagWriter(path) as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for k in range(100):
            m = JointState()
            m.name = ['slider_to_cart', 'cart_to_pole']
            m.position = [0.0, math.pi]
            w.write('/joint_states', serialize_message(m), 1_000_000_000 + k * 1_000_000)
    assert run([str(path), '--out', str(tmp_path / 'x.yaml')]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith('error:') and 'no /effort_controller/commands' in err


def test_the_yaml_loads_into_both_nodes(excitation_bag, tmp_path, ros_env, ros_node):
    """sim_node and controller_node start from the written file and hold its values."""
    import time

    from rcl_interfaces.srv import GetParameters

    from fdtsmc_ros.runs.procs import start_node

    out = tmp_path / 'ident.yaml'
    assert run([str(excitation_bag), '--out', str(out), '--params', 'config/rig.yaml']) == 0
    data = yaml.safe_load(out.read_text())
    ctl = data['/**/fdtsmc_controller']['ros__parameters']
    sim = data['/**/cartpole_sim']['ros__parameters']
    base = ['--params-file', str(out)]
    children = [
        start_node('sim_node', base, tmp_path, env=ros_env),
        start_node('controller_node', base + ['-p', 'rt_priority:=0'], tmp_path, env=ros_env),
    ]
    try:
        client = ros_node.create_client(GetParameters, '/fdtsmc_controller/get_parameters')
        assert client.wait_for_service(timeout_sec=60.0)
        req = GetParameters.Request()
        req.names = ['m_c', 'm_p', 'L']
        result = ask(ros_node, lambda: client.call_async(req), timeout=30.0)
        got = [v.double_value for v in result.values]
        assert got == pytest.approx([ctl['m_c'], ctl['m_p'], ctl['L']])
        end = time.monotonic() + 60
        while 'plant m_c' not in children[0].output() and time.monotonic() < end:
            time.sleep(0.1)
        line = children[0].output()
        assert f'plant m_c {sim["m_c"]:g} kg' in line, line
        assert f'cart Coulomb {sim["cart_coulomb"]:g} N' in line, line
        assert all(c.alive() for c in children)
    finally:
        for c in children:
            c.stop()


def test_apply_round_trip_through_both_nodes(excitation_bag, tmp_path, ros_env, ros_node, capsys):
    """--apply config/rig.yaml writes a new file with only the plant and friction changed.

    sim_node and controller_node load it and hold every value of it, changed and kept.
    """
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    from fdtsmc_ros.runs.procs import start_node

    out = tmp_path / 'applied.yaml'
    assert run([str(excitation_bag), '--apply', 'config/rig.yaml', '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'changed from config/rig.yaml' in text
    base_text = Path('config/rig.yaml').read_text()
    base, new = yaml.safe_load(base_text), yaml.safe_load(out.read_text())
    plant = {'m_c', 'm_p', 'L', 'friction_coulomb', 'friction_viscous'}
    plant |= {'swing_up_friction_coulomb', 'swing_up_friction_viscous'}
    ctl_b = base['/**/fdtsmc_controller']['ros__parameters']
    ctl_n = new['/**/fdtsmc_controller']['ros__parameters']
    changed = {k for k in set(ctl_b) | set(ctl_n) if ctl_b.get(k) != ctl_n.get(k)}
    assert changed and changed <= plant, changed
    for k in changed:  # each change said, old -> new
        assert f'fdtsmc_controller.{k}: {ctl_b.get(k, "(unset)")} -> ' in text, k
    # Every other node's section, and every comment line, as it was.
    mine = ('/**/fdtsmc_controller', '/**/cartpole_sim')  # the base file's keys kept
    assert {n: v for n, v in new.items() if n not in mine} == {
        n: v for n, v in base.items() if n not in mine
    }
    comments = [ln for ln in base_text.splitlines() if ln.lstrip().startswith('#')]
    assert all(c in out.read_text().splitlines() for c in comments)
    sim = new['/**/cartpole_sim']['ros__parameters']
    assert sim['m_c'] == ctl_n['m_c'] and sim['actuation_lag'] == 0.0
    children = [
        start_node('sim_node', ['--params-file', str(out)], tmp_path, env=ros_env),
        start_node(
            'controller_node',
            ['--params-file', str(out), '-p', 'rt_priority:=0'],
            tmp_path,
            env=ros_env,
        ),
    ]
    try:
        for node, section in (('fdtsmc_controller', ctl_n), ('cartpole_sim', sim)):
            if node == 'fdtsmc_controller':
                section = {k: v for k, v in section.items() if k != 'rt_priority'}
            client = ros_node.create_client(GetParameters, f'/{node}/get_parameters')
            assert client.wait_for_service(timeout_sec=60.0), node
            req = GetParameters.Request()
            req.names = list(section)
            result = ask(ros_node, lambda c=client, r=req: c.call_async(r), timeout=30.0)
            got = dict(zip(req.names, (parameter_value_to_python(v) for v in result.values)))
            for k, v in section.items():
                want = list(v) if isinstance(v, (list, tuple)) else v
                have = list(got[k]) if isinstance(got[k], (list, tuple)) else got[k]
                same = have == pytest.approx(want) if isinstance(want, float) else have == want
                assert same, (node, k, have, want)
        assert all(c.alive() for c in children)
    finally:
        for c in children:
            c.stop()
