"""The pty hub: python-can slcan on pseudo-terminals, within one process and across processes."""

import math
import os
import subprocess
import sys
import time

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmingConfig, ArmingSequence, ArmPhase
from fdtsmc_ros.can.axis_monitor import AxisMonitor
from fdtsmc_ros.can.buses import FastSlcanBus
from fdtsmc_ros.emulator.emulator import process_command
from fdtsmc_ros.emulator.pty_hub import PtyHub, bench, open_bus, valid_frame_line

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(
    'line, ok',
    [
        (b't1238' + b'00' * 8, True),
        (b't7FF0', True),
        (b'T1FFFFFFF2abcd', True),
        (b'r0290', True),
        (b'R000000010', True),
        (b't8000', False),  # id beyond 11 bits
        (b't1239' + b'00' * 9, False),  # DLC 9
        (b't1232abc', False),  # odd data length
        (b't12', False),
        (b'tXYZ0', False),
        (b'r0298' + b'00', False),
        (b'', False),
        (b'O', False),
        (b'T2000000000', False),
    ],
)
def test_frame_line_validation(line: bytes, ok: bool) -> None:
    assert valid_frame_line(line) is ok


def recv_all(bus: can.BusABC, n: int, timeout: float = 2.0) -> list[can.Message]:
    out, end = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        msg = bus.recv(0.05)
        if msg is not None:
            out.append(msg)
    return out


def test_frames_reach_every_other_open_port() -> None:
    with PtyHub(3) as hub:
        a, b, c = (open_bus('slcan', path, bitrate=1_000_000) for path in hub.paths)
        try:
            assert hub.wait_open()
            sent = [
                p.set_input_torque(0, 0.25),
                p.poll(p.Cmd.GET_ENCODER_COUNT, 1),
                can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b'\x01'),
            ]
            for msg in sent:
                a.send(msg)
            for bus in (b, c):
                got = recv_all(bus, 3)
                assert [
                    (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))
                    for m in got
                ] == [
                    (0x00E, False, False, 8, bytes.fromhex('0000803e00000000')),
                    (0x02A, False, True, 0, b''),
                    (0x1ABCDE, True, False, 1, b'\x01'),
                ]
                assert p.decode(got[0]) == p.SetInputTorque(0, 0.25)
            assert a.recv(0.1) is None  # no echo to the sender
            assert hub.stats.forwarded == 3
            c.shutdown()  # sends 'C': port closed
            time.sleep(0.05)
            b.send(p.clear_errors(0))
            assert [m.arbitration_id for m in recv_all(a, 1)] == [0x018]
            assert not hub.ports[2].open and hub.ports[1].open
        finally:
            a.shutdown()
            b.shutdown()


def test_malformed_lines_get_bel_and_are_counted() -> None:
    with PtyHub(2) as hub:
        fd = os.open(hub.paths[0], os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b'O\rt12\rV\r')
            time.sleep(0.1)
            assert os.read(fd, 100) == b'\r\aV1013\r'
            assert hub.stats.malformed == 1 and hub.stats.forwarded == 0
        finally:
            os.close(fd)


def test_two_processes_exchange_frames() -> None:
    result = bench(pings=100, burst=1000)
    # Behaviour only: every frame arrives and every ping is answered; the hub's speed
    # (frames/s, round trip) is a figure of `fdtsmc bench`, not a test threshold.
    assert result['burst_received'] == 1000 and result['dropped'] == 0
    assert result['rtt_median_ms'] > 0.0


def test_emulator_process_arms_and_moves_over_slcan() -> None:
    with PtyHub(2) as hub:
        emu = subprocess.Popen(
            process_command(hub.paths[1], '--watchdog-timeout', '0.3', '--duration', '8'),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        host = None
        try:
            assert 'emulated ODrive' in emu.stdout.readline()
            host = open_bus('slcan', hub.paths[0], bitrate=1_000_000)
            mons = {0: AxisMonitor(0), 1: AxisMonitor(1)}
            t0 = time.monotonic()

            def pump(duration: float, poll: bool = True) -> list[p.Record]:
                recs, end = [], time.monotonic() + duration
                next_poll = 0.0
                while time.monotonic() < end:
                    now = time.monotonic()
                    if poll and now >= next_poll:
                        host.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0))
                        host.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 1))
                        next_poll = now + 0.01
                    msg = host.recv(0.002)
                    if msg is not None:
                        rec = p.decode(msg, nodes={0, 1}, cmds=p.FROM_DRIVE)
                        mons[rec.node_id].on_record(rec, time.monotonic() - t0)
                        recs.append(rec)
                return recs

            recs = pump(1.0)
            beats = [r for r in recs if isinstance(r, p.Heartbeat) and r.node_id == 0]
            assert 7 <= len(beats) <= 12  # 100 ms period, real time
            assert {r.axis_state for r in beats} == {p.AxisState.IDLE}
            counts = [r for r in recs if isinstance(r, p.EncoderCount)]
            assert len(counts) > 50 and all(r.shadow_count == 0 for r in counts)

            seq = ArmingSequence(ArmingConfig(vel_limit_rev_s=50.0, current_limit_a=10.0))
            for msg in seq.request(time.monotonic() - t0, mons).frames:
                host.send(msg)
            for _ in range(100):
                pump(0.01)
                step = seq.update(time.monotonic() - t0, mons)
                if step.phase is not ArmPhase.ARMING:
                    break
            assert step.phase is ArmPhase.ARMED, step

            host.send(p.set_input_torque(0, 0.01))  # 0.8 N on the cart
            pump(0.3)
            assert mons[0].count > 20  # the cart moved forwards
            assert mons[1].count != 0  # and the pole swung
            for msg in seq.disarm().frames:
                host.send(msg)
            pump(0.25)
            assert mons[0].state == p.AxisState.IDLE and mons[0].error == 0

            pump(0.6, poll=False)  # starve the watchdog
            assert mons[0].error == p.AxisError.WATCHDOG_TIMER_EXPIRED
            assert math.isfinite(mons[0].pos_rev)  # estimates flowed too
        finally:
            if host is not None:
                host.shutdown()
            emu.terminate()
            _, err = emu.communicate(timeout=5)
        assert emu.returncode == 0, err
        assert 'stopped at' in err


def test_hub_cli_prints_paths(tmp_path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fdtsmc_ros.emulator.pty_hub',
            '--ports',
            '3',
            '--link',
            str(tmp_path / 'vcan'),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        paths = [proc.stdout.readline().strip() for _ in range(3)]
        assert all(path.startswith('/dev/pts/') for path in paths)
        assert os.path.realpath(tmp_path / 'vcan2') == paths[2]
        a, b = open_bus('slcan', str(tmp_path / 'vcan0')), open_bus('slcan', paths[1])
        time.sleep(0.2)  # the hub sees both opens
        a.send(p.estop(5))
        got = recv_all(b, 1)
        a.shutdown()
        b.shutdown()
        assert [m.arbitration_id for m in got] == [0x0A2]
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=5)
    assert proc.returncode == 0 and 'forwarded 1' in err
    assert not (tmp_path / 'vcan0').exists()


def test_slcan_fast_interoperates_with_stock_slcan() -> None:
    with PtyHub(2) as hub:
        fast = open_bus('slcan-fast', hub.paths[0], bitrate=1_000_000)
        stock = open_bus('slcan', hub.paths[1])
        try:
            assert isinstance(fast, FastSlcanBus) and hub.wait_open()
            frames = [p.encoder_count(1, -2, 499), p.poll(p.Cmd.GET_IQ, 0), p.heartbeat(0, 0, 8)]
            for msg in frames:
                stock.send(msg)
            got = recv_all(fast, 3)
            assert [(m.arbitration_id, m.is_remote_frame, bytes(m.data)) for m in got] == [
                (0x02A, False, bytes.fromhex('FEFFFFFFF3010000')),
                (0x014, True, b''),
                (0x001, False, bytes.fromhex('0000000008000000')),
            ]
            fast.send(p.set_input_torque(0, -1.0))
            assert p.decode(recv_all(stock, 1)[0]) == p.SetInputTorque(0, -1.0)
            t0 = time.monotonic()
            assert fast.recv(0.1) is None  # timeout honoured, no busy return
            assert 0.09 < time.monotonic() - t0 < 0.5
        finally:
            fast.shutdown()
            stock.shutdown()


def test_two_processes_with_slcan_fast() -> None:
    result = bench(pings=100, burst=2000, interface='slcan-fast')
    assert result['burst_received'] == 2000 and result['dropped'] == 0
    assert result['rtt_median_ms'] > 0.0  # speed: fdtsmc bench


def test_nothing_a_client_may_be_reading_is_discarded() -> None:
    """The replies to a client's configuration commands survive its open command.

    The hub used to flush a port's input on its first ``O``: a client that had seen the
    reply to ``S8`` ready (select) then read nothing, and pyserial raised "device reports
    readiness to read but returned no data" (a clean-clone CI, on a loaded host).
    """
    with PtyHub(2) as hub:
        fd = os.open(hub.paths[0], os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b'C\rS8\r')
            time.sleep(0.1)  # the hub's OKs are in the pty, readable
            os.write(fd, b'O\r')
            time.sleep(0.1)
            assert os.read(fd, 100) == b'\r\r\r'  # C, S8 and O each answered
        finally:
            os.close(fd)


def test_a_new_user_never_reads_frames_queued_for_an_old_one() -> None:
    """An old user's unread frames are gone once a new one sends C.

    Raw fds: pyserial's own open would empty the pty's input and hide what the hub does.
    """
    with PtyHub(2) as hub:
        old = os.open(hub.paths[0], os.O_RDWR | os.O_NOCTTY)
        peer = open_bus('slcan', hub.paths[1], bitrate=1_000_000)
        try:
            os.write(old, b'O\r')
            assert hub.wait_open()
            peer.send(p.estop(3))  # queued for the old user, never read
            time.sleep(0.1)
            os.close(old)  # died without C
            new = os.open(hub.paths[0], os.O_RDWR | os.O_NOCTTY)
            try:
                os.write(new, b'C\rS8\rO\r')
                time.sleep(0.1)
                peer.send(p.clear_errors(0))
                time.sleep(0.1)
                got = os.read(new, 1000)
                assert b't062' not in got and b't018' in got, got  # estop(3) gone
            finally:
                os.close(new)
        finally:
            peer.shutdown()
