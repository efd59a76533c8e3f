"""``controller_node`` (node ``fdtsmc_controller``): the law at a fixed rate over /joint_states.

Velocities are first differences of encoder counts over the sample period (stamps), or the
configured estimator. ``timer`` picks what clocks the loop: ``deadline`` (absolute
deadlines in the main thread, callbacks between ticks), ``sample`` (each tick on the first
new joint state after a control instant, through a wait set on the sensor subscription;
callbacks in a second thread) or ``rclpy`` (create_timer, for comparison). No executor
spins the sensor subscription: the loop takes samples itself. Every live parameter change
goes through core.config.controller_config, so a refused value changes nothing and an
accepted one is swapped in at the start of a tick. docs/design/control.md has the reference.

With ``swing_up: true`` (docs/guides/swing_up.md) the controller stands a hanging pole up: nothing
is pushed until ``~/swing_up_start`` (std_srvs/Trigger) arms it, ``~/swing_up_stop`` takes
that back; each mode change is logged, the status carries ``mode`` and ``energy`` and
/diagnostics the mode logic's state.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
import math
import os
import struct
import sys
import threading
import time
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from fdtsmc_ros.control.config import (
    CONTROLLER_PARAMS,
    PARAM_NAMES,
    ControllerConfig,
    controller_config,
)
from fdtsmc_ros.control.control_core import OBSERVER_RESTART_GAP, ZERO_DIAG, ControlCore
from fdtsmc_ros.control.supervisor import ENGAGED, STALE, Supervisor
from fdtsmc_ros.control.swing_up_modes import BALANCE
from fdtsmc_ros.control.timing import FixedRateLoop, PeriodStats, percentile_summary
from fdtsmc_ros.model.joints import STATE_JOINTS, STATUS_FIELDS
from fdtsmc_ros.nodes import realtime
from fdtsmc_ros.nodes.common import (
    DIAGNOSTICS_TOPIC,
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    STATUS_TOPIC,
    NeverSpun,
    StartupError,
    accept,
    declare,
    declare_table,
    diagnostics,
    hot_logger,
    refuse,
    reliable_qos,
    sensor_qos,
    table_node_main,
)
from fdtsmc_ros.nodes.sample_loop import MAX_TAKES, SampleClockedLoop
from fdtsmc_ros.nodes.tick_cdr import Float64ArrayWriter, JointStateView
from fdtsmc_ros.params.rules import ParameterError

NODE_NAME = 'fdtsmc_controller'
# Deep enough that a flood of other joints' states (5-30 kHz measured) cannot push the
# newest own sample out of the queue between two ticks; each tick takes them all (bounded).
SENSOR_DEPTH = 100
SENSOR_LOG_S = 5.0  # one line per kind of ignored sample at most this often, with its count
# A tick whose publish calls (effort, then status) take longer than this is counted and
# logged: no new command left for the drive meanwhile. One over SLOW_PUBLISH_ALWAYS_S is
# always logged, shorter ones at most every SLOW_PUBLISH_LOG_S. Measured here: now and then
# one Fast DDS write blocks about 330 ms (its shared-memory port health check sleeps
# 1000/3 ms holding the participant's send mutex), with or without load, synchronous or
# asynchronous (docs/design/reliability.md, "A publish that blocks").
SLOW_PUBLISH_S = 0.02
SLOW_PUBLISH_ALWAYS_S = 0.1
SLOW_PUBLISH_LOG_S = 1.0
# Node-level parameters (beside control.config's table): the real-time request.
NODE_PARAMS = {
    'realtime': (
        False,
        'SCHED_FIFO at rt_priority (10 if 0), memory locked, pinned to realtime_cpus; '
        'refused with a log where the host does not permit it (docs/design/reliability.md)',
    ),
    'realtime_cpus': ('', "CPUs for the control process with realtime, '1' or '0-1' ('' any)"),
}
IGNORED_KINDS = ('foreign', 'duplicate_names', 'length_mismatch', 'unreadable')
PREDICTION_STEPS_WARN = 800  # swing-up catch prediction steps per call (400 at 200 Hz)
USE_SIM_TIME = 'use_sim_time'
SIM_TIME_REFUSED = (
    'use_sim_time true is refused: the control loop runs on the steady clock '
    '(absolute deadlines, sample ages), not on /clock'
)


class OwnLayout(NamedTuple):
    """Where this node's joints sit in a JointState's name list, and how many names."""

    i1: int
    i3: int
    count: int


def judge_names(names: tuple[str, ...], joints: tuple[str, str]) -> OwnLayout | tuple[str, str]:
    """OwnLayout for a name list holding both ``joints`` once each, else (kind, reason).

    A kind is one of IGNORED_KINDS: another robot's joints (``foreign``) or a name given
    twice (``duplicate_names``; which of the two would be the joint's is unknowable).
    """
    j1, j3 = joints
    if j1 not in names or j3 not in names:
        return ('foreign', f'joint state for other joints {list(names)} (not {j1}, {j3})')
    if len(set(names)) != len(names):
        return ('duplicate_names', f'joint state names a joint twice: {list(names)}')
    return OwnLayout(names.index(j1), names.index(j3), len(names))


class RclpyTimerLoop:
    """The same tick driven by rclpy's ``create_timer`` (``timer: rclpy``), for comparison.

    It keeps FixedRateLoop's interface (stats, set_rate, stop).
    """

    def __init__(self, node: Node, rate_hz: float, step) -> None:
        self.node, self.step, self.period = node, step, 1.0 / rate_hz
        self.stats = PeriodStats()
        self._last: float | None = None
        self._timer = node.create_timer(self.period, self._fire)

    def _fire(self) -> None:
        now = time.perf_counter()
        if self._last is not None:
            self.stats.add(now - self._last)
        self._last = now
        self.step(now)

    def set_rate(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self.node.destroy_timer(self._timer)
        self._timer = self.node.create_timer(self.period, self._fire)

    def stop(self) -> None:
        self._timer.cancel()


INSTANT_LEAD = 0.25  # of a period: how early a sample may serve its control instant


class BridgeClockedLoop:
    """The composed rig's loop (nodes.rig_node): the bridge's joint samples clock each tick.

    No thread and no deadline of its own: ticks are owed at control instants ``1/rate_hz``
    apart, and each is served on the bridge's receive path by the first sample after it
    (every sample is kept, the newest acted on), so its torque frame leaves from the same
    call. A sample up to ``INSTANT_LEAD`` of a period early serves the instant, so at equal
    rates an arrival's jitter does not push its tick to the next sample. At a bridge rate
    above the control rate the period error is bounded by the bridge's period, as in
    ``timer: sample``. It keeps the period statistics the
    diagnostics report, as the other loops do.
    """

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self.stats = PeriodStats()
        self._last: float | None = None
        self._instant: float | None = None
        self._stopped = False

    def set_rate(self, rate_hz: float) -> None:
        """From the next instant."""
        self.period = 1.0 / rate_hz

    def due(self, now: float) -> bool:
        """True if a tick is owed at ``now`` (then the next instant is a period on)."""
        if self._stopped:
            return False
        if self._instant is None:
            self._instant = now
        if now < self._instant - INSTANT_LEAD * self.period:
            return False
        if self._last is not None:
            self.stats.add(now - self._last)
        self._last = now
        self._instant += self.period
        if (behind := now - self._instant) >= 0.0:  # a silence: skip the missed instants
            missed = int(behind / self.period) + 1
            self.stats.overruns += missed
            self._instant += missed * self.period
        return True

    def stop(self, timeout: float = 1.0) -> None:
        self._stopped = True


class ControllerNode(Node):
    """The law at a fixed rate on this node's joints' samples; a thin shell on ControlCore.

    Why a node this shape: the loop (deadline, sample or rclpy timer) owns its thread and
    takes its sensor samples itself, parameter services run in their own thread
    (common.ParameterServer) and a change is swapped in between ticks, so neither foreign
    traffic nor a parameter storm decides when a tick runs.
    """

    def __init__(self, clocked_by_bridge: bool = False) -> None:
        """``clocked_by_bridge``: composed with the bridge (nodes.rig_node); see `tick_on`."""
        super().__init__(NODE_NAME)
        self.composed = clocked_by_bridge
        # composed: where each tick's effort goes at once (the bridge's torque frame)
        self.command: Callable[[float], object] | None = None
        if self.get_parameter(USE_SIM_TIME).value:
            raise StartupError(f'{self.get_name()}: {SIM_TIME_REFUSED}')
        declare_table(self, CONTROLLER_PARAMS)
        self.realtime_on = bool(declare(self, 'realtime', *NODE_PARAMS['realtime']))
        cpus_text = declare(self, 'realtime_cpus', *NODE_PARAMS['realtime_cpus'])
        try:
            self.realtime_cpus = realtime.parse_cpus(cpus_text)
        except ValueError as exc:
            raise StartupError(f'{NODE_NAME}: bad parameter: realtime_cpus: {exc}') from exc
        values = self._values()
        try:
            self.config = controller_config(values)
        except ParameterError as exc:
            raise StartupError(f'{NODE_NAME}: bad parameter: {exc}') from exc
        self.core = ControlCore(self.config)
        self.supervisor = Supervisor(self.config.safety)
        # newest taken: (receive perf time, stamp s, x1, x3, applied cart force N or None)
        self._sample = None
        self._new_sample = False  # taken since the last step
        self._fresh = None  # the last sample measure() accepted (same layout)
        self._pending = None  # a validated configuration for the loop to swap in
        # _pending, config and armed change together: in sample mode the services run in the
        # executor's thread while the loop swaps a configuration in
        self._config_lock = threading.Lock()
        self.faults = 0  # ticks whose computation failed (zero effort each)
        self.slow_publishes = 0  # ticks whose publish calls took over SLOW_PUBLISH_S
        self.publish_max_s = 0.0
        self._slow_publish_logged = -math.inf
        self.armed = False  # swing-up: the operator's ~/swing_up_start (default off)
        self._events_logged = 0  # swing-up mode changes logged so far (core.modes.events)
        self._layouts: dict[bytes, OwnLayout | tuple[str, str]] = {}  # raw names -> layout
        self.ignored = dict.fromkeys(IGNORED_KINDS, 0)  # samples not acted on, by kind
        self._ignored_logged: dict[str, float] = {}  # kind -> when it was last logged
        self._validated = None  # (the parameters _validate saw, the config it built)
        self.realtime_line = 'realtime off'
        self.observer_restarts = 0  # sample spacings above OBSERVER_RESTART_GAP
        self._last_tick = None
        self._compute = 0.0
        # how old each tick's sample was, from its stamp (the sensor's read) to the tick, s:
        # the DDS hop's share of the loop's delay (diagnostics sample_age_us)
        self._ages: deque[float] = deque(maxlen=2000)
        self.effort_pub = self.create_publisher(Float64MultiArray, EFFORT_TOPIC, reliable_qos())
        self.status_pub = self.create_publisher(Float64MultiArray, STATUS_TOPIC, sensor_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, reliable_qos())
        # Depth 1: only the newest sample matters; a deeper queue would let a busy moment
        # turn into a backlog of stale samples (measured: 8 ms latency at 1 kHz with 10).
        # The subscription is this node's own (``ros2 node info`` shows it), in a callback
        # group no executor runs: each tick takes the newest sample from it directly, so a
        # sample costs a take (tens of us) instead of an executor wake-up (about 200 us).
        self._sensor_sub = self.create_subscription(
            JointState,
            JOINT_STATES_TOPIC,
            self._on_joint_state,
            sensor_qos(depth=SENSOR_DEPTH),
            callback_group=NeverSpun(),
        )
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self._effort = Float64MultiArray()
        self._status = Float64MultiArray()
        self._status.layout.dim = [
            MultiArrayDimension(
                label=','.join(STATUS_FIELDS), size=len(STATUS_FIELDS), stride=len(STATUS_FIELDS)
            )
        ]
        self._effort_cdr = Float64ArrayWriter(self._effort, 1)
        self._status_cdr = Float64ArrayWriter(self._status, len(STATUS_FIELDS))
        self._last_state = self.supervisor.state  # WAITING: the first change logs from it
        self._say = hot_logger(self, 'control tick')
        self.failed: str | None = None
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_service(Trigger, '~/swing_up_start', self._on_swing_up_start)
        self.create_service(Trigger, '~/swing_up_stop', self._on_swing_up_stop)
        if self.composed:  # the bridge's thread runs the tick, at the bridge's scheduling
            self.realtime_line = 'composed: the bridge thread runs the loop (its realtime)'
        elif self.realtime_on or self.config.rt_priority:
            self._realtime(self.config.rt_priority or realtime.DEFAULT_PRIORITY)
        if self.composed:
            self.loop = BridgeClockedLoop(self.config.rate_hz)
        elif self.config.timer == 'rclpy':
            self.loop = RclpyTimerLoop(self, self.config.rate_hz, self._tick)
        elif self.config.timer == 'sample':
            self.loop = SampleClockedLoop(
                self.context,
                self._sensor_sub,
                JointState,
                self.config.rate_hz,
                self._on_joint_state,
                self._step,
                os.environ.get('FDTSMC_SAMPLE_EXECUTOR', 'thread'),
            )
        else:
            self.loop = FixedRateLoop(
                self.config.rate_hz, self._tick, self.config.spin_s, name='fdtsmc-control'
            )
        c = self.config
        self._warn_prediction_cost(c)
        clock = 'clocked by the bridge' if self.composed else f'{c.timer} timer'
        self.get_logger().info(
            f'{c.law_name} on {c.system} at {c.rate_hz:g} Hz ({clock}), estimator '
            f'{c.estimator}, engage within +-{c.safety.engage_angle:g} rad, '
            f'u_max {c.gains.u_max:g}'
            + (
                f'; swing-up on (track +-{c.swing_up.track_limit:g} m): nothing pushed until '
                '~/swing_up_start'
                if c.swing_up.enabled
                else ''
            )
        )

    def _warn_prediction_cost(self, c: ControllerConfig) -> None:
        """The catch prediction runs its horizon in control periods (docs/guides/swing_up.md).

        At the rig's 200 Hz its 400 steps take 0.35 ms median, ~1 ms p99 of a 5 ms period
        (fdtsmc bench, catch_predict_us); at 1 kHz the 2000 steps take longer than the
        period, so the ticks near upright would overrun.
        """
        su = c.swing_up
        steps = su.catch_predict * c.rate_hz
        if su.enabled and steps > PREDICTION_STEPS_WARN:
            self.get_logger().warning(
                f'swing-up catch prediction: {steps:.0f} steps per pass near upright at '
                f"{c.rate_hz:g} Hz (400 at the rig's 200 Hz take ~1 ms at p99): ticks may "
                'overrun their period; run swing-up at 200 Hz or shorten '
                'swing_up_catch_predict'
            )

    # --- parameters -------------------------------------------------------------------
    def _values(self, overrides: dict | None = None) -> dict:
        values = {n: self.get_parameter(n).value for n in PARAM_NAMES}
        values.update(overrides or {})
        for key in ('lqr_q',):
            values[key] = tuple(values[key])
        return values

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse the whole set if any value breaks a rule, naming the rule.

        rclpy's own parameters pass through (a ``ros2 param dump`` loads back), except
        ``use_sim_time: true``, which the steady-clock loop cannot honour.
        """
        for p in params:
            if p.name in ('timer', 'rt_priority'):
                fixed = getattr(self.config, p.name)
            elif p.name in NODE_PARAMS:
                fixed = self.get_parameter(p.name).value
            if p.name in ('timer', 'rt_priority', *NODE_PARAMS) and p.value != fixed:
                return refuse(f'{p.name} is read at start; restart the node to change it')
            if p.name == USE_SIM_TIME and p.value:
                return refuse(SIM_TIME_REFUSED)
        ours = {p.name: p.value for p in params if p.name in PARAM_NAMES}
        if not ours:
            return accept()
        try:
            built = controller_config(self._values(ours))
        except ParameterError as exc:
            self.get_logger().warning(f'refused parameter change: {exc}')
            return refuse(str(exc))
        except (TypeError, ValueError) as exc:
            self.get_logger().warning(f'refused parameter change: {exc}')
            return refuse(str(exc))
        self._validated = (_key(params), built)
        return accept()

    def _apply(self, params: list[Parameter]) -> None:
        """Validated already: build the new configuration; the loop swaps it in at a tick."""
        if not any(p.name in PARAM_NAMES for p in params):
            return
        seen, self._validated = self._validated, None
        # Built once, in _validate, from the same values (a storm costs one build a call).
        pending = seen[1] if seen is not None and seen[0] == _key(params) else None
        if pending is None:
            pending = controller_config(self._values())
        with self._config_lock:
            before = self._pending or self.config
            switched = pending.swing_up.enabled != before.swing_up.enabled
            if switched:
                # Switched on or off live: never armed by a start given under the other
                # setting (here, before the reply, so a start asked after it counts).
                self.armed = False
            self._pending = pending
        if switched:
            self.get_logger().info(
                f'swing-up {"on" if pending.swing_up.enabled else "off"}: '
                'not armed (~/swing_up_start arms it)'
            )
        cost = (pending.swing_up.enabled, pending.swing_up.catch_predict, pending.rate_hz)
        if cost != (before.swing_up.enabled, before.swing_up.catch_predict, before.rate_hz):
            self._warn_prediction_cost(pending)
        # The cheap logger: this runs in the parameter thread beside the loop.
        for p in params:
            self._say(f'parameter {p.name} set to {p.value!r}')

    def _swap_config(self) -> None:
        """At the start of a tick, in the loop's thread: never half a change in one step."""
        if self._pending is None:
            return
        with self._config_lock:
            new, self._pending = self._pending, None
            old = self.config
            self.core.reconfigure(new)
            self.config = new
        self.supervisor.config = new.safety
        if new.swing_up.enabled != old.swing_up.enabled:
            self._events_logged = 0  # a new mode logic (or none)
        if new.rate_hz != old.rate_hz:
            self.loop.set_rate(new.rate_hz)

    # --- swing-up arming ------------------------------------------------------------------
    def _on_swing_up_start(self, request: Trigger.Request, response: Trigger.Response):
        """Arm the swing-up: from here the mode logic may push (after the pole hangs still)."""
        with self._config_lock:
            config = self._pending if self._pending is not None else self.config
            if config.swing_up.enabled:
                self.armed = True
        if not config.swing_up.enabled:
            response.success, response.message = False, 'swing_up is false: nothing to start'
            return response
        response.success = True
        response.message = (
            f'swing-up armed: it pushes once the pole has hung still (mode {self.core.mode})'
        )
        self.get_logger().info(response.message)
        return response

    def _on_swing_up_stop(self, request: Trigger.Request, response: Trigger.Response):
        """Disarm: zero effort from the next tick (the mode logic goes to disarmed)."""
        was, self.armed = self.armed, False
        response.success = True
        response.message = 'swing-up disarmed: zero effort' if was else 'swing-up was not armed'
        self.get_logger().info(response.message)
        return response

    def _log_mode_changes(self) -> None:
        modes = self.core.modes
        if modes is None or len(modes.events) == self._events_logged:
            return
        for e in modes.events[self._events_logged :]:
            self._say(f'mode {e.old} -> {e.new}: {e.reason}')
        self._events_logged = len(modes.events)

    # --- sensing ------------------------------------------------------------------------
    def _on_joint_state(self, raw: bytes, received: float) -> bool:
        """Keep the newest sample for this node's joints; False (counted) for any other.

        Bound to its source: the names must hold both joints, once each, and there must be
        as many positions as names; anything else (another robot's joints, a malformed
        message) is counted by kind in the diagnostics and logged at most every
        SENSOR_LOG_S, never acted on. A layout is judged once per distinct name list.
        """
        try:
            msg = JointStateView(raw)
        except (ValueError, struct.error):
            return self._ignore('unreadable', 'joint state not readable as CDR')
        layout = self._layouts.get(msg.names_key)
        if layout is None:
            layout = self._judge(msg.names())
            if len(self._layouts) >= 64:  # bounded: a stream of ever-new name lists
                self._layouts.clear()
            self._layouts[msg.names_key] = layout
        if isinstance(layout, OwnLayout):
            i1, i3, count = layout
            pos = msg.positions
            if len(pos) != count:
                return self._ignore(
                    'length_mismatch', f'joint state has {len(pos)} positions for {count} names'
                )
            applied = None
            c = self.config
            if c.system == 'cartpole' and c.observer_input == 'applied':  # the bridge's force
                try:
                    eff = msg.efforts()
                except struct.error:
                    eff = ()
                applied = eff[i3] if len(eff) == count else None
            self._sample = (received, msg.stamp, pos[i1], pos[i3], applied)
            self._new_sample = True
            return True
        kind, text = layout
        return self._ignore(kind, text)

    def _judge(self, names: tuple[str, ...]) -> OwnLayout | tuple[str, str]:
        """OwnLayout for a name list with both joints once each, else (kind, text)."""
        return judge_names(names, STATE_JOINTS[self.config.system])

    def _ignore(self, kind: str, text: str) -> bool:
        """Count a sample not acted on; log its kind at most every SENSOR_LOG_S (cheaply)."""
        self.ignored[kind] += 1
        now = time.monotonic()
        if now - self._ignored_logged.get(kind, -math.inf) >= SENSOR_LOG_S:
            self._ignored_logged[kind] = now
            self._say(f'{text}; ignored ({self.ignored[kind]} {kind} so far)', LoggingSeverity.WARN)
        return False

    # --- the loop -----------------------------------------------------------------------
    def tick_on(self, stamp: float, pole: float, cart: float, applied: float) -> None:
        """Composed: the bridge's joint sample, in its receive thread; a tick if one is owed.

        The sample is the bridge's own (these joints, one each), so no layout check; the
        tick's effort goes to ``command`` (the torque frame) before anything is published.
        """
        received = time.perf_counter()
        self._swap_config()  # a live change applies from this sample on, as in _step
        c = self.config
        use_applied = c.system == 'cartpole' and c.observer_input == 'applied'
        self._sample = (received, stamp, pole, cart, applied if use_applied else None)
        self._new_sample = True
        if self.loop.due(received):
            self._step(received)

    def _take_samples(self) -> None:
        """Take what the sensor subscription holds (depth 1: the newest) without an executor."""
        handle = self._sensor_sub.handle
        with handle:
            for _ in range(MAX_TAKES):
                taken = handle.take_message(JointState, True)
                if taken is None:
                    break
                self._on_joint_state(taken[0], time.perf_counter())

    def _tick(self, now: float) -> None:
        """Deadline and rclpy-timer modes: take the newest sample, then step."""
        self._take_samples()
        self._step(now)

    def _step(self, now: float) -> None:
        """One control period: measure a new sample, supervise, act, publish.

        Freshness is the core's rule: only a sample ``measure`` took (finite, a new stamp)
        renews the supervisor's sample time, so a NaN, frozen or repeated-stamp stream
        goes stale (zero effort) within stale_timeout, and good samples bring it back.
        """
        self._swap_config()
        t0 = time.perf_counter()
        wall = time.time()  # when this tick starts acting (the sample's age is from here)
        period = now - self._last_tick if self._last_tick is not None else 0.0
        self._last_tick = now
        sample = self._sample
        try:
            x, state, sample_stamp, age = self._sense(now, sample)
            # Swing-up: the tick's time is the stamp of the sample taken (act's default),
            # so a replay of the bag runs the mode logic on the same clock.
            u, d = self.core.act(x, state == ENGAGED, None, self.armed, state == STALE)
        except (ArithmeticError, ValueError) as exc:
            # A computation the core could not do (an estimator or observer fed something
            # it cannot take): zero effort now, a fresh core, and say so; never a dead loop.
            self.faults += 1
            x = self._restart_core(None).state  # the failed estimate is neither used nor shown
            u, d = 0.0, ZERO_DIAG
            state, sample_stamp, age = 'fault', float('nan'), float('nan')
            self._fresh = None  # nothing to act on until a new good sample
            self._say(
                f'tick failed ({type(exc).__name__}: {exc}); zero effort, core '
                f'restarted ({self.faults} so far)',
                LoggingSeverity.ERROR,
            )
        if self.command is not None:  # composed: the torque frame first, then the topics
            self.command(u)
        age_s = wall - sample_stamp  # a sample's age from the sensor's stamp (wall clock)
        if 0.0 <= age_s < 1.0:  # NaN without one; a stamp on another clock says nothing
            self._ages.append(age_s)
        if state != self._last_state:
            self._say(f'state {self._last_state} -> {state}: {self.supervisor.reason}')
            self._last_state = state
        self._log_mode_changes()
        effort = self._effort_cdr(u)
        compute = time.perf_counter() - t0
        self._compute = compute
        # The publish instant, taken as DDS stamps a sample (source_timestamp, at the write)
        # and as the benchmark's DDS floor stamps its own: the publish call itself can last
        # as long as the reader it wakes runs first (docs/results/benchmarks.md, effort_publish_us).
        # The ROS clock: use_sim_time is refused on this node.
        stamp = time.time()
        sent = time.perf_counter()
        self.effort_pub.publish(effort)
        self.status_pub.publish(
            self._status_cdr(
                stamp,
                sample_stamp,
                x[0],
                x[1],
                x[2],
                x[3],
                u,
                d['sigma1'],
                d['sigma2'],
                d['z'],
                1.0 if state == ENGAGED else 0.0,
                period,
                compute,
                age,
                d.get('mode', math.nan),
                d.get('energy', math.nan),
            )
        )
        self._note_publish(time.perf_counter() - sent)

    def _note_publish(self, took: float) -> None:
        """Count and log a tick's publish calls that blocked (the drive waited for them)."""
        self.publish_max_s = max(self.publish_max_s, took)
        if took <= SLOW_PUBLISH_S:
            return
        self.slow_publishes += 1
        now = time.monotonic()
        if took > SLOW_PUBLISH_ALWAYS_S or now - self._slow_publish_logged >= SLOW_PUBLISH_LOG_S:
            self._slow_publish_logged = now
            self._say(
                f'publish calls took {took * 1e3:.0f} ms (a DDS write blocked: no new command'
                f' meanwhile; {self.slow_publishes} ticks over {SLOW_PUBLISH_S * 1e3:.0f} ms'
                ' so far)',
                LoggingSeverity.WARN,
            )

    def _sense(self, now: float, sample) -> tuple:
        """Measure a new sample (if any), then supervise: (x, state, sample stamp, age)."""
        core = self.core
        if self._new_sample:
            self._new_sample = False
            behind = core.rejected['stale_stamp']
            x = core.measure(sample[1], sample[2], sample[3], sample[4])
            if (
                not core.fresh
                and core.rejected['stale_stamp'] > behind
                and sample[1] > 0.0
                and self.supervisor.state == STALE
            ):
                core = self._restart_core(
                    'joint state stamps went back while stale; taking the stream up afresh'
                )
                x = core.measure(sample[1], sample[2], sample[3], sample[4])
            if core.fresh:
                self._note_spacing(sample)
                self._fresh = sample
        else:
            x = core.state
        fresh = self._fresh
        if fresh is None:
            return x, self.supervisor.update(now, None, 0.0, 0.0), float('nan'), float('nan')
        return x, self.supervisor.update(now, fresh[0], x[0], x[2]), fresh[1], now - fresh[0]

    def _restart_core(self, reason: str | None) -> ControlCore:
        """A fresh core: after a failed tick, or for a stream whose stamps went back.

        A sensor restart or one far-future stamp would otherwise lock every later sample
        out: zero effort for stale_timeout, then the next sample is a first one. ``reason``
        is logged (the failed tick logs its own): "stamps went back" only when they did.
        """
        core = ControlCore(self.config)
        core.rejected = self.core.rejected
        self.core = core
        self._events_logged = 0  # a fresh core: its mode logic starts disarmed
        if reason is not None:
            self._say(reason, LoggingSeverity.WARN)
        return core

    def _note_spacing(self, sample) -> None:
        """Log a sample spacing above the observer's stated maximum (it restarts there).

        ControlCore starts the observer afresh from the counts past OBSERVER_RESTART_GAP:
        a constant gain designed at the control period cannot correct over a long gap.
        """
        last = self._fresh
        if last is None or self.core.observer is None:
            return
        gap = sample[1] - last[1]
        if gap > OBSERVER_RESTART_GAP:
            self.observer_restarts += 1
            now = time.monotonic()
            if now - self._ignored_logged.get('spacing', -math.inf) >= SENSOR_LOG_S:
                self._ignored_logged['spacing'] = now
                self._say(
                    f'sample spacing {gap * 1e3:.1f} ms above the observer maximum '
                    f'{OBSERVER_RESTART_GAP * 1e3:.0f} ms: observer restarted from the counts '
                    f'({self.observer_restarts} so far)',
                    LoggingSeverity.WARN,
                )

    def _realtime(self, priority: int) -> None:
        """SCHED_FIFO (with ``realtime``: memory locked, CPUs) where permitted; say so."""
        if self.realtime_on:
            got = realtime.apply(priority, True, self.realtime_cpus)
        else:  # rt_priority alone: the scheduling only, as before
            got = realtime.apply(priority, False, ())
        self.realtime_line = got.line()
        if got.granted:
            self.get_logger().info(self.realtime_line)
        else:
            self.get_logger().warning(self.realtime_line)

    def _publish_diagnostics(self) -> None:
        c = self.config
        timing = self.loop.stats.summary(1.0 / c.rate_hz)
        state = self.supervisor.state
        level = DiagnosticStatus.OK if state == ENGAGED else DiagnosticStatus.WARN
        modes = self.core.modes
        if modes is not None and modes.mode != BALANCE:
            level = DiagnosticStatus.WARN  # swinging up, catching or idle: not balancing
        values = {
            'state': state,
            'reason': self.supervisor.reason,
            'law': c.law_name,
            'rate_hz': f'{c.rate_hz:g}',
            'period_err_p50_us': f'{timing["p50_us"]:.1f}',
            'period_err_p99_us': f'{timing["p99_us"]:.1f}',
            'period_err_max_us': f'{timing["max_us"]:.1f}',
            'overruns': str(timing.get('overruns', 0)),
            'compute_us': f'{self._compute * 1e6:.1f}',
            **{
                f'sample_age_us_{q}': f'{v:.0f}'
                for q, v in percentile_summary(np.asarray(self._ages) * 1e6).items()
                if q in ('p50', 'p99')
            },
            'publish_max_ms': f'{self.publish_max_s * 1e3:.1f}',
            'publish_slow': str(self.slow_publishes),
            'tick_faults': str(self.faults),
            **{f'ignored_{k}': str(v) for k, v in self.ignored.items()},
            'observer_restarts': str(self.observer_restarts),
            # the Coulomb compensation in use: friction_coulomb, or its adapted estimate
            'friction_coulomb_n': f'{self.core.friction_estimate:.4f}',
            'realtime': self.realtime_line,
            **_parameter_counts(getattr(self, 'parameter_server', None)),
            **{f'rejected_{k}': str(v) for k, v in self.core.rejected.items()},
        }
        if modes is not None:
            values.update(
                {
                    'swing_up_mode': modes.mode,
                    'swing_up_reason': modes.reason,
                    'swing_up_armed': str(self.armed).lower(),
                    'swing_up_catches': str(modes.catches),
                    'swing_up_falls': str(modes.falls),
                    'swing_up_boost': f'{self.core.swing.boost:.3f}',
                }
            )
        reason = self.supervisor.reason
        message = reason if modes is None else f'{reason}; swing-up {modes.mode}'
        msg = diagnostics(self, level, f'{NODE_NAME}: loop', message, 'sim', values)
        self.diag_pub.publish(msg)

    def _zero(self) -> None:
        for _ in range(3):
            self.effort_pub.publish(self._effort_cdr(0.0))

    def close(self) -> None:
        """Stop the loop and leave a zero command behind."""
        self.loop.stop()
        self._zero()
        timing = self.loop.stats.summary(1.0 / self.config.rate_hz)
        self.get_logger().info(
            f'stopped; period error p50 {timing["p50_us"]:.0f} us, p99 {timing["p99_us"]:.0f} '
            f'us, max {timing["max_us"]:.0f} us over {timing["n"]} periods'
        )


def _parameter_counts(server) -> dict[str, str]:
    """The parameter requests answered between ticks, deferred and forced (ParameterServer)."""
    if server is None:
        return {}
    return {
        'parameter_requests_served': str(server.served),
        'parameter_requests_deferred': str(server.deferred),
        'parameter_requests_forced': str(server.forced),
        'parameter_request_cost_us': f'{server.cost * 1e6:.0f}',
    }


def _key(params: list[Parameter]) -> tuple:
    """The names and values of a parameter change, comparable between the two callbacks."""
    return tuple((p.name, repr(p.value)) for p in params)


def main(args: list[str] | None = None) -> int:
    return table_node_main(
        'controller_node',
        NODE_NAME,
        __doc__,
        CONTROLLER_PARAMS,
        ControllerNode,
        args,
        more_help={n: f'{d} [default {v!r}]' for n, (v, d) in NODE_PARAMS.items()},
    )


if __name__ == '__main__':
    sys.exit(main())
