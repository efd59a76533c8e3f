"""``fdtsmc rig check`` against the emulated drive: every miswired rig caught, named, and fixed.

The check runs on ``SimLink`` (the emulator in simulated time, in this process) with a
scripted hand, for both firmware generations; each miswiring of the emulator must fail
(or warn, where the params fix it) with a message naming the fault and the fix, and a
failed check must write no params file. Safety: the motor never gets more than the
stated pulse torque, is energised only after the "yes", and ends IDLE with zero torque.
"""

from __future__ import annotations

from dataclasses import replace
import math

import can
import pytest
import yaml

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can import rig_check as rc
from fdtsmc_ros.emulator.emulator import miswired
from fdtsmc_ros.emulator.emulator_config import EmulatorConfig
from fdtsmc_ros.emulator.odrive_firmware import OdriveEmulator
from fdtsmc_ros.emulator.sim_link import ScriptedHand, SimLink
from fdtsmc_ros.params import files

pytestmark = pytest.mark.pure

FIRMWARES = ('0.5', '0.6')


def check(fw: str, *faults: str, expect: rc.Expect | None = None, hand=ScriptedHand, **cfg):
    emu = OdriveEmulator(None, miswired(replace(EmulatorConfig(), firmware=fw, **cfg), faults))
    link = SimLink(emu)
    user = hand(emu)
    report = rc.RigCheck(link, user, expect).run()
    return report, emu, link, user


def step(report: rc.Report, name: str) -> rc.Step:
    return next(s for s in report.steps if s.name == name)


def assert_safe(emu: OdriveEmulator, link: SimLink, reversed_motor: bool = False) -> None:
    """Never more than the pulse's torque, and zero torque and IDLE at the end.

    With the motor reversed, the drive's torque-mode velocity limiter adds torque against
    the runaway the wrong way: then the pulse's current limit is the bound (Kt x 1 A).
    """
    x = rc.Expect()
    bound = emu.config.kt_nm_per_a * x.pulse_current_a if reversed_motor else x.pulse_torque_nm
    assert link.peak_torque <= bound + 1e-9
    assert emu.cart.state == p.AxisState.IDLE and emu.cart.input_torque == 0.0
    assert link.closed_loop_s <= x.pulse_s + 0.02


@pytest.mark.parametrize('fw', FIRMWARES)
def test_a_correct_rig_passes_and_its_params_load(fw: str) -> None:
    report, emu, link, user = check(fw)
    assert report.ok, [(s.name, s.saw) for s in report.steps]
    assert [s.name for s in report.steps] == [name for name, _ in rc.STEPS]
    f = report.findings
    assert f['protocol'] == fw and f['torque_sign'] == 1 and f['pole_sign'] == 1
    assert f['pole_zero_angle'] == pytest.approx(math.pi)
    assert f['track_limit'] == pytest.approx(0.36, abs=0.002)  # ends at +-0.39, margin 3 cm
    moved = step(report, 'torque sign').saw[0]
    assert 'moved +5' in moved  # stopped at 5 mm
    assert_safe(emu, link)
    assert link.peak_torque > 0.0  # the pulse did push
    base = {
        'fdtsmc_controller': {'ros__parameters': {'track_limit': 0.38}},
        'can_bridge': {'ros__parameters': {'interface': 'socketcan', 'torque_sign': 1}},
    }
    doc = rc.params_document(report, base, rc.Expect())
    assert list(doc) == list(base)  # a plain file stays plain
    bridge = doc['can_bridge']['ros__parameters']
    assert bridge['interface'] == 'socketcan' and bridge['protocol'] == fw
    assert bridge['track_limit'] == pytest.approx(0.36, abs=0.002)
    assert doc['fdtsmc_controller']['ros__parameters']['track_limit'] == pytest.approx(
        bridge['track_limit'] - rc.CONTROLLER_TRACK_MARGIN
    )
    from fdtsmc_ros.can.bridge_config import bridge_config

    bridge_config({**bridge, 'interface': 'virtual'})  # the bridge accepts what was written


@pytest.mark.parametrize('fw', FIRMWARES)
@pytest.mark.parametrize(
    'fault, failed, words, fix',
    [
        ('motor-sign', 'torque sign', 'motor sign swapped', 'correct the motor wiring'),
        ('cart-cpr', 'cart encoder', 'wrong cart cpr', 'about 2000 counts/rev'),
        ('pole-cpr', 'pole encoder', 'wrong pole cpr', 'set pole_cpr: 2000'),
        ('pole-zero', 'pole encoder', 'pole zero off by a quarter turn', 'power-cycle'),
    ],
)
def test_each_miswired_rig_fails_naming_the_fault_and_the_fix(
    fw: str, fault: str, failed: str, words: str, fix: str
) -> None:
    report, emu, link, _ = check(fw, fault)
    assert not report.ok
    assert [s.name for s in report.failed()] == [failed]
    assert report.steps[-1].name == failed  # stopped there
    bad = step(report, failed)
    assert any(words in line for line in bad.saw), bad.saw
    assert any(fix in line for line in bad.todo), bad.todo
    with pytest.raises(ValueError, match=f'not written: failed step.*{failed}'):
        rc.params_document(report, {}, rc.Expect())
    assert_safe(emu, link, reversed_motor=fault == 'motor-sign')
    if fault == 'motor-sign':  # the pulse stopped at 5 mm the wrong way
        assert 'moved -5' in bad.saw[0]
    else:
        assert link.peak_torque == 0.0  # failed before the pulse: nothing energised


@pytest.mark.parametrize('fw', FIRMWARES)
@pytest.mark.parametrize(
    'fault, where, finding, words',
    [
        ('cart-encoder', 'cart encoder', 'torque_sign', 'cart encoder reversed'),
        ('pole-encoder', 'pole encoder', 'pole_sign', 'pole encoder reversed'),
    ],
)
def test_a_reversed_encoder_warns_and_the_params_fix_it(
    fw: str, fault: str, where: str, finding: str, words: str
) -> None:
    report, emu, link, _ = check(fw, fault)
    assert report.ok
    s = step(report, where)
    assert s.status == rc.WARN and any(words in line for line in s.saw), s.saw
    assert any(f'{finding} -1 is written to the params' in line for line in s.todo), s.todo
    assert report.findings[finding] == -1
    doc = rc.params_document(report, {}, rc.Expect())  # the fix: the file carries the sign
    assert doc['/**/can_bridge']['ros__parameters'][finding] == -1  # from nothing: any ns
    if fault == 'cart-encoder':  # the pulse went along the reversed axis: still toward +x
        assert 'moved +5' in step(report, 'torque sign').saw[0]
    assert_safe(emu, link)


@pytest.mark.parametrize(
    'fw_version, words',
    [((0, 6, 11), 'no flat endpoint list'), ((0, 7, 0), 'is not supported')],
)
def test_an_unknown_firmware_is_refused_with_the_version_seen(fw_version, words) -> None:
    report, emu, link, _ = check('0.6', fw_version=fw_version)
    bad = step(report, 'firmware')
    assert bad.status == rc.FAIL and report.steps[-1] is bad
    version = '.'.join(map(str, fw_version))
    assert any(words in line and version in line for line in bad.saw), bad.saw
    assert bad.todo == [rc.firmware_fix(bad.saw[-1])] and '--endpoints' in bad.todo[0]
    assert_safe(emu, link)


def test_a_protocol_the_drive_does_not_speak_is_refused() -> None:
    report, *_ = check('0.5', expect=rc.Expect(protocol='0.6'))
    bad = step(report, 'firmware')
    assert bad.status == rc.FAIL and 'protocol 0.6 was asked for' in bad.saw[0]
    assert 'set protocol: auto' in bad.todo[0]


def _reply(node: int, cmd: int) -> can.Message:
    return can.Message(
        arbitration_id=p.arbitration_id(node, cmd), data=bytes(8), is_extended_id=False
    )


def test_every_firmware_refusal_gets_its_own_fix() -> None:
    """detect_firmware's refusals, from the replies that cause them, each with its fix."""
    v06 = can.Message(  # Get_Version: protocol 2, hw 4.4.0, fw 0.6.10
        arbitration_id=p.arbitration_id(1, p.Cmd06.GET_VERSION),
        data=bytes([2, 4, 4, 0, 0, 6, 10, 0]),
        is_extended_id=False,
    )
    count = p.Cmd.GET_ENCODER_COUNT
    cases = [
        ([_reply(0, count), _reply(0, p.Cmd06.GET_VERSION)], 'answered both', 'own node id'),
        ([_reply(0, count)], 'answered neither', 'check the node ids'),
        ([_reply(0, count), v06], 'no flat endpoint list', '--endpoints'),  # hw 4.4: none
    ]
    for replies, words, fix in cases:
        with pytest.raises(p.UnsupportedFirmware) as err:
            p.detect_firmware(replies, [0, 1])
        fault = str(err.value)
        assert words in fault, fault
        assert fix in rc.firmware_fix(fault)
    table = p.shipped_endpoints()[0]
    major, minor, variant = (int(t) for t in table.hw_version.split('.'))
    good = can.Message(
        arbitration_id=p.arbitration_id(1, p.Cmd06.GET_VERSION),
        data=bytes([2, major, minor, variant, *map(int, table.fw_version.split('.')), 0]),
        is_extended_id=False,
    )
    with pytest.raises(p.UnsupportedFirmware, match='different firmware') as err:
        p.detect_firmware([_reply(0, count), good], [0, 1])
    assert 'same firmware generation' in rc.firmware_fix(str(err.value))


def test_a_wrong_node_id_fails_the_bus_step() -> None:
    report, emu, link, _ = check('0.5', expect=rc.Expect(pole_node=3))
    bad = step(report, 'bus')
    assert bad.status == rc.FAIL and len(report.steps) == 1
    assert 'no heartbeat from node 3' in bad.saw[-1] and 'node id' in bad.todo[0]


@pytest.mark.parametrize('fw', FIRMWARES)
def test_swapped_node_ids_are_named_with_the_swap_as_the_fix(fw: str) -> None:
    """The params' motor_node is the pole's drive and pole_node the motor's (or the cables).

    The cart move then shows on the pole_node: the check names the swap, not a dead encoder.
    """
    report, emu, link, _ = check(fw, expect=rc.Expect(motor_node=1, pole_node=0))
    bad = step(report, 'cart encoder')
    assert bad.status == rc.FAIL and report.steps[-1] is bad
    assert any('motor_node and pole_node swapped' in line for line in bad.saw), bad.saw
    assert any('set motor_node: 0 and pole_node: 1' in line for line in bad.todo), bad.todo
    assert link.peak_torque == 0.0
    assert_safe(emu, link)


def test_a_cart_encoder_that_does_not_count_is_not_called_a_swap() -> None:
    """The cart not moved (the hand skips the move): the encoder/cable message, not the swap."""

    class Still(ScriptedHand):
        def __init__(self, emu):
            super().__init__(emu)
            self.poses['cart_move'] = self.poses['cart_start']

    report, *_ = check('0.5', hand=Still)
    bad = step(report, 'cart encoder')
    assert bad.status == rc.FAIL and 'hardly counted' in bad.saw[-1]
    assert not any('swapped' in line for line in bad.saw)
    assert 'motor_node' in bad.todo[0]


@pytest.mark.parametrize('fw', FIRMWARES)
def test_a_pole_zero_off_by_half_a_turn_powered_on_upright(fw: str) -> None:
    report, emu, link, _ = check(fw, pole_zero_angle=0.0)  # the drive counts from upright
    bad = step(report, 'pole encoder')
    assert bad.status == rc.FAIL
    assert any('pole zero off by 180 deg' in line for line in bad.saw), bad.saw
    assert any('let the pole hang still and power-cycle' in line for line in bad.todo)
    assert link.peak_torque == 0.0


def test_06_drive_cpr_read_by_sdo_must_match_the_params() -> None:
    x = rc.Expect(cart_cpr=2000)
    report, emu, link, _ = check('0.6', expect=x)
    bad = step(report, 'firmware')
    assert bad.status == rc.FAIL
    assert any(
        'the drive counts 500 per rev' in line and 'cart_cpr 2000' in line for line in bad.saw
    )
    assert any('set cart_cpr: 500' in line for line in bad.todo)


def test_06_watchdog_read_by_sdo() -> None:
    report, *_ = check('0.6', watchdog_enabled=True, watchdog_timeout_s=0.15)
    fw = step(report, 'firmware')
    assert any('node 0 (SDO): cpr 500, watchdog on (timeout 0.15 s)' in line for line in fw.saw)
    report, *_ = check('0.6')
    assert step(report, 'firmware').status == rc.WARN  # off: said, with the fix


def test_no_yes_no_torque() -> None:
    class Declines(ScriptedHand):
        def __init__(self, emu):
            super().__init__(emu, confirm='y')

    report, emu, link, _ = check('0.5', hand=Declines)
    bad = step(report, 'torque sign')
    assert bad.status == rc.FAIL and 'not confirmed' in bad.saw[0]
    assert link.peak_torque == 0.0 and link.closed_loop_s == 0.0
    assert not any(
        m.arbitration_id & 0x1F == p.Cmd.SET_AXIS_STATE and m.data[0] == 8 for m in link.sent
    )


def test_a_drive_error_before_the_pulse_stops_it_with_the_error_named() -> None:
    class Undervolts(ScriptedHand):
        def ask(self, key, text):
            if key == 'cart_free':
                self.emu.undervoltage()
            return super().ask(key, text)

    for fw, name in (('0.5', 'DC_BUS_UNDER_VOLTAGE'), ('0.6', 'DC_BUS_UNDER_VOLTAGE')):
        report, emu, link, _ = check(fw, hand=Undervolts)
        bad = step(report, 'torque sign')
        assert bad.status == rc.FAIL and 'did not enter closed loop' in bad.saw[0]
        assert name in bad.saw[0]
        assert link.peak_torque == 0.0
        assert_safe(emu, link)


def test_another_host_driving_the_motor_stops_the_check() -> None:
    class Intruder(ScriptedHand):
        def ask(self, key, text):
            if key == 'pole_hang':
                e = self.emu
                for msg in (
                    p.set_controller_mode(0),
                    p.set_axis_state(0, p.AxisState.CLOSED_LOOP_CONTROL),
                ):
                    e.handle(msg)
            return super().ask(key, text)

    report, emu, link, _ = check('0.5', hand=Intruder)
    bad = report.steps[-1]
    assert bad.status == rc.FAIL and 'did not arm it' in bad.saw[0]
    assert emu.cart.state == p.AxisState.IDLE and emu.cart.input_torque == 0.0


def test_pulse_bounds_are_enforced() -> None:
    for bad in (
        {'pulse_torque_nm': rc.MAX_PULSE_TORQUE_NM * 1.01},
        {'pulse_current_a': 6.0},
        {'pulse_s': 1.0},
        {'pulse_torque_nm': 0.0},
        {'pole_node': 0},
    ):
        with pytest.raises(ValueError):
            rc.Expect(**bad)


def test_cli_drill_writes_a_params_file_or_nothing(tmp_path, capsys) -> None:
    from fdtsmc_ros.cli import rig

    out = tmp_path / 'checked.yaml'
    assert rig.main(['check', '--drill', '--firmware', '0.6', '--out', str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    # the whole base file (config/rig.yaml), its /**/ keys kept: it loads under a namespace
    assert list(doc) == ['/**/fdtsmc_controller', '/**/mcap_recorder', '/**/can_bridge']
    assert doc['/**/can_bridge']['ros__parameters']['protocol'] == '0.6'
    assert files.section(out, '/r1/can_bridge')['protocol'] == '0.6'
    text = capsys.readouterr().out
    assert 'written:' in text and 'rig.launch.xml params:=' in text
    out2 = tmp_path / 'bad.yaml'
    assert rig.main(['check', '--drill', 'pole-zero', '--out', str(out2)]) == 1
    assert not out2.exists()
    assert 'pole zero off by a quarter turn' in capsys.readouterr().out
