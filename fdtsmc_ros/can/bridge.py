"""The CAN bridge without ROS: effort in, torque and polls out, counts in, joint samples out.

`BridgeCore` is pure logic with explicit time (frames in, frames out), so its watchdogs are
tested without sleeping. `BridgeRunner` owns the bus in one thread: it ticks the core at
the bridge rate on absolute deadlines, receives between ticks, logs frames, reopens the bus
after errors and serves arm requests queued from other threads. Effort, disarm, e-stop and
faults act in the caller's thread under the runner's lock, so none of them waits for a tick
or for an arm in progress. The ROS node (nodes/can_bridge_node.py) only moves messages
between ROS and the runner.

Firmware: ODrive CANSimple 0.5 (v3.6) or 0.6 (Pro, S1, Micro), through one
``protocol.Protocol``. ``protocol`` 'auto' is settled at configure from the drives' answers
to ``protocol.probe_frames`` (Get_Version and Get_Encoder_Count), by
``protocol.detect_firmware``: positive evidence only, an unknown version refused with what
was seen; until then nothing is polled and arming is refused. On 0.6 configure also polls
Get_Error (active errors and disarm reason, logged) and reads by SDO, from the endpoint
list chosen by the drive's version, each axis's cpr (a mismatch with the params refuses
arming), the motor drive's watchdog and current limit, and writes the watchdog when
``drive_watchdog_timeout`` is set. Zero torque and IDLE are the same bytes in both.

Safety rules, all in `BridgeCore`:

- Nothing energises on start; torque is sent only while `ArmingSequence.armed`.
- Every period both axes are polled (RTR Get_Encoder_Count in 0.5, Get_Encoder_Estimates
  in 0.6, whose position x cpr is the count), which also feeds each axis's own watchdog
  (any frame addressed to the axis feeds it). A joint sample goes out
  as soon as both replies of a poll are in, and a torque goes out as soon as an effort
  command arrives (no phase of the bridge's own grid in the loop's latency).
- While armed, each of these faults at once: effort commands stale, count replies stale (or
  the drive silent altogether), heartbeat lost, axis error or the motor axis leaving closed
  loop (from the heartbeat), a send failure or bus-off error frame, the cart past the track
  limit. A fault sends zero torque, then IDLE, and latches its decoded reason until the
  next successful arm.
- While disarmed, a heartbeat showing the motor axis in closed loop gets zero torque and
  IDLE again (a lost IDLE frame, or another host arming it).
- Stall policy: a timeout accrued while the bridge itself was not running (its thread
  descheduled, the process stopped) is not evidence against the drive or the controller.
  Such intervals (`excuse`) are taken off the four timeout ages, at most `stall_ride_through`
  per age, after the frames queued meanwhile have been read; a single stall longer than
  `stall_ride_through` is itself a fault. Every fault seen in a frame
  (heartbeat error or state, bus-off, track limit, send failure) trips at once regardless;
  the drive's own watchdog bounds how long a stalled host leaves it unfed.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
import math
import queue
import threading
import time

import can

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmingSequence, ArmPhase, ArmStep, Refusal, disarm_frames
from fdtsmc_ros.can.axis_monitor import AxisMonitor
from fdtsmc_ros.can.bridge_config import BUS_LOAD_WARNING, BridgeConfig
from fdtsmc_ros.can.buses import open_bus
from fdtsmc_ros.can.rig_units import clamp_torque
from fdtsmc_ros.model.encoder import wrap_angle

_CAN_ERR_BUSOFF = 0x40
_GET_VERSION = 0x000  # CANSimple 0.6 Get_Version; 0.5.x firmware never sends this id
_PROBE_CMDS = (p.Cmd06.GET_VERSION, p.Cmd.GET_ENCODER_COUNT)  # what detect_firmware reads
#: 0.6 endpoints read at configure, by role: every axis, and the motor drive's own.
_SDO_EVERY_AXIS = ('cpr',)
_SDO_MOTOR = ('enable_watchdog', 'watchdog_timeout', 'current_limit')
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class JointSample:
    """One period's joint state, taken when the second count reply of the period arrived."""

    received_at: float  # monotonic reception time of the later reply
    cart_m: float
    pole_rad: float
    cart_vel: float  # from the drive's encoder estimates (NaN before the first)
    pole_vel: float
    force_n: float  # cart force the drive is being commanded (0 when not armed)


class BridgeCore:
    """Watchdogs, arming and unit conversion; every method takes `now` and returns frames."""

    def __init__(self, config: BridgeConfig) -> None:
        self.config = c = config
        self.monitors = {n: AxisMonitor(n) for n in c.nodes}
        self.arming = ArmingSequence(c.arming())
        self._nodes = frozenset(c.nodes)
        self._from_drive: frozenset[int] = p.FROM_DRIVE
        self.effort: tuple[float, float] | None = None  # (time, force N)
        self.rejected_efforts = 0
        self.torque = 0.0
        self.fault: str | None = None
        self.fault_at: float | None = None
        self.faults = 0
        self.refusal: str | None = None
        self.armed_at: float | None = None
        self.malformed: Counter = Counter()
        self.error_frames = 0
        self.rx = 0
        self.last_rx_at: float | None = None
        self.bus_up = True
        self._pending: set[int] = set()
        self._resent_at: float | None = None
        self.notices: list[tuple[str, str]] = []  # (level, text) for the log
        self.stalls: list[tuple[float, float]] = []  # recent intervals the bridge slept
        self.stalled_s = 0.0
        self.loop_at: float | None = None  # the bus thread's last tick
        # The CANSimple generation the bridge speaks: fixed by the parameter, or None until
        # `detect` resolves 'auto'; arming is refused while None (`protocol_problem` says why).
        self.proto: p.Protocol | None = None
        if c.protocol != 'auto':
            self._use(p.PROTOCOLS[c.protocol])
        self.protocol_problem = 'not detected yet (configure the bridge)'
        self.version_seen: str | None = None  # a Get_Version reply, as text
        self._probe_replies: list[can.Message] = []
        #: 0.6 endpoint values read by SDO at configure: (node, endpoint name) -> value.
        self.drive_values: dict[tuple[int, str], float | int | bool] = {}
        self.drive_problem: str | None = None  # a drive setting that refuses arming
        self.drive_notes: list[str] = []  # what configure read from the drive, as text

    # ------------------------------------------------------------ protocol

    @property
    def protocol(self) -> str | None:
        """'0.5' or '0.6' once known (fixed by the parameter, or detected); None: refuse."""
        return None if self.proto is None else self.proto.firmware

    def _use(self, proto: p.Protocol | None) -> None:
        self.proto = proto
        self._from_drive = (proto or p.V05).from_drive
        if proto is not None:
            self.arming.config = replace(self.arming.config, protocol=proto)

    @property
    def decoder(self) -> p.Protocol:
        """The generation frames are read and written with (0.5 until one is known).

        Heartbeats read the same in both, zero torque and IDLE are the same bytes, and
        nothing is armed meanwhile.
        """
        return self.proto or p.V05

    def describe_error(self, error: int) -> str:
        return self.decoder.describe_error(error)

    def disarm_frames(self) -> list[can.Message]:
        """Zero torque, then IDLE to the motor axis (the same bytes in 0.5 and 0.6)."""
        return list(disarm_frames(self.config.motor_node, self.decoder))

    def _cpr(self, node: int) -> int:
        c = self.config
        return c.cart.cpr if node == c.motor_node else c.pole.cpr

    def version_polls(self, again: bool = False) -> list[can.Message]:
        """``protocol.probe_frames`` to both axes: Get_Version and Get_Encoder_Count RTRs.

        The replies from here on are what `detect` judges; ``again`` asks the silent axes
        once more and keeps what has been answered (a drive still booting, a lost frame).
        """
        if not again:
            self._probe_replies = []
            self.version_seen = None
        return p.probe_frames(self.unprobed() if again else self.config.nodes)

    def unprobed(self) -> list[int]:
        """The axes that have answered neither probe since `version_polls`."""
        answered = {m.arbitration_id >> 5 for m in self._probe_replies}
        return [n for n in self.config.nodes if n not in answered]

    def _on_version(self, msg: can.Message, now: float) -> None:
        d = bytes(msg.data).ljust(8, b'\0')
        self.version_seen = (
            f'firmware {d[4]}.{d[5]}.{d[6]}{"-dev" if d[7] else ""} (CANSimple protocol '
            f'{d[0]}, hardware {d[1]}.{d[2]}.{d[3]}) on node {msg.arbitration_id >> 5}'
        )
        self.rx += 1
        self.last_rx_at = now

    def endpoint_tables(self) -> list[p.Endpoints]:
        """The shipped 0.6 endpoint lists, and the ``endpoints_file`` one if given."""
        tables = p.shipped_endpoints()
        if self.config.endpoints_file:
            tables.append(p.load_endpoints_file(self.config.endpoints_file))
        return tables

    def detect(self) -> str | None:
        """Settle the protocol from the drives' answers since `version_polls`; None: refuse.

        ``protocol.detect_firmware`` judges them (positive evidence only: a Get_Version reply
        of a 0.6 firmware with a known endpoint list, or a Get_Encoder_Count reply and no
        Get_Version); a fixed ``protocol`` they contradict is refused too, never guessed
        around. Both axes must have sent a heartbeat.
        """
        c = self.config
        silent = [n for n, m in self.monitors.items() if m.heartbeat_at is None]
        proto: p.Protocol | None = None
        if silent:
            self.protocol_problem = f'no heartbeat from node(s) {silent}'
        else:
            try:
                proto = p.detect_firmware(
                    self._probe_replies, c.nodes, c.protocol, self.endpoint_tables()
                )
            except (p.UnsupportedFirmware, OSError, ValueError, KeyError) as exc:
                self.protocol_problem = str(exc) + (
                    f' (Get_Version: {self.version_seen})'
                    if self.version_seen and self.version_seen not in str(exc)
                    else ''
                )
        self._use(proto)
        if proto is None:
            self.notices.append(('error', f'protocol unknown: {self.protocol_problem}'))
        else:
            self.notices.append(('info', f'{proto.describe()} (parameter {c.protocol})'))
        return self.protocol

    def configure_frames(self) -> list[can.Message]:
        """What configure sends once the generation is known (0.6: Get_Error, SDO).

        0.6: Get_Error polls to both axes; the watchdog written when drive_watchdog_timeout
        is set (before the reads, so that they read it back); SDO reads of each axis's cpr
        and of the motor drive's watchdog and current limit.
        """
        c, proto = self.config, self.proto
        self.drive_values = {}
        if proto is None or proto.endpoints is None:
            if proto is not None and c.drive_watchdog_timeout > 0:
                self.notices.append(
                    (
                        'warn',
                        'drive_watchdog_timeout is set but CANSimple 0.5 cannot write it: set '
                        'axis.config.watchdog_timeout and enable_watchdog with odrivetool',
                    )
                )
            return []
        table = proto.endpoints
        frames = [proto.poll(p.Cmd06.GET_ERROR, n) for n in c.nodes]
        if c.drive_watchdog_timeout > 0:
            frames += [
                table.write(
                    c.motor_node, p.ENDPOINT_ROLES['watchdog_timeout'], c.drive_watchdog_timeout
                ),
                table.write(c.motor_node, p.ENDPOINT_ROLES['enable_watchdog'], True),
            ]
        for n in c.nodes:
            roles = _SDO_EVERY_AXIS + (_SDO_MOTOR if n == c.motor_node else ())
            frames += [table.read(n, p.ENDPOINT_ROLES[r]) for r in roles]
        return frames

    def configure_reads_done(self) -> bool:
        """Every SDO read of `configure_frames` answered (always True on 0.5)."""
        if self.proto is None or self.proto.endpoints is None:
            return True
        c = self.config
        wanted = [(n, p.ENDPOINT_ROLES[r]) for n in c.nodes for r in _SDO_EVERY_AXIS]
        wanted += [(c.motor_node, p.ENDPOINT_ROLES[r]) for r in _SDO_MOTOR]
        return all(k in self.drive_values for k in wanted)

    def check_drive(self) -> list[str]:
        """Judge what configure read (0.6): a cpr other than the params' refuses arming.

        Returns the lines to log; sets `drive_problem` (None: nothing refuses arming).
        """
        c, proto = self.config, self.proto
        self.drive_problem = None
        if proto is None or proto.endpoints is None:
            self.drive_notes = []
            return []
        notes, problems = [], []
        get = self.drive_values.get
        for n, label in ((c.motor_node, 'cart_cpr'), (c.pole_node, 'pole_cpr')):
            cpr = get((n, p.ENDPOINT_ROLES['cpr']))
            if cpr is None:
                problems.append(f'node {n} did not answer the SDO read of its cpr')
            elif int(cpr) != self._cpr(n):
                problems.append(
                    f'node {n} counts {cpr} per rev (inc_encoder0.config.cpr), the params say '
                    f'{label} {self._cpr(n)} (fdtsmc rig check)'
                )
            else:
                notes.append(f'node {n}: cpr {cpr}')
        m = c.motor_node
        wd = get((m, p.ENDPOINT_ROLES['enable_watchdog']))
        timeout = get((m, p.ENDPOINT_ROLES['watchdog_timeout']))
        current = get((m, p.ENDPOINT_ROLES['current_limit']))
        if wd:
            notes.append(f'node {m}: its watchdog on, {float(timeout or 0.0):.3g} s')
        else:
            self.notices.append(
                (
                    'warn',
                    f"node {m}: the drive's own watchdog is off (set drive_watchdog_timeout, "
                    'e.g. 0.15 s: the bridge then enables it at configure)',
                )
            )
        if current is not None:
            notes.append(f'node {m}: current_soft_max {float(current):.3g} A')
            if float(current) < c.current_limit:
                self.notices.append(
                    (
                        'warn',
                        f'node {m}: the drive limits the current to {float(current):.3g} A, below '
                        f'the bridge current_limit {c.current_limit:g} A: the torque clamp '
                        'assumes more than the drive gives',
                    )
                )
        if problems:
            self.drive_problem = '; '.join(problems)
            self.notices.append(('error', f'drive settings refuse arming: {self.drive_problem}'))
        self.drive_notes = notes
        return notes

    def _error_polls(self, nodes: tuple[int, ...] | None = None) -> list[can.Message]:
        """0.6: Get_Error to ``nodes`` (the reply's disarm reason is logged); 0.5: none."""
        proto = self.proto
        if proto is None or proto.firmware != '0.6':
            return []
        return [proto.poll(p.Cmd06.GET_ERROR, n) for n in (nodes or self.config.nodes)]

    # ------------------------------------------------------------ inputs

    def set_effort(self, force: float, now: float) -> bool:
        """Store the latest effort command; non-finite ones are counted and ignored."""
        if not math.isfinite(force):
            self.rejected_efforts += 1
            return False
        self.effort = (now, float(force))
        return True

    def on_effort(self, force: float, now: float) -> tuple[bool, list[can.Message]]:
        """Store an effort command and, while armed, the torque frame for it now.

        The timeouts are judged by `tick` alone (every period, after a stall has been
        excused), never here: a command arriving first after the process was stopped must
        not read the stall as a fault. A torque goes out only while the bus thread is
        running (`loop_at` within encoder_timeout), so a stuck bus thread cannot keep the
        drive's own watchdog fed with torque frames alone.
        """
        if not self.set_effort(force, now):
            return False, []
        c = self.config
        if (
            not self.arming.armed
            or not self.bus_up
            or (self.loop_at is not None and now - self.loop_at > c.encoder_timeout)
        ):
            return True, []
        self.torque = clamp_torque(
            c.cart.torque_for_force(force), c.torque_limit, c.kt, c.current_limit
        )
        return True, [self.decoder.set_input_torque(c.motor_node, self.torque)]

    def excuse(self, start: float, end: float) -> list[can.Message]:
        """The bridge did not run from `start` to `end` (see the stall policy above).

        A stall longer than stall_ride_through (and than encoder_timeout) is a fault of its
        own while armed: the drive went that long without a poll or a new torque, whatever
        the frames queued meanwhile say.
        """
        if end <= start:
            return []
        c = self.config
        self.stalls.append((start, end))
        self.stalled_s += end - start
        cutoff = end - 2.0 * (c.stall_ride_through + c.heartbeat_timeout)
        while self.stalls and self.stalls[0][1] < cutoff:
            self.stalls.pop(0)
        limit = max(c.stall_ride_through, c.encoder_timeout)
        if self.arming.armed and end - start > limit:
            return self._fault(
                end,
                f'bridge stalled {(end - start) * 1e3:.0f} ms, more than '
                f'stall_ride_through {c.stall_ride_through * 1e3:.0f} ms '
                '(host overloaded?)',
            )
        return []

    def age(self, at: float | None, now: float) -> float:
        """Age of evidence from `at`, less the bridge's own stalls since (capped)."""
        if at is None:
            return math.inf
        blind = sum(max(0.0, min(e, now) - max(s, at)) for s, e in self.stalls)
        return now - at - min(blind, self.config.stall_ride_through)

    def on_frame(
        self, msg: can.Message, now: float
    ) -> tuple[list[can.Message], JointSample | None]:
        """Decode one received frame; malformed or unexpected ones are counted, never raised."""
        arb = msg.arbitration_id
        plain = not (msg.is_remote_frame or msg.is_error_frame or msg.is_extended_id)
        if plain and arb >> 5 in self._nodes and (arb & 0x1F) in _PROBE_CMDS:
            if len(self._probe_replies) < 64:
                self._probe_replies.append(msg)  # for `detect`
            if arb & 0x1F == _GET_VERSION:
                self._on_version(msg, now)
                return [], None
        decoder = self.decoder
        try:
            rec = decoder.decode(msg, nodes=self._nodes, cmds=self._from_drive)
        except p.FrameError as exc:
            if exc.reason is p.FrameReason.ERROR_FRAME:
                return self._on_error_frame(msg, now), None
            self.malformed[exc.reason.value] += 1
            return [], None
        self.rx += 1
        self.last_rx_at = now
        mon = self.monitors[rec.node_id]
        mon.on_record(rec, now)
        if isinstance(rec, p.Heartbeat):
            return self._on_heartbeat(now), None
        if isinstance(rec, p.ErrorStatus):
            self._on_error_status(rec)
            return [], None
        if isinstance(rec, p.SdoReply):
            self._on_sdo(rec)
            return [], None
        count = None if self.proto is None else self.proto.counts(rec, self._cpr(rec.node_id))
        if count is not None:
            if not isinstance(rec, p.EncoderCount):  # 0.6: pos_estimate x cpr
                mon.on_count(count, now)
            self._pending.discard(rec.node_id)
            if not self._pending and all(m.count is not None for m in self.monitors.values()):
                self._pending = set(self._nodes)  # one sample per period
                sample = self.sample(now)
                if self.arming.armed and abs(sample.cart_m) > self.config.track_limit:
                    c = self.config
                    return self._fault(
                        now,
                        f'cart at {sample.cart_m:+.3f} m, past the track '
                        f'limit +-{c.track_limit:.3f} m',
                    ), sample
                return [], sample
        return [], None

    def _on_error_status(self, rec: p.ErrorStatus) -> None:
        """0.6 Get_Error: its active errors and disarm reason, named in the log."""
        level = 'warn' if rec.active_errors or rec.disarm_reason else 'info'
        self.notices.append((level, f'node {rec.node_id} Get_Error: {rec.describe()}'))

    def _on_sdo(self, rec: p.SdoReply) -> None:
        table = None if self.proto is None else self.proto.endpoints
        if table is None:
            self.malformed[p.FrameReason.UNEXPECTED.value] += 1
            return
        try:
            name, value = table.value(rec)
        except (KeyError, ValueError):
            self.malformed[p.FrameReason.BAD_VALUE.value] += 1
            return
        self.drive_values[(rec.node_id, name)] = value

    def _on_error_frame(self, msg: can.Message, now: float) -> list[can.Message]:
        self.error_frames += 1
        if msg.arbitration_id & _CAN_ERR_BUSOFF:
            return self._fault(now, 'bus error: CAN controller bus-off (error frame)')
        return []

    def _update_arming(self, now: float) -> ArmStep:
        """ArmingSequence.update; a confirmed arm clears the latched fault and refusal."""
        before = self.arming.phase
        step = self.arming.update(now, self.monitors)
        if before is ArmPhase.ARMING and step.phase is ArmPhase.ARMED:
            self.fault = self.refusal = None
            self.armed_at = now
            self.notices.append(
                ('info', 'armed: CLOSED_LOOP_CONTROL confirmed in the heartbeat; forwarding torque')
            )
        return step

    def _on_heartbeat(self, now: float) -> list[can.Message]:
        phase = self.arming.phase
        step = self._update_arming(now)
        if phase is ArmPhase.ARMED and step.phase is ArmPhase.DISARMED:
            reason = (
                'drive error: '
                if step.refusal is Refusal.AXIS_ERROR
                else 'drive left closed loop: '
            )
            return [*self._fault(now, reason + step.detail, step.frames), *self._error_polls()]
        frames = self._after_step(step, now)
        motor = self.monitors[self.config.motor_node]
        if (
            not self.arming.armed
            and self.arming.phase is not ArmPhase.ARMING
            and motor.state == p.AxisState.CLOSED_LOOP_CONTROL
        ):
            self.notices.append(
                (
                    'warn',
                    'motor axis in closed loop while disarmed: sending zero torque and IDLE again',
                )
            )
            frames = [*frames, *self.disarm_frames()]
        return frames

    def _after_step(self, step: ArmStep, now: float) -> list[can.Message]:
        if step.phase is ArmPhase.REFUSED and step.refusal is not None:
            self.refusal = f'arming refused: {step.refusal.value}: {step.detail}'
            self.notices.append(('error', self.refusal))
            return [*step.frames, *self._error_polls()]
        return list(step.frames)

    # ------------------------------------------------------------ the period

    def tick(self, now: float) -> list[can.Message]:
        """Watchdogs (armed only), then the two count polls; torque goes out in on_effort."""
        c = self.config
        self.loop_at = now
        frames: list[can.Message] = []
        if self.arming.phase is ArmPhase.ARMING:
            frames += self._after_step(self._update_arming(now), now)
        if self.arming.armed:
            reason = self.watchdog(now)
            if reason is not None:
                frames += self._fault(now, reason)
        self._pending = set(self._nodes)
        if self.proto is not None:  # nothing to poll before the generation is known
            frames += [self.proto.count_poll(n) for n in c.nodes]
        return frames

    def watchdog(self, now: float) -> str | None:
        """The first failed check, as a reason for /diagnostics, or None."""
        c = self.config
        if not self.bus_up:
            return 'bus error: bus down'
        rx_age = self.age(self.last_rx_at, now)
        if rx_age > c.encoder_timeout:
            return (
                f'drive silent: no frame from nodes {c.motor_node},{c.pole_node} for '
                f'{rx_age * 1e3:.1f} ms (bus off, cable or drive power?)'
            )
        # Count replies on every node first, then heartbeats: one check, two kinds of evidence.
        for stamp, limit, stale in (
            ('count_at', c.encoder_timeout, 'encoder replies stale: node {n} last count {ms:.1f}'),
            (
                'heartbeat_at',
                c.heartbeat_timeout,
                'heartbeat lost: node {n} last heartbeat {ms:.0f}',
            ),
        ):
            for n, mon in self.monitors.items():
                age = self.age(getattr(mon, stamp), now)
                if age > limit:
                    return stale.format(n=n, ms=age * 1e3) + f' ms ago (limit {limit * 1e3:.0f} ms)'
        age = self.age(None if self.effort is None else self.effort[0], now)
        if age > c.effort_timeout:
            when = 'never received' if self.effort is None else f'last {age * 1e3:.1f} ms ago'
            return (
                f'effort commands stale: {when} (limit {c.effort_timeout * 1e3:.0f} ms); '
                f'controller down?'
            )
        return None

    def sample(self, now: float) -> JointSample:
        c = self.config
        cart, pole = self.monitors[c.motor_node], self.monitors[c.pole_node]
        cart_vel = (
            c.cart.cart_sign * cart.vel_rev_s * _TWO_PI * c.cart.r_pulley_m / c.cart.gear_ratio
        )
        force = c.cart.force_for_torque(self.torque) if self.arming.armed else 0.0
        return JointSample(
            now,
            c.cart.cart_position(cart.count),
            wrap_angle(c.pole.pole_angle(pole.count)),
            cart_vel,
            c.pole.pole_sign * pole.vel_rev_s * _TWO_PI,
            force,
        )

    # ------------------------------------------------------------ requests

    def request_arm(self, now: float) -> tuple[list[can.Message], str | None]:
        """Frames that start arming, or a refusal reason (then nothing was sent)."""
        c = self.config
        if self.arming.phase in (ArmPhase.ARMING, ArmPhase.ARMED):
            return [], None
        reason = None
        if self.proto is None:
            reason = f'protocol unknown: {self.protocol_problem}'
        elif self.drive_problem is not None:
            reason = f'drive settings: {self.drive_problem}'
        elif not self.bus_up:
            reason = 'bus down'
        else:
            for n, mon in self.monitors.items():
                if mon.count_age(now) > c.encoder_timeout:
                    reason = (
                        f'no fresh encoder counts from node {n} ({mon.count_age(now) * 1e3:.0f} ms)'
                    )
                    break
        if reason is None:
            age = math.inf if self.effort is None else now - self.effort[0]
            if age > c.effort_timeout:
                reason = (
                    'no effort commands (is the controller running?)'
                    if self.effort is None
                    else f'effort commands stale ({age * 1e3:.0f} ms)'
                )
        if reason is None:
            x = c.cart.cart_position(self.monitors[c.motor_node].count)
            if abs(x) > c.track_limit:
                reason = f'cart at {x:+.3f} m is outside the track limit +-{c.track_limit} m'
        if reason is None:
            step = self.arming.request(now, self.monitors)
            if step.phase is ArmPhase.REFUSED and step.refusal is not None:
                reason = f'{step.refusal.value}: {step.detail}'
            else:
                self.torque = 0.0
                self.refusal = None
                self.notices.append(
                    (
                        'info',
                        'arming: Clear_Errors, Set_Limits, '
                        'Set_Controller_Mode(TORQUE, PASSTHROUGH), '
                        'Set_Axis_State(CLOSED_LOOP_CONTROL)',
                    )
                )
                return list(step.frames), None
        self.arming.phase = ArmPhase.REFUSED
        self.refusal = f'arming refused: {reason}'
        self.notices.append(('error', self.refusal))
        return [], self.refusal

    def arm_result(self) -> tuple[bool, str] | None:
        """(armed, message) once an arm request has finished, None while it is pending."""
        phase = self.arming.phase
        if phase is ArmPhase.ARMING:
            return None
        if phase is ArmPhase.ARMED:
            return True, 'armed: CLOSED_LOOP_CONTROL confirmed in the heartbeat'
        return False, self.refusal or self.fault or f'not armed ({phase.value})'

    def disarm(self, now: float, reason: str = 'disarm requested') -> list[can.Message]:
        """Zero torque then IDLE, whatever the phase."""
        was = self.arming.phase
        self.torque = 0.0
        if was is ArmPhase.ARMING:
            self.refusal = f'arming interrupted: {reason}'
        step = self.arming.disarm()
        self.notices.append(('info', f'{reason}: zero torque, IDLE (was {was.value})'))
        return list(step.frames)

    def estop(self, now: float) -> list[can.Message]:
        c = self.config
        frames = self._fault(now, 'e-stop requested')
        return [*frames, *(self.decoder.estop(n) for n in c.nodes)]

    def external_fault(self, now: float, reason: str) -> list[can.Message]:
        """A fault found outside the core (e.g. a second effort publisher): zero torque, IDLE."""
        return self._fault(now, reason)

    def on_bus_error(self, now: float, detail: str) -> list[can.Message]:
        """A send or receive failure: latch the fault; the frames are best effort."""
        self.bus_up = False
        return self._fault(now, f'bus error: {detail}')

    def _fault(
        self, now: float, reason: str, frames: tuple[can.Message, ...] | None = None
    ) -> list[can.Message]:
        was_armed = self.arming.phase in (ArmPhase.ARMED, ArmPhase.ARMING)
        self.torque = 0.0
        self.arming.disarm()
        if was_armed or self.fault is None:
            self.fault = reason
            self.fault_at = now
            self.faults += 1
            self.notices.append(('error', f'FAULT: {reason}: zero torque, IDLE'))
        return list(frames) if frames else self.disarm_frames()


class Request:
    """An arm/disarm/estop request from another thread; `done` is set with the result."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.done = threading.Event()
        self.ok = False
        self.message = ''

    def finish(self, ok: bool, message: str) -> None:
        self.ok, self.message = ok, message
        self.done.set()


class BridgeRunner:
    """The bus thread: ticks `BridgeCore` at the bridge rate and moves frames.

    One lock guards the core and the bus's send side. The bus thread takes it for a tick or
    a received frame (never while waiting in recv); `set_effort`, `disarm`, `estop` and
    `fault` take it in the caller's thread, so they act within a lock hold (tens of us),
    not after a tick or a pending arm.
    """

    # A loop gap beyond its expected wait by more than this is a stall, and excused. Shorter
    # delays are the scheduling jitter the 50 ms timeouts already allow for; excusing them
    # too would let a busy host's many small delays add up to stall_ride_through on every
    # age, and a crashed controller would take up to 150 ms instead of 50 to trip.
    STALL_MARGIN = 0.010

    # The longest one send may wait for room (a full TX queue, a serial adapter that stopped
    # reading) before it fails and the bus is faulted, closed and reopened; without a bound
    # the bus thread would wait forever holding the lock, and none of our watchdogs would
    # run. A healthy send takes ~0.1 ms (a pty write ~90 us; a frame ~0.13 ms on the wire at
    # 1 Mbit/s), so 5 ms is ~40 frame times for a busy queue to drain; one that has not by
    # then has stopped. A tenth of the encoder and effort timeouts if that is shorter: the
    # failed send, the fault's zero torque after it (IDLE is not tried if that fails too)
    # and, on slcan, closing the port then wait at most three tenths of the shortest
    # (slcan-fast closes within its own COMMAND_TIMEOUT, 5 ms, and bounds its open too).
    SEND_TIMEOUT = 0.005

    def __init__(
        self,
        config: BridgeConfig,
        on_sample: Callable[[JointSample], None] = lambda s: None,
        on_notice: Callable[[str, str], None] = lambda level, text: None,
        on_fault: Callable[[str], None] = lambda reason: None,
        bus_factory: Callable[[BridgeConfig], can.BusABC] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sample_budget: float | None = None,
        after_sample: Callable[[JointSample], None] | None = None,
    ) -> None:
        """``sample_budget``: composed (nodes.rig_node), the controller's tick in ``on_sample``.

        It runs in this thread, so one that takes longer faults the drive (zero torque, IDLE)
        instead of being excused later as a host stall, as a stalled controller process would
        trip the stale-effort watchdog. From inside the process a host stall that lands in
        the tick looks the same, so it faults too (stall_ride_through excuses it elsewhere).
        ``after_sample``: composed, the node's other work of the sample (the command gate,
        the graph check, markers), called after ``on_sample`` and outside its budget, so a
        slow graph query is never reported as a slow tick.
        """
        self.config = config
        self.send_timeout = min(
            self.SEND_TIMEOUT, 0.1 * min(config.encoder_timeout, config.effort_timeout)
        )
        self.sample_budget = sample_budget
        self.after_sample = after_sample
        self.core = BridgeCore(config)
        self.on_sample, self.on_notice, self.on_fault = on_sample, on_notice, on_fault
        self._factory = bus_factory or (lambda c: open_bus(c.interface, c.channel, c.bitrate))
        self.clock = clock
        self.bus: can.BusABC | None = None
        self.lock = threading.RLock()
        self.tx = 0
        self.send_errors = 0
        self.reconnects = 0
        self.open_failures = 0
        self.ticks = 0
        self.late_ticks = 0
        self.stalls = 0
        self.stall_max = 0.0
        self.samples = 0
        self.sample_gap_max = 0.0
        self.sample_gaps_over_5_periods = 0
        self._last_sample_at: float | None = None
        self._requests: queue.SimpleQueue[Request] = queue.SimpleQueue()
        self._arm_request: Request | None = None
        self._stop = threading.Event()
        self._stopped: bool | None = None  # stop()'s result, once it has run
        self._thread: threading.Thread | None = None
        self._log_writer: can.CanutilsLogWriter | None = None
        self._faults_seen = 0
        self.error: BaseException | None = None
        if config.can_log:
            self._log_writer = can.CanutilsLogWriter(config.can_log, channel=config.channel)
        load = config.bus_load()
        level = 'warn' if load > BUS_LOAD_WARNING else 'info'
        self.core.notices.append(
            (
                level,
                f'bus load at {config.rate_hz:g} Hz on '
                f'{config.bitrate / 1e3:g} kbit/s: {load * 100:.1f} % '
                f'worst case' + (' (above 70 %!)' if level == 'warn' else ''),
            )
        )

    # ------------------------------------------------------------ control

    def open(self) -> None:
        """Open the bus now (raises if it cannot: a node should not start without it)."""
        self.bus = self._factory(self.config)
        self.core.bus_up = True

    def start(self) -> BridgeRunner:
        if self.bus is None:
            self.open()
        self._thread = threading.Thread(target=self._run, name='can-bridge', daemon=True)
        self._thread.start()
        return self

    def find_drive(self, timeout: float, settle: float = 0.2) -> tuple[bool, str]:
        """Configure's check: the probe frames to both axes, then wait for both heartbeats.

        Waits at least `settle` and at most `timeout`, until both axes have beaten and
        answered a probe; an axis still silent is probed again every `settle` (a reply late
        behind a busy host or a booting drive must not read as "no drive"). Then it
        detects the generation and, on 0.6, sends `BridgeCore.configure_frames` and waits
        up to 0.3 s for the SDO replies. The bus thread must be running. (found, what was
        seen: protocol, states, errors and the drive's settings).
        """
        with self.lock:
            self._send(self.core.version_polls())
        start = asked = self.clock()
        while True:
            with self.lock:
                beating = all(m.heartbeat_at is not None for m in self.core.monitors.values())
                silent = self.core.unprobed()
                if silent and self.clock() - asked >= settle:
                    self._send(self.core.version_polls(again=True))
                    asked = self.clock()
            waited = self.clock() - start
            if (beating and not silent and waited >= settle) or waited >= timeout:
                break
            if not self.alive:
                break
            self._stop.wait(0.01)
        with self.lock:
            protocol = self.core.detect()
            self._send(self.core.configure_frames())
        start = self.clock()
        while self.clock() - start < min(timeout, 0.3) and self.alive:  # the SDO replies
            with self.lock:
                if self.core.configure_reads_done():
                    break
            self._stop.wait(0.005)
        with self.lock:
            core, c = self.core, self.config
            drive = core.check_drive()
            parts = []
            for n, mon in core.monitors.items():
                role = 'motor' if n == c.motor_node else 'pole'
                if mon.heartbeat_at is None:
                    parts.append(f'{role} node {n}: silent')
                else:
                    parts.append(
                        f'{role} node {n}: {p.state_name(mon.state)}, '
                        f'error {core.describe_error(mon.error)}'
                    )
            if core.version_seen is not None:
                parts.append(core.version_seen)
            parts += drive
            notices = self._take_notices()
        self._deliver(notices)
        found = all(m.heartbeat_at is not None for m in core.monitors.values())
        summary = '; '.join(parts) + f'; protocol {protocol or "unknown"}'
        if found and protocol is None:
            summary += f' ({core.protocol_problem})'
        if core.drive_problem is not None:
            summary += f'; arming refused: {core.drive_problem}'
        return found, summary

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def submit(self, kind: str) -> Request:
        """Queue an arm request for the bus thread (which confirms it from the heartbeat)."""
        if kind != 'arm':
            return self.act(kind)
        req = Request(kind)
        if not self.alive:
            req.finish(False, 'bridge not running')
        else:
            self._requests.put(req)
        return req

    def act(self, kind: str, reason: str = '') -> Request:
        """Disarm, e-stop or fault now, in this thread: frames are on the bus when it returns.

        Works whether or not the bus thread is alive (a dead thread's drive still gets its
        zero torque and IDLE while the bus is open).
        """
        req = Request(kind)
        with self.lock:
            now = self.clock()
            core = self.core
            if kind == 'disarm':
                frames, text = core.disarm(now), 'disarmed: zero torque, then IDLE sent'
            elif kind == 'signal':
                frames, text = core.disarm(now, 'signal received'), 'disarmed on a signal'
            elif kind == 'estop':
                frames = core.estop(now)
                text = 'e-stop sent: zero torque, IDLE, Estop on both axes'
            elif kind == 'fault':
                frames, text = core.external_fault(now, reason), f'fault: {reason}'
            else:
                req.finish(False, f'unknown request {kind!r}')
                return req
            self._send(frames)
            self._finish_arm()
            notices = self._take_notices()
        self._deliver(notices)
        req.finish(True, text)
        return req

    def set_effort(self, force: float) -> bool:
        """An effort command: stored, and forwarded as a torque at once while armed."""
        with self.lock:
            ok, frames = self.core.on_effort(force, self.clock())
            if frames:
                self._send(frames)
            notices = (
                self._take_notices()
                if self.core.notices or self.core.faults != self._faults_seen
                else None
            )
        if notices:
            self._deliver(notices)
        return ok

    def stop(self, timeout: float = 2.0, confirm_timeout: float = 0.25) -> bool:
        """Zero torque, then IDLE, always; then close the bus. True if a heartbeat confirmed it.

        In order, each wait bounded: the bus thread is told to stop and joined (at most
        `timeout`); the core disarms and its zero torque and IDLE are sent, on a bus reopened
        once if a send or receive failure had closed it, and even if the bus thread did not
        end (then without its lock, which it may hold while stuck in a driver call); the
        received frames are read for at most `confirm_timeout` for a heartbeat of the motor
        axis out of CLOSED_LOOP_CONTROL; without one, the zero torque and IDLE are sent once
        more. The bus is closed in every case.

        If the drive never answers (unpowered, cable off, frames lost), stop() returns False
        after those bounded waits and logs a warning; nothing more can be done from the host:
        the drive keeps its last state until its own watchdog (axis.config.enable_watchdog,
        which every rig should enable) expires on the silence and disarms it.
        """
        if self._stopped is not None:
            return self._stopped  # once: a second call must not reopen the bus
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        stuck = self._thread is not None and self._thread.is_alive()
        locked = self.lock.acquire(timeout=0.0 if stuck else timeout)
        try:
            confirmed = self._final_disarm(confirm_timeout, stuck)
            notices = self._take_notices()
            self._close_bus()
            if self._log_writer is not None:
                self._log_writer.stop()
                self._log_writer = None
        finally:
            if locked:
                self.lock.release()
        self._stopped = confirmed
        self._deliver(notices)
        return confirmed

    def _final_disarm(self, confirm_timeout: float, stuck: bool) -> bool:
        """stop()'s zero torque and IDLE, the wait for the heartbeat, and the one resend."""
        core = self.core
        frames = core.disarm(self.clock(), 'shutdown')
        if stuck:
            core.notices.append(
                ('error', 'bus thread did not stop: zero torque and IDLE sent from this thread')
            )
        if self.bus is None:
            try:
                self.bus = self._factory(self.config)
                core.bus_up = True
            except Exception as exc:  # noqa: BLE001 - python-can raises many types
                core.notices.append(
                    (
                        'error',
                        f'shutdown: cannot reopen the bus for zero torque and IDLE ({exc}); '
                        "the drive's own watchdog must disarm it",
                    )
                )
                return False
        self._send(frames)
        if self._idle_seen(confirm_timeout):
            return True
        self._send(core.disarm_frames())
        core.notices.append(
            (
                'warn',
                f'shutdown: no heartbeat confirmed IDLE within {confirm_timeout * 1e3:.0f} ms; '
                'zero torque and IDLE sent again (drive silent? its own watchdog must '
                'disarm it)',
            )
        )
        return False

    def _idle_seen(self, timeout: float) -> bool:
        """Read frames until a heartbeat shows the motor axis not in closed loop (bounded)."""
        motor = self.config.motor_node
        deadline = self.clock() + timeout
        while True:
            bus = self.bus
            left = deadline - self.clock()
            if bus is None or left <= 0.0:
                return False
            try:
                msg = bus.recv(timeout=left)
            except Exception:  # noqa: BLE001 - a failed receive only ends the wait
                return False
            if msg is None:
                return False
            try:
                rec = self.core.decoder.decode(
                    msg, nodes=self.core._nodes, cmds=self.core._from_drive
                )
            except p.FrameError:
                continue
            if (
                isinstance(rec, p.Heartbeat)
                and rec.node_id == motor
                and rec.axis_state != p.AxisState.CLOSED_LOOP_CONTROL
            ):
                return True

    # ------------------------------------------------------------ the thread

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # a bug here must still leave the drive IDLE
            self.error = exc
            with self.lock:  # the frames first: a callback below may fail too
                self._send(self.core.on_bus_error(self.clock(), f'bridge thread died: {exc!r}'))
                notices = self._take_notices()
            self.on_notice('error', f'bridge thread died: {exc!r}')
            self._deliver(notices)

    def _loop(self) -> None:
        period = self.config.period
        next_tick = self.clock()
        next_reopen = 0.0
        alive_at, allowed = self.clock(), period
        while not self._stop.is_set():
            now = self.clock()
            if now - alive_at > allowed + self.STALL_MARGIN:
                self._stalled(alive_at + allowed, now)
            if self.bus is None:
                if now >= next_reopen:
                    next_reopen = now + self.config.reconnect_period
                    with self.lock:
                        self._reopen()
                if self.bus is None:
                    with self.lock:
                        self._serve_requests(now)
                        notices = self._take_notices()
                    self._deliver(notices)
                    allowed = min(period, max(0.0, next_reopen - now))
                    alive_at = self.clock()
                    self._stop.wait(allowed)
                    continue
                next_tick = now
            with self.lock:
                self._serve_requests(now)
                if now >= next_tick:
                    self.ticks += 1
                    self._send(self.core.tick(now))
                    next_tick += period
                    if next_tick < now:  # fell more than a period behind: resync
                        self.late_ticks += 1
                        next_tick = now + period
                self._finish_arm()
                notices = self._take_notices()
            self._deliver(notices)
            alive_at = self.clock()
            if alive_at - now > self.STALL_MARGIN:  # stopped between two clock reads
                self._stalled(now, alive_at)
                alive_at = self.clock()
            allowed = max(0.0, next_tick - alive_at)
            self._receive(allowed)

    def _stalled(self, start: float, end: float) -> None:
        """The thread did not run from start to end: read what queued up, then excuse it."""
        self.stalls += 1
        self.stall_max = max(self.stall_max, end - start)
        with self.lock:
            self._send(self.core.excuse(start, end))
            if end - start > 0.5 * self.config.encoder_timeout:
                self.core.notices.append(
                    (
                        'warn',
                        f'bridge stalled {(end - start) * 1e3:.1f} ms '
                        '(host load?): up to stall_ride_through not '
                        'counted against the drive',
                    )
                )
        for _ in range(10000):  # what queued up meanwhile, before any judgement
            if self.bus is None or not self._receive(0.0):
                break

    def _receive(self, timeout: float) -> bool:
        """One frame (waiting up to timeout, outside the lock) into the core; False if none."""
        bus = self.bus
        if bus is None:
            return False
        try:
            msg = bus.recv(timeout=timeout)
        except (can.CanError, OSError, ValueError) as exc:
            with self.lock:
                if bus is self.bus:  # not already closed by a send failure elsewhere
                    self._bus_failed(f'receive failed: {exc}')
                notices = self._take_notices()
            self._deliver(notices)
            return False
        if msg is None:
            return False
        with self.lock:
            now = self.clock()
            if self._log_writer is not None:
                self._log_writer.on_message_received(msg)
            frames, sample = self.core.on_frame(msg, now)
            if frames:
                self._send(frames)
            if sample is not None:
                self._count_sample(sample.received_at)
            self._finish_arm()
            notices = (
                self._take_notices()
                if self.core.notices or self.core.faults != self._faults_seen
                else None
            )
        if sample is not None:
            started = self.clock()
            self.on_sample(sample)
            took = self.clock() - started
            if self.sample_budget is not None and took > self.sample_budget:
                with self.lock:
                    self._send(
                        self.core.external_fault(
                            self.clock(),
                            f'the bus thread was held {took * 1e3:.0f} ms in the controller '
                            f'tick (limit {self.sample_budget * 1e3:.0f} ms: a slow tick, or '
                            'the process stopped meanwhile)',
                        )
                    )
                    late = self._take_notices()
                self._deliver(late)
            if self.after_sample is not None:
                self.after_sample(sample)
        if notices:
            self._deliver(notices)
        return True

    def _count_sample(self, at: float) -> None:
        """Gaps between joint samples: what a controller's stale check will see, or worse."""
        self.samples += 1
        if self._last_sample_at is not None:
            gap = at - self._last_sample_at
            self.sample_gap_max = max(self.sample_gap_max, gap)
            if gap > 5.0 * self.config.period:
                self.sample_gaps_over_5_periods += 1
        self._last_sample_at = at

    def _serve_requests(self, now: float) -> None:
        while True:
            try:
                req = self._requests.get_nowait()
            except queue.Empty:
                return
            frames, refusal = self.core.request_arm(now)
            self._send(frames)
            if refusal is not None:
                req.finish(False, refusal)
            else:
                if self._arm_request is not None:
                    self._arm_request.finish(False, 'superseded by a newer arm request')
                self._arm_request = req
            self._finish_arm()

    def _finish_arm(self) -> None:
        req = self._arm_request
        if req is None:
            return
        result = self.core.arm_result()
        if result is not None:
            self._arm_request = None
            req.finish(*result)

    def _send(self, frames: list[can.Message]) -> None:
        """Send under the lock (held by every caller); each send waits at most send_timeout.

        python-can bounds ``send(msg, timeout)`` on socketcan (select for the TX queue)
        and virtual (a receiver's bounded queue); on stock slcan only the write itself
        (pyserial's write_timeout), not the ``tcdrain`` that follows it nor the open; its
        serial ignores the timeout. A send that cannot finish raises, and the bus is failed.
        A bus with ``send_many`` (slcan-fast) takes all the frames in one write, bounded the
        same way (can/buses.py) without changing the port's write_timeout (a tcsetattr)
        between batches and single frames.
        """
        bus = self.bus
        if bus is None or not frames:
            return
        send_many = getattr(bus, 'send_many', None)
        try:
            if send_many is not None:
                send_many(frames, self.send_timeout)  # one write for them (slcan-fast)
            else:
                for msg in frames:
                    bus.send(msg, self.send_timeout)
        except (can.CanError, OSError, ValueError) as exc:
            self.send_errors += 1
            self._bus_failed(f'send failed: {exc}')
            return
        self.tx += len(frames)
        if self._log_writer is not None:
            stamp = time.time()
            for msg in frames:
                msg.timestamp = stamp
                msg.is_rx = False
                self._log_writer.on_message_received(msg)

    def _bus_failed(self, detail: str) -> None:
        """Fault, try the zero torque and IDLE once, then close; the loop reopens."""
        frames = self.core.on_bus_error(self.clock(), detail)
        bus = self.bus
        self.bus = None
        if bus is not None:
            for msg in frames:
                try:
                    bus.send(msg, self.send_timeout)
                except (can.CanError, OSError, ValueError):
                    break
            try:
                bus.shutdown()
            except (can.CanError, OSError, ValueError):
                pass

    def _reopen(self) -> None:
        try:
            self.bus = self._factory(self.config)
        except (can.CanError, OSError, ValueError) as exc:
            self.open_failures += 1
            if self.open_failures == 1 or self.open_failures % 20 == 0:
                self.core.notices.append(
                    ('warn', f'reopening the bus failed ({self.open_failures}x): {exc}')
                )
            return
        self.reconnects += 1
        self.core.bus_up = True
        self.core.notices.append(
            (
                'info',
                f'bus reopened ({self.config.interface}:{self.config.channel}); still disarmed',
            )
        )

    def _close_bus(self) -> None:
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError, ValueError):
                pass

    def _take_notices(self) -> tuple[list[tuple[str, str]], str | None]:
        """Under the lock: the core's pending notices, and the new fault if one latched."""
        core = self.core
        notices, core.notices[:] = list(core.notices), []
        fault = None
        if core.faults != self._faults_seen:
            self._faults_seen = core.faults
            fault = core.fault or ''
        return notices, fault

    def _deliver(self, taken: tuple[list[tuple[str, str]], str | None]) -> None:
        """Outside the lock: log the notices, then report a new fault."""
        notices, fault = taken
        for level, text in notices:
            self.on_notice(level, text)
        if fault is not None:
            self.on_fault(fault)
