"""``fdtsmc rig check`` over a real python-can bus on the wall clock (``BusLink``).

In process: the emulated drive runs in its real-time runner on a thread, on a python-can
``virtual`` channel; the check talks to it through a second bus on that channel, as it
would to ``can0``; the hand moves the rig through the runner (``request_hand``). Across
processes: the emulator (``python -m fdtsmc_ros.emulator.emulator --miswire ...``) on one
port of the pty hub, the check on another over slcan, the hand written to the emulator's
stdin (``hand POLE CART``). Wall clock, threads, processes: the ``ros`` tier.
"""

from __future__ import annotations

from dataclasses import replace
import itertools
import threading
import time

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can import rig_check as rc
from fdtsmc_ros.emulator.emulator import miswired, process_command
from fdtsmc_ros.emulator.emulator_config import EmulatorConfig
from fdtsmc_ros.emulator.emulator_runner import run_realtime
from fdtsmc_ros.emulator.odrive_firmware import OdriveEmulator
from fdtsmc_ros.emulator.sim_link import ScriptedHand

pytestmark = pytest.mark.ros

_channels = itertools.count()


class ThreadHand(ScriptedHand):
    """The scripted hand, its poses handed to the runner's thread."""

    def move(self, pole=None, cart=None) -> None:
        self.emu.request_hand(pole=pole, cart=cart)
        time.sleep(0.01)  # applied within a plant step (1 ms)


def run_check(fw: str, *faults: str, **cfg) -> tuple[rc.Report, OdriveEmulator, list[float]]:
    channel = f'rig-check-{next(_channels)}'
    drive_bus = can.Bus(interface='virtual', channel=channel)
    host = can.Bus(interface='virtual', channel=channel)
    config = miswired(replace(EmulatorConfig(), firmware=fw, watchdog_enabled=True, **cfg), faults)
    emu = OdriveEmulator(drive_bus, config)
    torques: list[float] = []
    emu.on_event = lambda ev: torques.append(ev['torque']) if ev.get('event') == 'plant' else None
    emu.config = replace(emu.config, plant_event_period_s=0.001)
    stop = threading.Event()
    runner = threading.Thread(target=run_realtime, args=(emu, stop), daemon=True)
    runner.start()
    try:
        report = rc.RigCheck(rc.BusLink(host), ThreadHand(emu)).run()
        time.sleep(0.15)  # a last heartbeat
    finally:
        stop.set()
        runner.join(2.0)
        host.shutdown()
        drive_bus.shutdown()
    return report, emu, torques


@pytest.mark.parametrize('fw', ('0.5', '0.6'))
def test_a_correct_rig_over_the_bus(fw: str) -> None:
    report, emu, torques = run_check(fw)
    assert report.ok, [(s.name, s.status, s.saw) for s in report.steps]
    assert report.findings['protocol'] == fw
    fw_step = next(s for s in report.steps if s.name == 'firmware')
    if fw == '0.5':  # its watchdog expired while nothing fed it: the check says it is on
        assert any('own watchdog is on' in line for line in fw_step.saw), fw_step.saw
    else:
        assert any('watchdog on' in line for line in fw_step.saw), fw_step.saw
    assert max(abs(t) for t in torques) <= rc.Expect().pulse_torque_nm + 1e-9
    assert emu.cart.state == p.AxisState.IDLE and emu.cart.input_torque == 0.0


@pytest.mark.parametrize(
    'fault, words',
    [
        ('motor-sign', 'motor sign swapped'),
        ('pole-zero', 'pole zero off by a quarter turn'),
        ('pole-cpr', 'wrong pole cpr'),
    ],
)
def test_miswired_rigs_over_the_bus(fault: str, words: str) -> None:
    report, emu, _ = run_check('0.6', fault)
    assert not report.ok
    assert any(words in line for line in report.faults()), report.faults()
    assert emu.cart.state == p.AxisState.IDLE and emu.cart.input_torque == 0.0


# ---------------------------------------------------------------- across processes


class ProcessHand(ScriptedHand):
    """The scripted hand, its poses written to the emulator process's stdin (``hand P C``)."""

    def __init__(self, proc) -> None:
        self.proc = proc
        super().__init__(emu=_Emu(), move_m=0.10)

    def move(self, pole=None, cart=None) -> None:
        line = 'hand' if pole is None else f'hand {pole!r} {cart!r}'
        self.proc.stdin.write(line + '\n')
        self.proc.stdin.flush()
        time.sleep(0.05)  # read, queued, applied within a plant step


class _Emu:
    """What ScriptedHand reads of its emulator: the track (the process's default, 0.4 m)."""

    class config:  # noqa: N801 - mirrors EmulatorConfig's attribute
        track_half_length_m = 0.4


@pytest.mark.parametrize(
    'firmware, miswire, words',
    [
        ('0.5', None, None),
        ('0.6', 'motor-sign', 'motor sign swapped'),
        ('0.5', 'pole-zero', 'pole zero off by a quarter turn'),
    ],
)
def test_rig_check_across_processes_over_slcan(tmp_path, firmware, miswire, words) -> None:
    """The emulator in its own process on a pty hub port, the check on another (slcan)."""
    import os
    import subprocess

    from rosproc import ROOT

    from fdtsmc_ros.can.buses import open_bus
    from fdtsmc_ros.runs.procs import start_pty_hub

    env = dict(os.environ, PYTHONUNBUFFERED='1')
    hub, paths = start_pty_hub(tmp_path, 2, env=env, cwd=ROOT)
    cmd = process_command(
        paths[1],
        '--rig',
        'ideal',
        '--firmware',
        firmware,
        '--watchdog-timeout',
        '0.15',
        '--control',
        *(('--miswire', miswire) if miswire else ()),
        interface='slcan-fast',
    )
    emu = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    bus = None
    try:
        assert 'emulated ODrive' in emu.stdout.readline()
        bus = open_bus('slcan-fast', paths[0])
        report = rc.RigCheck(rc.BusLink(bus), ProcessHand(emu)).run()
    finally:
        if bus is not None:
            bus.shutdown()
        emu.terminate()
        emu.wait(5)
        hub.stop()
    if words is None:
        assert report.ok, [(s.name, s.status, s.saw) for s in report.steps]
        assert report.findings['protocol'] == firmware
        assert 'moved +5' in next(s for s in report.steps if s.name == 'torque sign').saw[0]
    else:
        assert not report.ok
        assert any(words in line for line in report.faults()), report.faults()
