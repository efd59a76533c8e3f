"""`fdtsmc rig check` without ROS: a guided bring-up of a real rig (or the emulator) over CAN.

Each step says what it checks, what it saw and what to do: the bus and both drives; the
firmware (``protocol.detect_firmware``: never a guess; on 0.6 the drive's cpr and watchdog
read by SDO); the cart encoder's cpr and sign (the user moves the cart a stated distance);
the pole's cpr, sign and zero (hanging, a quarter turn toward +x, upright: half a turn from
hanging); the torque sign (a short, current-limited pulse after an explicit "yes"); the
track ends (by hand). The findings become the ``can_bridge`` section of a params file the
rig launch loads; a failed step means no file (``params_document`` refuses).

Safety: nothing energises before the torque step's "yes". The pulse is bounded three ways
(``MAX_PULSE_TORQUE_NM``, ``MAX_PULSE_CURRENT_A`` and ``MAX_PULSE_S``, checked when an
``Expect`` is made) and stops early once the cart has moved ``pulse_stop_m`` either way; a
drive error, the axis leaving closed loop or a missing count reply during it stops it too.
Every way out of the pulse, and of the whole check (an exception, Ctrl-C), sends zero
torque then IDLE. Outside the pulse, a motor axis seen in closed loop (another host driving
it) stops the check with zero torque and IDLE.

The user is an interface (``User``: ``say`` and ``ask(key, text)``), so tests script it with
a hand acting on the emulator; the bus is a ``Link`` (``send``, ``recv``, ``now``): a
python-can bus on the wall clock (``BusLink``) or the emulator in simulated time.
"""

from __future__ import annotations

from collections.abc import Callable
import copy
from dataclasses import dataclass, field
import math
import time
from typing import Any
from typing import Protocol as Interface

import can

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.model.names import BRIDGE_NODE, CONTROLLER_NODE
from fdtsmc_ros.params import files

PASS, WARN, FAIL = 'pass', 'warn', 'fail'
#: Hard bounds on the torque pulse, whatever the command line asks (N m, A, s).
MAX_PULSE_TORQUE_NM = 0.1
MAX_PULSE_CURRENT_A = 5.0
MAX_PULSE_S = 0.5
PULSE_PERIOD_S = 0.005  # a torque command and a count poll this often during the pulse


class User(Interface):
    """Who reads the steps and moves the rig: a terminal, or a test's script."""

    def say(self, text: str) -> None: ...

    def ask(self, key: str, text: str) -> str: ...


class Link(Interface):
    """Frames to and from the drives, and the time they are on."""

    def send(self, msg: can.Message) -> None: ...

    def recv(self, timeout: float) -> can.Message | None: ...

    def now(self) -> float: ...


class BusLink:
    """A python-can bus on the wall clock (a real rig, or the emulator in another process)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)

    def recv(self, timeout: float) -> can.Message | None:
        return self.bus.recv(timeout=max(0.0, timeout))

    def now(self) -> float:
        return time.monotonic()


@dataclass(frozen=True)
class Expect:
    """What the rig should be (the params the launch would use) and how to test it."""

    motor_node: int = 0
    pole_node: int = 1
    cart_cpr: int = 500
    pole_cpr: int = 500
    pulley_radius: float = 0.0125
    gear_ratio: float = 1.0
    protocol: str = 'auto'
    move_m: float = 0.10  # the cart move asked for
    pulse_torque_nm: float = 0.02
    pulse_current_a: float = 1.0
    pulse_vel_limit: float = 1.0  # motor rev/s, during the pulse
    pulse_s: float = 0.2
    pulse_stop_m: float = 0.005  # the pulse ends once the cart moved this far
    margin_m: float = 0.03  # track_limit = nearest end - margin
    endpoints: tuple[p.Endpoints, ...] | None = None

    def __post_init__(self) -> None:
        for name, value, high in (
            ('pulse_torque_nm', self.pulse_torque_nm, MAX_PULSE_TORQUE_NM),
            ('pulse_current_a', self.pulse_current_a, MAX_PULSE_CURRENT_A),
            ('pulse_s', self.pulse_s, MAX_PULSE_S),
        ):
            if not 0.0 < value <= high:
                raise ValueError(f'{name} must be in (0, {high}], got {value}')
        if not 0.0 < self.pulse_vel_limit <= 5.0:
            raise ValueError(f'pulse_vel_limit must be in (0, 5] rev/s, got {self.pulse_vel_limit}')
        if not 0.001 <= self.pulse_stop_m <= 0.05:
            raise ValueError(f'pulse_stop_m must be in [0.001, 0.05] m, got {self.pulse_stop_m}')
        if not 0.02 <= self.move_m <= 0.5:
            raise ValueError(f'move_m must be in [0.02, 0.5] m, got {self.move_m}')
        for name in ('cart_cpr', 'pole_cpr'):
            if getattr(self, name) < 8:
                raise ValueError(f'{name} must be at least 8, got {getattr(self, name)}')
        if self.motor_node == self.pole_node:
            raise ValueError(f'motor_node and pole_node are both {self.motor_node}')
        if self.protocol not in p.PROTOCOL_CHOICES:
            raise ValueError(f'protocol must be one of {p.PROTOCOL_CHOICES}, got {self.protocol!r}')

    def cart_counts_per_m(self) -> float:
        return self.gear_ratio / (2 * math.pi * self.pulley_radius) * self.cart_cpr


@dataclass
class Step:
    """One step's outcome: what it checked, what it saw, what to do, and its findings."""

    name: str
    checks: str
    status: str = PASS
    saw: list[str] = field(default_factory=list)
    todo: list[str] = field(default_factory=list)
    findings: dict[str, Any] = field(default_factory=dict)

    def fail(self, fault: str, fix: str) -> None:
        self.status = FAIL
        self.saw.append(fault)
        self.todo.append(fix)

    def warn(self, fault: str, fix: str) -> None:
        if self.status == PASS:
            self.status = WARN
        self.saw.append(fault)
        self.todo.append(fix)


class StepFailed(Exception):
    """A step that cannot go on: what was seen (``fault``) and what to do (``fix``)."""

    def __init__(self, fault: str, fix: str = 'fix the above and run the check again') -> None:
        super().__init__(fault)
        self.fault, self.fix = fault, fix


@dataclass
class Report:
    """Every step run, and the params found (valid only when no step failed)."""

    steps: list[Step] = field(default_factory=list)
    protocol: p.Protocol | None = None

    @property
    def ok(self) -> bool:
        return len(self.steps) == len(STEPS) and all(s.status != FAIL for s in self.steps)

    @property
    def findings(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for s in self.steps:
            out.update(s.findings)
        return out

    def failed(self) -> list[Step]:
        return [s for s in self.steps if s.status == FAIL]

    def faults(self) -> list[str]:
        """Every fault seen in a failed step (what a test or a summary names)."""
        return [line for s in self.failed() for line in s.saw]


#: (name, what it checks) of every step, in order.
STEPS = (
    ('bus', 'the bus is up and both drives send heartbeats'),
    ('firmware', 'firmware and protocol detected from the drives'),
    ('cart encoder', 'cart cpr and sign: a move of the cart by hand'),
    ('pole encoder', 'pole cpr, sign and zero: hanging, a quarter turn, upright'),
    ('torque sign', 'a short current-limited pulse moves the cart toward +x'),
    ('track ends', 'both end stops, by hand: the track limit'),
)


#: What to do about each refusal of ``protocol.detect_firmware`` (words of its message).
FIRMWARE_FIXES = (
    ('was asked for', 'set protocol: auto in the params file (or --protocol auto); rerun'),
    ('answered both', 'give every device on the bus its own node id; rerun'),
    ('answered neither', 'check the node ids, the bitrate and that the drives are powered; rerun'),
    ('different firmware', 'update both drives to the same firmware generation; rerun'),
)


def firmware_fix(fault: str) -> str:
    """The fix for a firmware refusal: by its words; else a firmware without endpoint ids."""
    return next(
        (fix for words, fix in FIRMWARE_FIXES if words in fault),
        'update the drive to a supported firmware, or pass its flat_endpoints.json '
        '(--endpoints); rerun',
    )


def _nearest_zero(count: int, cpr: int) -> int:
    """``count`` modulo ``cpr``, as the residue nearest 0 (-cpr/2 .. cpr/2)."""
    r = count % cpr
    return r - cpr if r > cpr // 2 else r


class RigCheck:
    """Runs the steps in order against ``link`` with ``user``; ``run()`` returns the report."""

    def __init__(self, link: Link, user: User, expect: Expect | None = None) -> None:
        self.link = link
        self.user = user
        self.x = expect or Expect()
        self.proto: p.Protocol = p.V05  # until the firmware step; 0.5 and 0.6 share zero/IDLE
        self.torque_sign = 1
        self.heartbeats: dict[int, p.Heartbeat] = {}
        self.pulsing = False
        self.quiet_until = -math.inf  # closed-loop heartbeats in flight after a stop
        self.errors: dict[int, p.ErrorStatus] = {}

    # ------------------------------------------------------------ bus helpers

    def _take(self, msg: can.Message) -> p.Record | None:
        try:
            rec = self.proto.decode(msg, nodes=self.nodes, cmds=self.proto.from_drive)
        except p.FrameError:
            return None
        if isinstance(rec, p.Heartbeat):
            self.heartbeats[rec.node_id] = rec
            if (
                rec.node_id == self.x.motor_node
                and not self.pulsing
                and rec.axis_state == p.AxisState.CLOSED_LOOP_CONTROL
                and self.link.now() > self.quiet_until
            ):
                self._stop_motor()
                raise StepFailed(
                    f'node {rec.node_id} is in CLOSED_LOOP_CONTROL although this check did not '
                    'arm it (another host or tool is driving it): zero torque and IDLE sent',
                    'stop every other program on the bus (the bridge, odrivetool), rerun',
                )
        elif isinstance(rec, p.ErrorStatus):
            self.errors[rec.node_id] = rec
        return rec

    @property
    def nodes(self) -> frozenset[int]:
        return frozenset((self.x.motor_node, self.x.pole_node))

    def _wait(self, seconds: float, until: Callable[[p.Record], bool] | None = None) -> bool:
        """Read frames for ``seconds`` (or until ``until`` holds for one); True if it did."""
        end = self.link.now() + seconds
        while (left := end - self.link.now()) > 0:
            msg = self.link.recv(min(left, 0.01))
            if msg is None:
                continue
            rec = self._take(msg)
            if rec is not None and until is not None and until(rec):
                return True
        return until is None

    def drain(self) -> None:
        while (msg := self.link.recv(0.0)) is not None:
            self._take(msg)

    def _poll_count(self, node: int, cpr: int, timeout: float = 0.1) -> int | None:
        self.drain()
        self.link.send(self.proto.count_poll(node))
        box: list[int] = []

        def reply(rec: p.Record) -> bool:
            c = self.proto.counts(rec, cpr) if rec.node_id == node else None
            if c is not None:
                box.append(c)
            return c is not None

        return box[0] if self._wait(timeout, reply) else None

    def count(self, node: int, cpr: int, still: int | None = None) -> int:
        """The axis's count now: median of three polls (StepFailed if silent or moving).

        ``still``: the most the three may differ (the part is held still), in counts.
        """
        got = [c for _ in range(3) if (c := self._poll_count(node, cpr)) is not None]
        if not got:
            poll = 'Get_Encoder_Count' if self.proto.firmware == '0.5' else 'Get_Encoder_Estimates'
            raise StepFailed(
                f'node {node} did not answer its count poll ({poll})',
                'check the node id and that the drive is powered; rerun',
            )
        if still is not None and max(got) - min(got) > still:
            raise StepFailed(
                f'node {node} was moving while it should be still: counts {got}',
                'hold it still at the pose asked for, then press Enter; rerun',
            )
        return sorted(got)[len(got) // 2]

    def _hold(self, key: str, text: str) -> None:
        self.user.ask(key, text + ' Hold it still and press Enter.')
        self._wait(0.05)

    def _stop_motor(self) -> None:
        """Zero torque, then IDLE (the same frames in 0.5 and 0.6)."""
        n = self.x.motor_node
        self.quiet_until = self.link.now() + 0.3
        for msg in (self.proto.set_input_torque(n, 0.0), self.proto.set_axis_state(n, 1)):
            try:
                self.link.send(msg)
            except (can.CanError, OSError):  # best effort: the drive's watchdog is the last line
                pass

    # ------------------------------------------------------------ steps

    def run(self) -> Report:
        """Every step in order, stopping at the first failure; zero torque and IDLE at the end."""
        report = Report()
        fns = (
            self.step_bus,
            self.step_firmware,
            self.step_cart,
            self.step_pole,
            self.step_torque,
            self.step_track,
        )
        try:
            for (name, checks), fn in zip(STEPS, fns):
                step = Step(name, checks)
                self.user.say(f'== {name}: checks that {checks}')
                try:
                    fn(step)
                except StepFailed as exc:
                    step.fail(exc.fault, exc.fix)
                except p.UnsupportedFirmware as exc:
                    step.fail(str(exc), firmware_fix(str(exc)))
                report.steps.append(step)
                for line in step.saw:
                    self.user.say(f'   saw: {line}')
                for line in step.todo:
                    self.user.say(f'   do:  {line}')
                self.user.say(f'   -> {step.status.upper()}')
                if step.status == FAIL:
                    self.user.say('stopped: the later steps rely on this one')
                    break
        finally:
            self.pulsing = False
            self._stop_motor()
        report.protocol = self.proto
        return report

    def step_bus(self, step: Step) -> None:
        self._wait(0.35)
        for n in sorted(self.nodes):
            hb = self.heartbeats.get(n)
            if hb is None:
                step.fail(
                    f'no heartbeat from node {n} in 0.35 s',
                    'check power, CANH/CANL, 120 ohm at both ends of the bus, the bitrate '
                    '(can.config.baud_rate) and the node id (axis config can node_id)',
                )
                continue
            step.saw.append(f'node {n}: {p.state_name(hb.axis_state)}, error 0x{hb.axis_error:X}')
            if hb.axis_error:
                step.warn(
                    f'node {n} reports error 0x{hb.axis_error:X} (named in the next step)',
                    'the torque step clears errors before it arms; a persistent one stops it',
                )

    def step_firmware(self, step: Step) -> None:
        replies: list[can.Message] = []
        self.drain()
        for probe in p.probe_frames(sorted(self.nodes)):
            self.link.send(probe)
        end = self.link.now() + 0.3
        while (left := end - self.link.now()) > 0:
            msg = self.link.recv(min(left, 0.01))
            if msg is not None:
                replies.append(msg)
                self._take(msg)
        self.proto = p.detect_firmware(
            replies, sorted(self.nodes), self.x.protocol, self.x.endpoints
        )
        step.saw.append(self.proto.describe())
        step.findings['protocol'] = self.proto.firmware
        watchdog_bit = self.proto.watchdog_error
        for n, hb in sorted(self.heartbeats.items()):
            if hb.axis_error:
                step.saw.append(f'node {n} error: {self.proto.describe_error(hb.axis_error)}')
            if hb.axis_error == watchdog_bit:
                step.saw.append(
                    f'node {n}: its own watchdog is on (it expired while nothing fed it): good'
                )
        if self.proto.endpoints is not None:
            self._read_errors(step)
            self._read_drive_config(step)
        else:
            step.saw.append(
                "0.5: the drive's cpr and watchdog cannot be read over CANSimple; the moves "
                'below check the cpr, and docs/guides/rig_bring_up.md says how to set the '
                'watchdog (odrivetool)'
            )

    def _read_errors(self, step: Step) -> None:
        """0.6 Get_Error of both drives: active errors and the last disarm reason, named."""
        for n in sorted(self.nodes):
            self.link.send(self.proto.poll(p.Cmd06.GET_ERROR, n))

            def answered(r: p.Record, n: int = n) -> bool:
                return isinstance(r, p.ErrorStatus) and r.node_id == n

            if self._wait(0.1, answered):
                status = self.errors[n]
                if status.active_errors or status.disarm_reason:
                    step.saw.append(f'node {n} Get_Error: {status.describe()}')

    def _sdo_read(self, node: int, name: str) -> float | int | bool | None:
        table = self.proto.endpoints
        assert table is not None
        self.drain()
        self.link.send(table.read(node, name))
        box: list[float | int | bool] = []

        def reply(rec: p.Record) -> bool:
            if isinstance(rec, p.SdoReply) and rec.node_id == node:
                try:
                    ep_name, value = table.value(rec)
                except (KeyError, ValueError):
                    return False
                if ep_name == name:
                    box.append(value)
                    return True
            return False

        return box[0] if self._wait(0.1, reply) else None

    def _read_drive_config(self, step: Step) -> None:
        for node, cpr, label in (
            (self.x.motor_node, self.x.cart_cpr, 'cart_cpr'),
            (self.x.pole_node, self.x.pole_cpr, 'pole_cpr'),
        ):
            drive_cpr = self._sdo_read(node, p.ENDPOINT_ROLES['cpr'])
            wd = self._sdo_read(node, p.ENDPOINT_ROLES['enable_watchdog'])
            timeout = self._sdo_read(node, p.ENDPOINT_ROLES['watchdog_timeout'])
            wait = '?' if timeout is None else f'{float(timeout):.3g}'
            step.saw.append(
                f'node {node} (SDO): cpr {drive_cpr}, watchdog '
                f'{"on" if wd else "off"} (timeout {wait} s)'
            )
            if drive_cpr is None:
                step.fail(
                    f'node {node} did not answer the SDO read of {p.ENDPOINT_ROLES["cpr"]}',
                    'check the firmware version and its endpoint file (--endpoints); rerun',
                )
            elif int(drive_cpr) != cpr:
                step.fail(
                    f'node {node}: the drive counts {drive_cpr} per rev '
                    f'(inc_encoder0.config.cpr), the params say {label} {cpr}',
                    f'make them agree: set {label}: {drive_cpr} if that is the encoder '
                    f'(4 x PPR), or write inc_encoder0.config.cpr = {cpr} and save',
                )
            if node == self.x.motor_node and not wd:
                step.warn(
                    f"node {node}: the drive's own watchdog is off",
                    'set the bridge parameter drive_watchdog_timeout (e.g. 0.15 s): the '
                    'bridge then enables it at configure; or odrivetool: '
                    'axis0.config.enable_watchdog = True',
                )

    def step_cart(self, step: Step) -> None:
        x, n = self.x, self.x.motor_node
        self._hold('cart_start', 'Put the cart near the middle of the track.')
        c0 = self.count(n, x.cart_cpr, still=3)
        other0 = self._poll_count(x.pole_node, x.cart_cpr)  # did the move land on the pole's?
        self._hold(
            'cart_move',
            f'Move the cart {x.move_m * 100:.0f} cm toward the +x end (the end you call '
            'positive; +x is where a positive effort pushes).',
        )
        c1 = self.count(n, x.cart_cpr, still=3)
        other1 = self._poll_count(x.pole_node, x.cart_cpr)
        expected = x.move_m * x.cart_counts_per_m()
        ratio = (c1 - c0) / expected
        step.saw.append(f'{c1 - c0:+d} counts for {x.move_m:.2f} m (expected {expected:+.0f})')
        if abs(ratio) < 0.1 and other0 is not None and other1 is not None:
            moved = other1 - other0
            if abs(moved / expected) >= 0.5:
                raise StepFailed(
                    f'motor_node and pole_node swapped: the cart move was counted on node '
                    f'{x.pole_node} (the pole_node, {moved:+d} counts), not on node {n} (the '
                    f'motor_node, {c1 - c0:+d})',
                    f'set motor_node: {x.pole_node} and pole_node: {n} in the params file '
                    "(or swap the drives' CAN node ids / the encoder cables), rerun",
                )
        if abs(ratio) < 0.1:
            raise StepFailed(
                f'the cart encoder hardly counted ({c1 - c0:+d}): unplugged, on another '
                f'axis than node {n}, or the cart did not move',
                'check the motor encoder cable and the motor_node; move the cart the stated '
                'distance; rerun',
            )
        sign = 1 if ratio > 0 else -1
        if not 0.8 <= abs(ratio) <= 1.25:
            real = round(x.cart_cpr * abs(ratio))
            step.fail(
                f'wrong cart cpr: {abs(ratio):.2f} x the counts expected with cart_cpr '
                f'{x.cart_cpr}, pulley_radius {x.pulley_radius} m, gear_ratio {x.gear_ratio}',
                f'the encoder gives about {real} counts/rev (ODrive cpr = 4 x PPR): set '
                "cart_cpr (and the drive's cpr) or the pulley radius/gear ratio, then rerun",
            )
        if sign < 0:
            step.warn(
                'cart encoder reversed: it counts down toward +x',
                'torque_sign -1 is written to the params (the drive keeps motor and encoder '
                "together); or swap the encoder's A and B and calibrate again",
            )
        self.torque_sign = sign
        step.findings['torque_sign'] = sign
        step.findings['cart_cpr'] = x.cart_cpr

    def step_pole(self, step: Step) -> None:
        n, cpr = self.x.pole_node, self.x.pole_cpr
        still = max(2, cpr // 200)
        self._hold('pole_hang', 'Let the pole hang straight down, at rest.')
        h = self.count(n, cpr, still)
        self._hold(
            'pole_quarter',
            'Raise the pole a quarter turn (90 deg) so that it points horizontally toward '
            'the +x end.',
        )
        q = self.count(n, cpr, still)
        self._hold('pole_upright', 'Raise it on to upright (straight up), the short way.')
        u = self.count(n, cpr, still)
        quarter = (q - h) / (cpr / 4)
        half = (u - h) / (cpr / 2)
        step.saw.append(
            f'hanging {h}, quarter turn {q - h:+d}, upright {u - h:+d} counts from hanging '
            f'(expected +{cpr / 4:.0f} and +{cpr / 2:.0f} with pole_cpr {cpr})'
        )
        if abs(quarter) < 0.1:
            raise StepFailed(
                f'the pole encoder hardly counted ({q - h:+d}) on node {n}',
                'check the pole encoder cable, that it is on the pole_node drive, and turn '
                'the pole as asked; rerun',
            )
        sign = 1 if quarter > 0 else -1
        if not 0.75 <= abs(quarter) <= 1.33 or not 0.9 <= abs(half) <= 1.1:
            real = round(cpr * abs(half))
            step.fail(
                f'wrong pole cpr: upright read {abs(u - h)} counts from hanging, half a turn '
                f'is {cpr // 2} with pole_cpr {cpr}',
                f'the encoder gives about {real} counts/rev (ODrive cpr = 4 x PPR): set '
                f"pole_cpr: {real} (0.6: and the drive's inc_encoder0.config.cpr), rerun",
            )
        elif quarter * half < 0:
            step.fail(
                'upright was reached the other way round from the quarter turn',
                'raise the pole toward +x, then on to upright, the short way; rerun',
            )
        if sign < 0:
            step.warn(
                'pole encoder reversed: it counts down when the pole turns toward +x',
                "pole_sign -1 is written to the params; or swap the encoder's A and B",
            )
        off = _nearest_zero(h, cpr)
        tol = max(2, cpr // 72)  # 5 deg
        if abs(off) > tol:
            deg = off * 360.0 / cpr
            what = 'a quarter turn' if abs(abs(off) - cpr / 4) <= tol else f'{abs(deg):.0f} deg'
            step.fail(
                f'pole zero off by {what}: the hanging pole reads {off:+d} counts '
                f'({deg:+.0f} deg), not 0 (count 0 must be the hanging pole)',
                'the drive counted from where the pole was at power-on (or the last zero): '
                'let the pole hang still and power-cycle the drive (or rezero it there), '
                'then run the check again',
            )
        step.findings['pole_sign'] = sign
        step.findings['pole_cpr'] = cpr
        step.findings['pole_zero_angle'] = math.pi

    def step_torque(self, step: Step) -> None:
        x, n, pr = self.x, self.x.motor_node, self.proto
        tau = x.pulse_torque_nm
        answer = self.user.ask(
            'torque_confirm',
            f'Torque pulse: {tau} N m for at most {x.pulse_s} s, current limited to '
            f'{x.pulse_current_a} A, velocity to {x.pulse_vel_limit} rev/s; it stops once '
            f'the cart moved {x.pulse_stop_m * 1000:.0f} mm. Put the cart near the middle, '
            'free to move, hands off, track clear. Type yes to go:',
        )
        if answer.strip().lower() != 'yes':
            raise StepFailed('not confirmed: the torque sign is unchecked', 'rerun and type yes')
        self.user.ask('cart_free', 'Let go of the cart and the pole, then press Enter.')
        c0 = self.count(n, x.cart_cpr, still=3)
        per_m = x.cart_counts_per_m()
        stop_counts = x.pulse_stop_m * per_m
        moved = 0
        self.pulsing = True
        try:
            for msg in (
                pr.set_input_torque(n, 0.0),
                pr.clear_errors(n),
                pr.set_limits(n, x.pulse_vel_limit, x.pulse_current_a),
                pr.set_controller_mode(n),
                pr.set_axis_state(n, p.AxisState.CLOSED_LOOP_CONTROL),
            ):
                self.link.send(msg)
            asked = self.link.now()
            armed = self._wait(
                0.5,
                lambda r: (
                    isinstance(r, p.Heartbeat)
                    and r.node_id == n
                    and self.link.now() - asked > 0.005
                    and r.axis_state == p.AxisState.CLOSED_LOOP_CONTROL
                    and r.axis_error == 0
                ),
            )
            if not armed:
                hb = self.heartbeats.get(n)
                err = pr.describe_error(hb.axis_error) if hb else 'no heartbeat'
                extra = ''
                if isinstance(hb, p.Heartbeat06):
                    extra = f', procedure result {p.procedure_result_name(hb.procedure_result)}'
                raise StepFailed(
                    f'the drive did not enter closed loop in 0.5 s (error {err}{extra})',
                    'clear the cause named above (motor calibrated? DC bus powered?), rerun',
                )
            end = self.link.now() + x.pulse_s
            missed = 0
            tick = self.link.now()
            while self.link.now() < end and abs(moved) < stop_counts:
                self.link.send(pr.set_input_torque(n, self.torque_sign * tau))
                c = self._poll_count(n, x.cart_cpr, timeout=PULSE_PERIOD_S)
                tick += PULSE_PERIOD_S
                self._wait(max(0.0, tick - self.link.now()))  # a torque and a poll every 5 ms
                missed = 0 if c is not None else missed + 1
                if missed >= 3:
                    raise StepFailed(
                        'count replies stopped during the pulse: stopped it (zero, IDLE)',
                        'check the bus and the motor encoder; rerun',
                    )
                if c is not None:
                    moved = c - c0
                hb = self.heartbeats.get(n)
                if hb is not None and (
                    hb.axis_error or hb.axis_state != p.AxisState.CLOSED_LOOP_CONTROL
                ):
                    raise StepFailed(
                        f'the drive left closed loop during the pulse '
                        f'({p.state_name(hb.axis_state)}, error '
                        f'{pr.describe_error(hb.axis_error)}): stopped it (zero, IDLE)',
                        'clear the cause named above, rerun',
                    )
        finally:
            self.pulsing = False
            self._stop_motor()
        idle = self._wait(
            0.3,
            lambda r: (
                isinstance(r, p.Heartbeat)
                and r.node_id == n
                and r.axis_state != p.AxisState.CLOSED_LOOP_CONTROL
            ),
        )
        if not idle:
            self._stop_motor()
            raise StepFailed(
                'no heartbeat confirmed IDLE after the pulse (zero torque and IDLE sent again)',
                'power the drive off if it still holds torque; check the bus; rerun',
            )
        dx = self.torque_sign * moved / per_m
        step.saw.append(
            f'the cart moved {dx * 1000:+.1f} mm toward +x during the pulse (stop at '
            f'{x.pulse_stop_m * 1000:.0f} mm)'
        )
        if dx < -0.002:
            step.fail(
                'motor sign swapped: a positive torque pushed the cart toward -x, against '
                'its own encoder (motor phases swapped after the encoder calibration)',
                "the params cannot fix this: correct the motor wiring or run the drive's "
                'encoder offset calibration again (0.6: axis0.config.motor.direction), rerun',
            )
        elif dx < 0.002:
            step.fail(
                'the cart did not move: blocked, too much friction for the pulse, or no '
                'torque (motor unplugged, current limit too low)',
                f'free the cart, or raise --pulse-torque a little (at most '
                f'{MAX_PULSE_TORQUE_NM} N m), and rerun',
            )

    def step_track(self, step: Step) -> None:
        x, n = self.x, self.x.motor_node
        per_m = x.cart_counts_per_m() * self.torque_sign
        self._hold('track_min', 'Move the cart by hand to the -x end stop.')
        lo = self.count(n, x.cart_cpr, still=3) / per_m
        self._hold('track_max', 'Move the cart by hand to the +x end stop.')
        hi = self.count(n, x.cart_cpr, still=3) / per_m
        self.user.ask('track_centre', 'Put the cart back in the middle and press Enter.')
        step.saw.append(f"-x end {lo:+.3f} m, +x end {hi:+.3f} m from the cart's zero")
        if not lo < 0.0 < hi:
            raise StepFailed(
                "the cart's zero is not between the ends (or the ends were swapped)",
                'power the drive on with the cart in the middle, move to -x first; rerun',
            )
        near = min(-lo, hi)
        limit = near - x.margin_m
        if limit < 0.05:
            step.fail(
                f'track limit {limit:.3f} m: too short to balance',
                'power on with the cart in the middle of a longer track',
            )
        if abs(hi + lo) > 0.25 * (hi - lo) / 2:
            step.warn(
                f"the cart's zero is {(hi + lo) / 2 * 100:+.0f} cm off the middle",
                'power the drive on with the cart in the middle (the limit uses the nearer end)',
            )
        step.findings['track_limit'] = round(limit, 4)
        step.findings['track_half_length'] = round((hi - lo) / 2, 4)


#: can_bridge parameters the check's findings set (the rest come from the base file).
BRIDGE_FINDINGS = (
    'cart_cpr',
    'pole_cpr',
    'torque_sign',
    'pole_sign',
    'pole_zero_angle',
    'track_limit',
    'track_half_length',
)
#: The controller's own track limit stays this far inside the bridge's (m).
CONTROLLER_TRACK_MARGIN = 0.03


def params_document(report: Report, base: dict[str, Any], expect: Expect) -> dict[str, Any]:
    """The base params document with the findings in its can_bridge section.

    Raises ValueError if a step failed or did not run (no params file from a failed check).
    The controller's track_limit, if the base has one, is kept CONTROLLER_TRACK_MARGIN
    inside the bridge's found one. The blocks keep the base's keys (params.files.block: the
    shipped ``/**/can_bridge`` stays ``/**/``, a user's plain ``can_bridge`` plain).
    """
    if not report.ok:
        names = ', '.join(s.name for s in report.failed()) or 'not every step ran'
        raise ValueError(f'not written: failed step(s): {names}')
    doc: dict[str, Any] = copy.deepcopy(base)
    bridge = files.block(doc, BRIDGE_NODE)
    found = report.findings
    for name in BRIDGE_FINDINGS:
        if name in found:
            bridge[name] = found[name]
    bridge['motor_node'] = expect.motor_node
    bridge['pole_node'] = expect.pole_node
    bridge['protocol'] = found['protocol']
    ctl = files.section(doc, CONTROLLER_NODE, required=False)
    if 'track_limit' in ctl:
        inner = round(found['track_limit'] - CONTROLLER_TRACK_MARGIN, 4)
        if ctl['track_limit'] > inner:
            files.block(doc, CONTROLLER_NODE)['track_limit'] = inner
    return doc
