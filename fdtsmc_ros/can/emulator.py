"""An emulated two-axis ODrive v3.6 (firmware 0.5.x CANSimple) with the cart-pole behind it.

Axis 0 (node `node_ids[0]`) drives the cart: motor torque tau becomes cart force
F = sign * tau * gear_ratio / r_pulley, and its encoder turns with the motor. Axis 1 has no
motor; its encoder input reads the pole. Count 0 is cart position 0 and the hanging pole
(`pole_zero_angle`, pi from upright), as at the rig's power-on.

Behaviour emulated (and the simplifications, marked *):

- States IDLE and CLOSED_LOOP_CONTROL. Closed loop is refused (stays IDLE) while an error is
  set; on the motor-less axis it sets INVALID_STATE. *Other requested states (calibration
  and so on) set INVALID_STATE instead of running.
- Set_Input_Torque is stored always (as the firmware's input_torque register) but reaches
  the motor only in CLOSED_LOOP_CONTROL with TORQUE_CONTROL and PASSTHROUGH; otherwise the
  motor is unpowered. *Closed loop in another control mode also gives zero torque.
- Torque clamped to Kt * current_limit and, as `enable_torque_mode_vel_limit` does, to
  (+-vel_limit - vel) * vel_gain; |vel| above vel_limit * 1.2 raises CONTROLLER_FAILED
  (the firmware's overspeed error). Set_Limits changes both limits.
- Heartbeat every 100 ms and Encoder_Estimates every 10 ms per axis; Get_Encoder_Count,
  Get_Encoder_Estimates, Get_Iq and Get_Bus_Voltage_Current answered on RTR.
- Estop sets ESTOP_REQUESTED and IDLE; any error forces IDLE; Clear_Errors clears.
- Watchdog (off by default, as on a fresh ODrive): fed by any standard frame addressed to
  the axis, checked in every state; on expiry WATCHDOG_TIMER_EXPIRED and IDLE.
- shadow_count is an int32 that wraps; Set_Linear_Count shifts it; Reboot re-zeroes both
  encoders at the current positions and resets every setting.
- `hold_until_armed`: a hand holds cart and pole still at `initial_state` until the motor
  axis first enters CLOSED_LOOP_CONTROL, then lets go (the rig's pole raised by hand into
  the engage window while the host arms; without it the pole falls before a slow-starting
  host is ready).
- Hard stops at +-track_half_length: an inelastic impact that also kicks the pole
  (impulse through the cart-pole mass matrix).

Time: `advance(t)` first handles every frame waiting on the bus at the current simulated
time, then integrates (fixed RK4 step `plant_dt_s`, torque held per step) up to `t`,
sending each cyclic frame at its due step. `run(bus, stop_event)` does the same against
the wall clock. Fault hooks: `stall_encoders()`, `raise_axis_error()`, `set_silent()`,
`undervoltage()` (an error that Clear_Errors cannot clear while it lasts), `recover()`.

For measuring reaction times across processes, `run` reports events through `on_event`
(the CLI's `--events` prints them as JSON lines): every change of an axis's state or error,
and every injected fault, stamped with the run clock (CLOCK_MONOTONIC, which all processes
on the machine share). `request(fault)` injects from another thread (the CLI's `--control`
reads fault names from stdin), applied by the run loop within a plant step.
"""
from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import dataclass, field, replace
import json
import math
import queue
import signal
import sys
import threading
import time
from typing import Callable, Sequence

import can
import numpy as np

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.axis_monitor import wrap_int32
from fdtsmc_ros.can.buses import open_bus
from fdtsmc_ros.core.integrate import rk4_scalar
from fdtsmc_ros.core.plants import CartPole

FAULTS = ('encoder-stall', 'drive-error', 'bus-off')
#: Further requests `request()` and `--control` accept: a persistent error, and recovery.
CONTROLS = (*FAULTS, 'undervoltage', 'recover', 'home')


@dataclass(frozen=True)
class EmulatorConfig:
    """Rig, drive and timing parameters; defaults are the rig's (issue 4, Table 1)."""

    node_ids: tuple[int, int] = (0, 1)
    cpr: int = 500
    kt_nm_per_a: float = 8.27 / 270.0
    gear_ratio: float = 1.0
    r_pulley_m: float = 0.0125
    cart_sign: int = 1
    pole_sign: int = 1
    pole_zero_angle: float = math.pi
    track_half_length_m: float = 0.4
    m_c: float = 0.411
    m_p: float = 0.078
    L: float = 0.175
    g: float = 9.81
    initial_state: tuple[float, float, float, float] = (math.pi, 0.0, 0.0, 0.0)
    heartbeat_period_s: float = 0.1
    estimates_period_s: float = 0.01
    plant_dt_s: float = 0.001
    watchdog_enabled: bool = False
    watchdog_timeout_s: float = 0.1
    vel_limit_rev_s: float = 2.0
    current_limit_a: float = 10.0
    vel_gain: float = 1.0 / 6.0
    torque_mode_vel_limit: bool = True
    overspeed_tolerance: float = 1.2
    vbus_v: float = 24.0
    hold_until_armed: bool = False
    plant_event_period_s: float = 0.0


@dataclass
class AxisSim:
    """One emulated axis's firmware registers."""

    node_id: int
    has_motor: bool
    vel_limit: float
    current_limit: float
    state: int = p.AxisState.IDLE
    error: int = 0
    control_mode: int = p.ControlMode.POSITION_CONTROL
    input_mode: int = p.InputMode.PASSTHROUGH
    input_torque: float = 0.0
    torque: float = 0.0
    count_offset: float = 0.0
    last_feed: float = 0.0
    stalled: bool = False
    sticky_error: int = 0

    def fail(self, error: int) -> None:
        self.error |= int(error)
        self.state = p.AxisState.IDLE
        self.torque = 0.0


@dataclass
class EmulatorStats:
    received: int = 0
    sent: int = 0
    send_errors: int = 0
    rejected: Counter = field(default_factory=Counter)


class OdriveEmulator:
    """The drive and its plant; `bus` may be None for purely in-memory use (see `handle`)."""

    def __init__(self, bus: can.BusABC | None, config: EmulatorConfig | None = None,
                 log_sent: bool = False) -> None:
        self.bus = bus
        self.config = cfg = config or EmulatorConfig()
        if len(set(cfg.node_ids)) != 2:
            raise ValueError(f'need two distinct node ids, got {cfg.node_ids}')
        self.plant = CartPole(m_c=cfg.m_c, m_p=cfg.m_p, L=cfg.L, g=cfg.g)
        self.x = np.array(cfg.initial_state, dtype=float)
        self.step_index = 0
        self._hb_every = self._every(cfg.heartbeat_period_s)
        self._est_every = self._every(cfg.estimates_period_s)
        self.silent = False
        self.held = cfg.hold_until_armed
        self.stats = EmulatorStats()
        self.sent: list[tuple[float, can.Message]] | None = [] if log_sent else None
        self._nodes = frozenset(cfg.node_ids)
        self.on_event: Callable[[dict], None] | None = None
        self._outbox: list[can.Message] | None = None
        self._requests: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._power_on()
        self._seen = {n: (a.state, a.error) for n, a in self.axes.items()}

    def _every(self, period_s: float) -> int:
        """Plant steps per cyclic frame; 0 disables it (as rate_ms = 0 on the drive)."""
        return max(1, round(period_s / self.config.plant_dt_s)) if period_s > 0 else 0

    def _power_on(self, rezero: bool = False) -> None:
        """Firmware defaults; `rezero` (a reboot) makes the current positions count 0.

        At construction counts are 0 at cart position 0 and pole angle `pole_zero_angle`,
        so an emulator started with the pole near upright behaves like a rig whose pole was
        lifted after power-on.
        """
        cfg = self.config
        self.axes = {n: AxisSim(n, i == 0, cfg.vel_limit_rev_s, cfg.current_limit_a,
                                last_feed=self.t)
                     for i, n in enumerate(cfg.node_ids)}
        self.cart, self.pole = (self.axes[n] for n in cfg.node_ids)
        if rezero:
            self.cart.count_offset = -self._cart_counts_raw()
            self.pole.count_offset = -self._pole_counts_raw()

    # ------------------------------------------------------------ kinematics

    @property
    def t(self) -> float:
        return self.step_index * self.config.plant_dt_s

    def _cart_counts_raw(self) -> float:
        cfg = self.config
        return cfg.cart_sign * self.x[2] * cfg.gear_ratio / (2 * math.pi * cfg.r_pulley_m) * cfg.cpr

    def _pole_counts_raw(self) -> float:
        cfg = self.config
        return cfg.pole_sign * (self.x[0] - cfg.pole_zero_angle) / (2 * math.pi) * cfg.cpr

    def _counts(self, axis: AxisSim) -> float:
        raw = self._cart_counts_raw() if axis is self.cart else self._pole_counts_raw()
        return raw + axis.count_offset

    def _vel_rev_s(self, axis: AxisSim) -> float:
        cfg = self.config
        if axis is self.cart:
            return cfg.cart_sign * self.x[3] * cfg.gear_ratio / (2 * math.pi * cfg.r_pulley_m)
        return cfg.pole_sign * self.x[1] / (2 * math.pi)

    def linear_count(self, node_id: int) -> int:
        """The count before int32 wrapping; the start pose sits mid-count, not on an edge."""
        return math.floor(self._counts(self.axes[node_id]) + 0.5)

    def shadow_count(self, node_id: int) -> int:
        """What the drive's int32 shadow_count register holds now."""
        return wrap_int32(self.linear_count(node_id))

    def cart_force(self) -> float:
        cfg = self.config
        return cfg.cart_sign * self.cart.torque * cfg.gear_ratio / cfg.r_pulley_m

    # ------------------------------------------------------------ fault hooks

    def stall_encoders(self, on: bool = True) -> None:
        """Stop (or resume) answering Get_Encoder_Count on both axes."""
        for axis in self.axes.values():
            axis.stalled = on

    def raise_axis_error(self, node_id: int | None = None,
                         error: int = p.AxisError.MOTOR_FAILED) -> None:
        self.axes[self.config.node_ids[0] if node_id is None else node_id].fail(error)

    def set_silent(self, on: bool = True) -> None:
        """Bus-off: neither send nor receive (its own watchdog keeps running)."""
        self.silent = on

    def undervoltage(self, on: bool = True) -> None:
        """DC_BUS_UNDER_VOLTAGE on the motor axis that re-asserts after Clear_Errors."""
        axis = self.cart
        axis.sticky_error = int(p.AxisError.DC_BUS_UNDER_VOLTAGE) if on else 0
        if on:
            axis.fail(axis.sticky_error)

    def recover(self) -> None:
        """End every injected fault (errors stay set until Clear_Errors, as on a drive)."""
        self.stall_encoders(False)
        self.set_silent(False)
        self.undervoltage(False)

    def home(self) -> None:
        """A hand puts cart and pole back at the start pose, at rest (tests, rehearsals)."""
        self.x = np.array(self.config.initial_state, dtype=float)

    def inject(self, fault: str, now: float | None = None) -> None:
        if fault == 'encoder-stall':
            self.stall_encoders()
        elif fault == 'drive-error':
            self.raise_axis_error()
        elif fault == 'bus-off':
            self.set_silent()
        elif fault == 'undervoltage':
            self.undervoltage()
        elif fault == 'recover':
            self.recover()
        elif fault == 'home':
            self.home()
        else:
            raise ValueError(f'unknown fault {fault!r}; known: {", ".join(CONTROLS)}')
        self._event({'event': 'fault', 't': self.t if now is None else now, 'fault': fault})

    def request(self, fault: str) -> None:
        """Inject `fault` from another thread; `run` applies it within a plant step."""
        if fault not in CONTROLS:
            raise ValueError(f'unknown fault {fault!r}; known: {", ".join(CONTROLS)}')
        self._requests.put(fault)

    def _event(self, event: dict) -> None:
        if self.on_event is not None:
            self.on_event(event)

    def _watch_states(self, now: float) -> None:
        """Report every state or error change of an axis since the last call."""
        for n, axis in self.axes.items():
            seen = (axis.state, axis.error)
            old = self._seen.get(n)
            if seen != old:
                self._seen[n] = seen
                self._event({'event': 'state', 't': now, 'node': n,
                             'from': p.state_name(old[0]) if old else None,
                             'to': p.state_name(axis.state),
                             'error': p.describe_axis_error(axis.error),
                             'input_torque': axis.input_torque, 'torque': axis.torque})

    # ------------------------------------------------------------ frames in

    def _send(self, msg: can.Message) -> None:
        if self.silent:
            return
        if self.sent is not None:
            self.sent.append((self.t, msg))
        if self.bus is None:
            return
        if self._outbox is not None:
            self._outbox.append(msg)
            return
        try:
            self.bus.send(msg)
            self.stats.sent += 1
        except can.CanError:
            self.stats.send_errors += 1

    def handle(self, msg: can.Message) -> None:
        """Act on one received frame at the current simulated time."""
        if self.silent or msg.is_extended_id or msg.is_error_frame:
            return
        node = msg.arbitration_id >> 5
        axis = self.axes.get(node)
        if axis is None:
            return
        axis.last_feed = self.t
        self.stats.received += 1
        try:
            rec = p.decode(msg)
        except p.FrameError as exc:
            self.stats.rejected[exc.reason] += 1
            return
        handler = self._handlers.get(type(rec))
        if handler is None:
            self.stats.rejected[p.FrameReason.UNEXPECTED] += 1
            return
        handler(self, axis, rec)

    def _on_poll(self, axis: AxisSim, rec: p.Poll) -> None:
        n = axis.node_id
        if rec.cmd == p.Cmd.GET_ENCODER_COUNT:
            if not axis.stalled:
                shadow = self.shadow_count(n)
                self._send(p.encoder_count(n, shadow, shadow % self.config.cpr))
        elif rec.cmd == p.Cmd.GET_ENCODER_ESTIMATES:
            self._send(self._estimates(axis))
        elif rec.cmd == p.Cmd.GET_IQ:
            iq = axis.torque / self.config.kt_nm_per_a
            self._send(p.iq(n, iq, iq))
        elif rec.cmd == p.Cmd.GET_BUS_VOLTAGE_CURRENT:
            power = self.cart.torque * self._vel_rev_s(self.cart) * 2 * math.pi
            self._send(p.bus_voltage_current(n, self.config.vbus_v, power / self.config.vbus_v))

    def _on_estop(self, axis: AxisSim, rec: p.Estop) -> None:
        axis.fail(p.AxisError.ESTOP_REQUESTED)

    def _on_set_state(self, axis: AxisSim, rec: p.SetAxisState) -> None:
        if rec.state == p.AxisState.IDLE:
            axis.state, axis.torque = p.AxisState.IDLE, 0.0
        elif rec.state == p.AxisState.CLOSED_LOOP_CONTROL:
            if not axis.has_motor:
                axis.fail(p.AxisError.INVALID_STATE)
            elif axis.error == 0:
                axis.state = p.AxisState.CLOSED_LOOP_CONTROL
        else:
            axis.fail(p.AxisError.INVALID_STATE)

    def _on_mode(self, axis: AxisSim, rec: p.SetControllerMode) -> None:
        axis.control_mode, axis.input_mode = rec.control_mode, rec.input_mode

    def _on_torque(self, axis: AxisSim, rec: p.SetInputTorque) -> None:
        axis.input_torque = rec.torque_nm

    def _on_limits(self, axis: AxisSim, rec: p.SetLimits) -> None:
        axis.vel_limit, axis.current_limit = rec.vel_limit_rev_s, rec.current_limit_a

    def _on_clear(self, axis: AxisSim, rec: p.ClearErrors) -> None:
        axis.error = 0

    def _on_linear_count(self, axis: AxisSim, rec: p.SetLinearCount) -> None:
        raw = self._counts(axis) - axis.count_offset
        axis.count_offset = rec.count - math.floor(raw + 0.5)

    def _on_reboot(self, axis: AxisSim, rec: p.Reboot) -> None:
        stalled = self.cart.stalled
        self._power_on(rezero=True)
        self.stall_encoders(stalled)

    _handlers: dict[type, Callable] = {
        p.Poll: _on_poll, p.Estop: _on_estop, p.SetAxisState: _on_set_state,
        p.SetControllerMode: _on_mode, p.SetInputTorque: _on_torque, p.SetLimits: _on_limits,
        p.ClearErrors: _on_clear, p.SetLinearCount: _on_linear_count, p.Reboot: _on_reboot,
    }

    # ------------------------------------------------------------ time

    def _estimates(self, axis: AxisSim) -> can.Message:
        return p.encoder_estimates(axis.node_id, self._counts(axis) / self.config.cpr,
                                   self._vel_rev_s(axis))

    def _motor_torque(self) -> float:
        cfg, ax = self.config, self.cart
        if not (ax.state == p.AxisState.CLOSED_LOOP_CONTROL
                and ax.control_mode == p.ControlMode.TORQUE_CONTROL
                and ax.input_mode == p.InputMode.PASSTHROUGH):
            return 0.0
        t_max = cfg.kt_nm_per_a * ax.current_limit
        tau = min(max(ax.input_torque, -t_max), t_max)
        if cfg.torque_mode_vel_limit:
            vel = self._vel_rev_s(ax)
            tau = min(max(tau, (-ax.vel_limit - vel) * cfg.vel_gain),
                      (ax.vel_limit - vel) * cfg.vel_gain)
        return tau

    def _checks(self) -> None:
        cfg, now = self.config, self.t
        for axis in self.axes.values():
            if cfg.watchdog_enabled and now - axis.last_feed > cfg.watchdog_timeout_s:
                axis.fail(p.AxisError.WATCHDOG_TIMER_EXPIRED)
            if axis.sticky_error:
                axis.fail(axis.sticky_error)
        ax = self.cart
        if (ax.state == p.AxisState.CLOSED_LOOP_CONTROL
                and abs(self._vel_rev_s(ax)) > ax.vel_limit * cfg.overspeed_tolerance):
            ax.fail(p.AxisError.CONTROLLER_FAILED)

    def _hard_stops(self) -> None:
        h, x = self.config.track_half_length_m, self.x
        if abs(x[2]) < h:
            return
        x[2] = math.copysign(h, x[2])
        if x[3] * x[2] > 0.0:                 # moving into the stop: stop the cart dead
            dv = -x[3]
            x[3] = 0.0
            x[1] += 3.0 * math.cos(x[0]) * dv / (4.0 * self.config.L)

    def _step(self) -> None:
        self.cart.torque = tau = self._motor_torque()
        if self.held and self.cart.state == p.AxisState.CLOSED_LOOP_CONTROL:
            self.held = False
            self._event({'event': 'released', 'sim_t': self.t})
        if not self.held:
            self.x = np.array(rk4_scalar(self.plant.rates, tuple(self.x),
                                         self.cart_force() if tau else 0.0, 0.0, 0.0,
                                         self.config.plant_dt_s))
            self._hard_stops()
        self.step_index += 1
        self._checks()
        k = self.step_index
        if self._hb_every and k % self._hb_every == 0:
            for axis in self.axes.values():
                self._send(p.heartbeat(axis.node_id, axis.error, axis.state))
        if self._est_every and k % self._est_every == 0:
            for axis in self.axes.values():
                self._send(self._estimates(axis))

    def run_to(self, t: float) -> None:
        """Integrate to the last plant step at or before `t`, without reading the bus."""
        end = math.floor(t / self.config.plant_dt_s + 1e-9)
        while self.step_index < end:
            self._step()

    def poll_bus(self) -> int:
        """Handle every frame already waiting on the bus; returns how many."""
        n = 0
        while self.bus is not None and (msg := self.bus.recv(timeout=0.0)) is not None:
            self.handle(msg)
            n += 1
        return n

    def advance(self, t: float) -> None:
        """Handle waiting frames at the current simulated time, then integrate to `t`."""
        self.poll_bus()
        self.run_to(t)

    def run(self, stop_event: threading.Event, faults: Sequence[tuple[str, float]] = (),
            clock: Callable[[], float] = time.monotonic) -> None:
        """Real time: block on the bus until the next plant step, handle, integrate, repeat."""
        assert self.bus is not None
        start = clock() - self.t
        pending = sorted(faults, key=lambda f: f[1])
        dt = self.config.plant_dt_s
        plant_every = self._every(self.config.plant_event_period_s)
        next_plant = 0
        send_many = getattr(self.bus, 'send_many', None)
        if send_many is not None:      # a loop iteration's replies in one write
            self._outbox = []
        while not stop_event.is_set():
            wait = (self.step_index + 1) * dt - (clock() - start)
            try:
                msg = self.bus.recv(timeout=max(0.0, wait))
            except can.CanError:
                msg = None
                self.stats.rejected['bus receive error'] += 1
            wall = clock()
            now = wall - start
            self.run_to(now)
            while msg is not None:      # drain what is waiting: one frame a step lags
                self.handle(msg)
                try:
                    msg = self.bus.recv(timeout=0.0)
                except can.CanError:
                    msg = None
                    self.stats.rejected['bus receive error'] += 1
            while pending and pending[0][1] <= now:
                self.inject(pending.pop(0)[0], wall)
            while not self._requests.empty():
                self.inject(self._requests.get_nowait(), wall)
            if self._outbox:
                out, self._outbox = self._outbox, []
                try:
                    send_many(out)
                    self.stats.sent += len(out)
                except can.CanError:
                    self.stats.send_errors += len(out)
            if self.on_event is not None:
                self._watch_states(wall)
                if plant_every and self.step_index >= next_plant:
                    next_plant = self.step_index + plant_every
                    self._event({'event': 'plant', 't': wall, 'pole': float(self.x[0]),
                                 'cart': float(self.x[2]), 'torque': self.cart.torque,
                                 'state': p.state_name(self.cart.state)})


def run(bus: can.BusABC, stop_event: threading.Event, config: EmulatorConfig | None = None,
        faults: Sequence[tuple[str, float]] = (),
        on_event: Callable[[dict], None] | None = None,
        control: Callable[[OdriveEmulator], None] | None = None) -> OdriveEmulator:
    """Run an emulator in real time on `bus` until `stop_event` is set; returns it.

    `control(emu)`, if given, is started in a daemon thread (for example a stdin reader
    calling `emu.request`).
    """
    emu = OdriveEmulator(bus, config)
    emu.on_event = on_event
    if control is not None:
        threading.Thread(target=control, args=(emu,), daemon=True).start()
    emu.run(stop_event, faults)
    return emu


def _print_event(event: dict) -> None:
    print(json.dumps(event), flush=True)


def _stdin_control(emu: OdriveEmulator) -> None:
    """One fault name (or 'recover', 'undervoltage') a line; unknown ones are reported."""
    for line in sys.stdin:
        name = line.strip()
        if not name:
            continue
        try:
            emu.request(name)
        except ValueError as exc:
            print(json.dumps({'event': 'error', 'message': str(exc)}), flush=True)


def parse_fault(text: str) -> tuple[str, float]:
    """'encoder-stall@2.5' -> ('encoder-stall', 2.5)."""
    name, _, at = text.partition('@')
    if name not in FAULTS or not at:
        raise argparse.ArgumentTypeError(f'expected FAULT@T with FAULT in {FAULTS}, got {text!r}')
    return name, float(at)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog='python -m fdtsmc_ros.can.emulator',
        description='Emulated two-axis ODrive (fw 0.5.x CANSimple) with the cart-pole rig '
                    'behind it, in real time on a python-can bus.')
    ap.add_argument('--interface', default='slcan',
                    help='python-can interface, or slcan-fast (default slcan)')
    ap.add_argument('--channel', required=True, help='e.g. a pty path from pty_hub')
    ap.add_argument('--bitrate', type=int, default=1000000)
    ap.add_argument('--node-ids', type=int, nargs=2, default=(0, 1), metavar=('CART', 'POLE'))
    ap.add_argument('--cpr', type=int, default=500, help='counts per rev (ODrive: 4 x PPR)')
    ap.add_argument('--watchdog-timeout', type=float, default=0.0,
                    help='enable the drive watchdog with this timeout in s (0: disabled)')
    ap.add_argument('--initial-angle', type=float, default=math.pi,
                    help='pole angle from upright at start, rad (count 0 stays at hanging)')
    ap.add_argument('--track-half-length', type=float, default=0.4)
    ap.add_argument('--kt', type=float, default=8.27 / 270.0, help='torque constant Nm/A')
    ap.add_argument('--gear-ratio', type=float, default=1.0)
    ap.add_argument('--r-pulley', type=float, default=0.0125)
    ap.add_argument('--duration', type=float, default=0.0, help='stop after S seconds (0: never)')
    ap.add_argument('--inject', type=parse_fault, action='append', default=[],
                    metavar='FAULT@T', help=f'inject a fault at T s; FAULT in {FAULTS}')
    ap.add_argument('--hold-until-armed', action='store_true',
                    help='hold cart and pole at the start pose until the motor axis is armed')
    ap.add_argument('--events', action='store_true',
                    help='print state changes and faults as JSON lines (CLOCK_MONOTONIC t)')
    ap.add_argument('--plant-events', type=float, default=0.0, metavar='PERIOD',
                    help='with --events, also the true pole angle and cart position every '
                         'PERIOD s (0: never)')
    ap.add_argument('--control', action='store_true',
                    help=f'read faults to inject from stdin, one a line: {", ".join(CONTROLS)}')
    args = ap.parse_args(argv)
    cfg = replace(EmulatorConfig(), node_ids=tuple(args.node_ids), cpr=args.cpr,
                  watchdog_enabled=args.watchdog_timeout > 0,
                  watchdog_timeout_s=args.watchdog_timeout or 0.1,
                  initial_state=(args.initial_angle, 0.0, 0.0, 0.0),
                  track_half_length_m=args.track_half_length, kt_nm_per_a=args.kt,
                  gear_ratio=args.gear_ratio, r_pulley_m=args.r_pulley,
                  hold_until_armed=args.hold_until_armed,
                  plant_event_period_s=args.plant_events)
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    if args.duration > 0:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    bus = open_bus(args.interface, args.channel, args.bitrate)
    print(f'emulated ODrive on {args.interface}:{args.channel}, nodes {cfg.node_ids}',
          flush=True)
    try:
        emu = run(bus, stop, cfg, args.inject, _print_event if args.events else None,
                  _stdin_control if args.control else None)
    finally:
        try:
            bus.shutdown()
        except can.CanError as exc:   # the hub went first: nothing left to close
            print(f'bus shutdown: {exc}', file=sys.stderr)
    print(f'stopped at t={emu.t:.3f} s: received {emu.stats.received}, sent {emu.stats.sent}, '
          f'rejected {dict(emu.stats.rejected)}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
