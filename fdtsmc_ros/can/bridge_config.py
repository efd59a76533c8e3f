"""The CAN bridge's flat parameter table and its validated configuration (no ROS imports).

Same pattern as core.config: one table that the node declares from and ``--help`` prints,
and ``bridge_config(values)`` that turns a flat dict into checked objects, raising
ParameterError on the first broken rule, so a bad params file stops the node at start.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

from fdtsmc_ros.can.arming import ArmingConfig
from fdtsmc_ros.can.protocol import MAX_NODE_ID, bridge_bus_load
from fdtsmc_ros.can.rig_units import RigGeometry
from fdtsmc_ros.params.rules import FINITE, POSITIVE, ParameterError
from fdtsmc_ros.params.table import Param

BRIDGE_PARAMS: tuple[Param, ...] = (
    Param(
        'interface',
        'socketcan',
        'python-can interface (socketcan on the rig; slcan, slcan-fast, virtual, ... elsewhere)',
    ),
    Param('channel', 'can0', 'python-can channel (can0, or a pty path from pty_hub)'),
    Param(
        'protocol',
        'auto',
        'ODrive CANSimple generation: auto (detected at configure from Get_Version), '
        '0.5 (ODrive v3.6) or 0.6 (Pro, S1, Micro); arming is refused until it is known',
    ),
    Param(
        'endpoints_file',
        '',
        "0.6: a flat_endpoints.json for a firmware the package does not ship ('': the shipped "
        'lists, chosen by the Get_Version reply)',
    ),
    Param(
        'drive_watchdog_timeout',
        0.0,
        "the drive's own watchdog: 0.6 writes this timeout and enables it by SDO at "
        'configure, s (0: leave the drive as configured; 0.5 cannot set it over CAN)',
        0.0,
        10.0,
    ),
    Param(
        'autostart',
        False,
        'configure and activate at start (fdtsmc hil, tests); false: start unconfigured '
        'and wait for the lifecycle transitions (ros2 lifecycle set, a launch file)',
    ),
    Param(
        'configure_timeout',
        1.0,
        'configure fails unless both axes send a heartbeat within this (an axis silent to '
        'the firmware probes is asked again every 0.2 s meanwhile), s',
    ),
    Param(
        'bitrate',
        1000000,
        'CAN bitrate, bit/s (for the bus load and adapters that set it)',
        10000,
        1000000,
    ),
    Param('motor_node', 0, 'CANSimple node id of the cart motor axis', 0, MAX_NODE_ID),
    Param(
        'pole_node', 1, 'CANSimple node id of the axis whose encoder reads the pole', 0, MAX_NODE_ID
    ),
    Param('rate_hz', 500.0, 'bridge rate: count polls and torque commands per second', 1.0, 2000.0),
    Param(
        'cart_cpr',
        500,
        'motor encoder counts per motor revolution (ODrive cpr = 4 x PPR)',
        1,
        1 << 24,
    ),
    Param('pole_cpr', 500, 'pole encoder counts per revolution (ODrive cpr = 4 x PPR)', 1, 1 << 24),
    Param('pulley_radius', 0.0125, 'cart pulley radius, m'),
    Param('gear_ratio', 1.0, 'motor turns per pulley turn'),
    Param('torque_sign', 1, 'direction of the cart: +1 or -1 (motor turn vs +x)'),
    Param('pole_sign', 1, 'direction of the pole encoder: +1 or -1'),
    Param('pole_zero_angle', math.pi, 'pole angle from upright at count 0, rad (hangs: pi)'),
    Param('torque_limit', 0.3, 'bridge clamp on the motor torque, Nm'),
    Param('kt', 8.27 / 270.0, 'motor torque constant, Nm/A (8.27 / KV)'),
    Param('current_limit', 10.0, 'current limit sent with Set_Limits and used in the clamp, A'),
    Param('vel_limit', 50.0, 'velocity limit sent with Set_Limits, motor rev/s'),
    Param(
        'effort_stale_periods', 25, 'fault when no effort command for this many periods', 1, 10000
    ),
    Param('encoder_timeout', 0.05, 'fault when an axis sends no count reply for this long, s'),
    Param(
        'heartbeat_timeout',
        0.25,
        'fault when an axis sends no heartbeat for this long, s (the drive sends one every 100 ms)',
    ),
    Param(
        'stall_ride_through',
        0.1,
        'at most this much of a stall of the bridge itself is '
        'not counted against the drive or the controller, s (0: every stall counts)',
        0.0,
        1.0,
    ),
    Param(
        'confirm_timeout',
        0.5,
        'refuse arming if CLOSED_LOOP_CONTROL is not confirmed within this, s',
    ),
    Param('track_limit', 0.38, 'fault when |cart position| exceeds this while armed, m'),
    Param('reconnect_period', 0.5, 'retry opening the bus this often after a bus error, s'),
    Param('can_log', '', 'log every frame sent and received to this candump -L file'),
    Param(
        'realtime',
        False,
        'SCHED_FIFO at rt_priority (10 if 0) for the bridge and every thread it starts, memory '
        'locked, pinned to realtime_cpus; refused with a log where the host does not permit '
        'it (docs/design/reliability.md)',
    ),
    Param('rt_priority', 0, 'SCHED_FIFO priority with realtime, 1-99 (0: 10)', 0, 99),
    Param('realtime_cpus', '', "CPUs for the bridge with realtime, '1' or '0-1' ('' any)"),
    Param('diagnostics_period', 0.5, '/diagnostics period, s (faults publish at once)'),
    Param(
        'marker_rate_hz',
        30.0,
        'cart-pole MarkerArray on /cartpole/markers per second, from the encoder counts (0: off)',
        0.0,
        100.0,
    ),
    Param('pole_half_length', 0.175, 'pole half-length L for the markers, m'),
    Param('track_half_length', 0.4, 'half the physical track for the markers, m'),
)
BRIDGE_PARAM_NAMES = tuple(p.name for p in BRIDGE_PARAMS)
BRIDGE_DEFAULTS = {p.name: p.default for p in BRIDGE_PARAMS}
BUS_LOAD_WARNING = 0.70
PROTOCOLS = ('auto', '0.5', '0.6')
# The generations the bridge drives; 'auto' resolves to one of them or refuses to arm.
WIRED_PROTOCOLS = ('0.5', '0.6')


@dataclass(frozen=True)
class BridgeConfig:
    """The CAN bridge's parameters once checked: bus, nodes, rig geometry, limits and timeouts."""

    interface: str
    channel: str
    protocol: str  # 'auto', or a generation in WIRED_PROTOCOLS
    endpoints_file: str
    drive_watchdog_timeout: float
    autostart: bool
    configure_timeout: float
    bitrate: int
    motor_node: int
    pole_node: int
    rate_hz: float
    cart: RigGeometry  # cpr, pulley, gear, sign of the motor axis
    pole: RigGeometry  # cpr, sign and zero angle of the pole axis
    torque_limit: float
    kt: float
    current_limit: float
    vel_limit: float
    effort_timeout: float
    encoder_timeout: float
    heartbeat_timeout: float
    confirm_timeout: float
    stall_ride_through: float
    track_limit: float
    reconnect_period: float
    can_log: str
    diagnostics_period: float
    marker_rate_hz: float
    pole_half_length: float
    track_half_length: float
    realtime: bool = False
    rt_priority: int = 0  # 0: nodes.realtime.DEFAULT_PRIORITY
    realtime_cpus: str = ''  # parsed by the node (nodes.realtime.parse_cpus)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def nodes(self) -> tuple[int, int]:
        return (self.motor_node, self.pole_node)

    def arming(self) -> ArmingConfig:
        return ArmingConfig(
            motor_node=self.motor_node,
            watched_nodes=self.nodes,
            vel_limit_rev_s=self.vel_limit,
            current_limit_a=self.current_limit,
            confirm_timeout_s=self.confirm_timeout,
            heartbeat_timeout_s=self.heartbeat_timeout,
        )

    def bus_load(self) -> float:
        """Worst-case fraction of the bus: per period a torque and two RTR polls + replies."""
        return bridge_bus_load(self.rate_hz, self.bitrate)


def _int(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ParameterError(name, f'an integer in [{low}, {high}]', value)
    return value


def _number(name: str, value: object, low: float, high: float, rule: str) -> float:
    """``value`` as a float if it is a number (not a bool) in [low, high], else ParameterError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise ParameterError(name, rule, value)
    return float(value)


def _sign(name: str, value: object) -> int:
    if isinstance(value, bool) or value not in (1, -1):
        raise ParameterError(name, '+1 or -1', value)
    return int(value)


def bridge_config(values: dict[str, Any]) -> BridgeConfig:
    """Validate a flat parameter dict; ParameterError names the first broken rule."""
    unknown = sorted(set(values) - set(BRIDGE_PARAM_NAMES))
    if unknown:
        raise ParameterError(unknown[0], 'a known parameter', values[unknown[0]])
    v = dict(BRIDGE_DEFAULTS)
    v.update(values)
    for name in ('interface', 'channel', 'can_log', 'endpoints_file'):
        if not isinstance(v[name], str):
            raise ParameterError(name, 'a string', v[name])
    if not v['interface']:
        raise ParameterError('interface', 'a python-can interface name', v['interface'])
    if v['protocol'] not in PROTOCOLS:
        raise ParameterError('protocol', 'one of ' + ', '.join(PROTOCOLS), v['protocol'])
    if v['protocol'] != 'auto' and v['protocol'] not in WIRED_PROTOCOLS:
        raise ParameterError(
            'protocol',
            'auto or one this bridge drives (' + ', '.join(WIRED_PROTOCOLS) + ')',
            v['protocol'],
        )
    wd = _number(
        'drive_watchdog_timeout',
        v['drive_watchdog_timeout'],
        0.0,
        10.0,
        'a number of seconds in [0, 10]',
    )
    if 0.0 < wd <= 0.05:
        raise ParameterError(
            'drive_watchdog_timeout', '0 (off) or above 0.05 s (a few bridge periods)', wd
        )
    for name in ('autostart', 'realtime'):
        if not isinstance(v[name], bool):
            raise ParameterError(name, 'true or false', v[name])
    rt_priority = _int('rt_priority', v['rt_priority'], 0, 99)
    configure_timeout = POSITIVE.check('configure_timeout', v['configure_timeout'])
    if configure_timeout <= 0.1:
        raise ParameterError(
            'configure_timeout', '> 0.1 (the drive beats every 100 ms)', configure_timeout
        )
    bitrate = _int('bitrate', v['bitrate'], 10000, 1000000)
    motor = _int('motor_node', v['motor_node'], 0, MAX_NODE_ID)
    pole = _int('pole_node', v['pole_node'], 0, MAX_NODE_ID)
    if motor == pole:
        raise ParameterError('pole_node', f'different from motor_node ({motor})', pole)
    rate = POSITIVE.check('rate_hz', v['rate_hz'])
    if rate > 2000.0:
        raise ParameterError('rate_hz', '<= 2000 (two count replies a period)', rate)
    cart = RigGeometry(
        cpr=_int('cart_cpr', v['cart_cpr'], 1, 1 << 24),
        r_pulley_m=POSITIVE.check('pulley_radius', v['pulley_radius']),
        gear_ratio=POSITIVE.check('gear_ratio', v['gear_ratio']),
        cart_sign=_sign('torque_sign', v['torque_sign']),
    )
    pole_geo = RigGeometry(
        cpr=_int('pole_cpr', v['pole_cpr'], 1, 1 << 24),
        pole_sign=_sign('pole_sign', v['pole_sign']),
        pole_zero_angle=FINITE.check('pole_zero_angle', v['pole_zero_angle']),
    )
    effort_periods = _int('effort_stale_periods', v['effort_stale_periods'], 1, 10000)
    timeouts = {
        n: POSITIVE.check(n, v[n])
        for n in (
            'encoder_timeout',
            'heartbeat_timeout',
            'confirm_timeout',
            'reconnect_period',
            'diagnostics_period',
            'torque_limit',
            'kt',
            'current_limit',
            'vel_limit',
            'track_limit',
            'pole_half_length',
            'track_half_length',
        )
    }
    marker_rate = _number(
        'marker_rate_hz', v['marker_rate_hz'], 0.0, 100.0, 'a rate in [0, 100] Hz (0: off)'
    )
    ride = _number(
        'stall_ride_through', v['stall_ride_through'], 0.0, 1.0, 'a number of seconds in [0, 1]'
    )
    if timeouts['heartbeat_timeout'] <= 0.1:
        raise ParameterError(
            'heartbeat_timeout', '> 0.1 (the drive beats every 100 ms)', v['heartbeat_timeout']
        )
    return BridgeConfig(
        interface=v['interface'],
        channel=v['channel'],
        protocol=v['protocol'],
        endpoints_file=v['endpoints_file'],
        drive_watchdog_timeout=wd,
        autostart=v['autostart'],
        configure_timeout=configure_timeout,
        bitrate=bitrate,
        motor_node=motor,
        pole_node=pole,
        rate_hz=rate,
        cart=cart,
        pole=pole_geo,
        effort_timeout=effort_periods / rate,
        **timeouts,  # each by its own name
        stall_ride_through=ride,
        can_log=v['can_log'],
        marker_rate_hz=marker_rate,
        realtime=v['realtime'],
        rt_priority=rt_priority,
        realtime_cpus=str(v['realtime_cpus']),
    )
