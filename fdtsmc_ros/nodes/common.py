"""What every node here shares: QoS, parameter declaration, and a main() that fails clearly."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
import signal
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from fdtsmc_ros.model.names import (  # noqa: F401 - re-exported: nodes import them from here
    DIAGNOSTICS_TOPIC,
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    MARKER_FRAME,
    MARKERS_TOPIC,
    STATUS_TOPIC,
)
from fdtsmc_ros.nodes.param_sources import (
    P_SOURCE,
    GivenParameters,
    given_parameters,
    node_fqn,
)
from fdtsmc_ros.params.files import ROS_OWN_PARAMS  # noqa: F401 - accepted on every node
from fdtsmc_ros.params.files import unknown_message as _unknown_message
from fdtsmc_ros.params.table import Param


def sensor_qos(depth: int = 10) -> QoSProfile:
    """Best-effort subscriptions match both reliable and best-effort publishers."""
    return _keep_last(depth, ReliabilityPolicy.BEST_EFFORT)


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Effort commands: RELIABLE, as a ros2_control JointGroupEffortController subscribes."""
    return _keep_last(depth, ReliabilityPolicy.RELIABLE)


def diagnostics(
    node: Node, level: int, name: str, message: str, hardware_id: str, values: dict[str, str]
) -> DiagnosticArray:
    """A node's one-status /diagnostics message, stamped now: how every node reports itself."""
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.status = [
        DiagnosticStatus(
            level=level,
            name=name,
            message=message,
            hardware_id=hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
    ]
    return msg


def _keep_last(depth: int, reliability: ReliabilityPolicy) -> QoSProfile:
    """The package's topics keep the last ``depth`` samples, volatile; reliability differs."""
    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=reliability,
        durability=DurabilityPolicy.VOLATILE,
    )


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    low: float | None = None,
    high: float | None = None,
    read_only: bool = False,
) -> Any:
    """Declare one parameter with a descriptor (and a fixed range where the rule is fixed).

    A whole number given for a double (``rate_hz: 1000`` in YAML) is taken as that double;
    a value of the wrong type or out of range is a StartupError naming the rule, not
    rclpy's exception text.
    """
    desc = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
    overrides = node._parameter_overrides  # rclpy's own table of params-file and -p values
    given = overrides.get(name)
    if given is not None and isinstance(default, float) and given.type_ == Parameter.Type.INTEGER:
        overrides[name] = Parameter(name, value=float(given.value))
    try:
        return node.declare_parameter(name, default, desc).value
    except InvalidParameterTypeException as exc:
        value = overrides[name].value if name in overrides else None
        raise StartupError(
            f'{node.get_name()}: bad parameter: {name} must be {_kind(default)} (got {value!r})'
        ) from exc
    except InvalidParameterValueException as exc:
        value = overrides[name].value if name in overrides else None
        rule = (
            f'in [{low:g}, {high:g}]' if low is not None and high is not None else 'a valid value'
        )
        raise StartupError(
            f'{node.get_name()}: bad parameter: {name} must be {rule} (got {value!r})'
        ) from exc


def declare_table(node: Node, params: Iterable[Param], read_only: bool = False) -> dict[str, Any]:
    """Declare a node's parameter table in its order (a tuple default as the list ROS takes).

    The one way the controller, sim and bridge nodes declare their tables: name -> value.
    """
    return {
        p.name: declare(
            node,
            p.name,
            list(p.default) if isinstance(p.default, tuple) else p.default,
            p.description,
            p.low,
            p.high,
            read_only=read_only,
        )
        for p in params
    }


def _kind(default: Any) -> str:
    if isinstance(default, Parameter.Type):
        return 'a ' + default.name.lower().replace('_', ' ')
    if isinstance(default, bool):
        return 'true or false'
    if isinstance(default, int):
        return 'an integer'
    if isinstance(default, float):
        return 'a number'
    if isinstance(default, str):
        return 'a string'
    if isinstance(default, (list, tuple)):
        inner = _kind(default[0]) if default else 'values'
        return f'a list of {inner.removeprefix("a ").removeprefix("an ")}s'
    return f'of type {type(default).__name__}'


# The nodes node_main runs in this process: each one's default name (before ``-r __node:=``)
# and its parameter table's names (its ``--help`` lines). One entry but for a composed process.
_NODES: list[tuple[str, set[str]]] = []


def unknown_message(
    node_name: str, names: list[str], known: Iterable[str], sources: dict[str, str] | None = None
) -> str:
    """One line: the first unknown name, where it was given and the closest known one."""
    return _unknown_message(node_name, names, known, sources)


def check_given_names(argv: list[str]) -> GivenParameters | None:
    """The names given to the (first) node (nodes.param_sources); see `check_all_given_names`."""
    given = check_all_given_names(argv)
    return None if given is None else given[0]


def check_all_given_names(argv: list[str]) -> list[GivenParameters] | None:
    """The names given to each node of the process; StartupError for one no node has.

    Before the nodes are built, from their ``--help`` tables: nothing is opened or declared
    with a misspelt configuration. A params file with no section for a node (a misspelt
    section, a renamed node) is refused too, naming the file, its sections and the nearest
    name: the node would otherwise start on its defaults without a word. A ``-p`` name
    reaches every node of the process (as in ROS 2), so it need only be one node's; a
    section's names must be its node's. None when not started through node_main.
    """
    if not _NODES:
        return None
    tables = set().union(*(known for _, known in _NODES))
    out = []
    for default_name, table in _NODES:
        fqn = node_fqn(argv, default_name)
        try:
            given = given_parameters(argv, fqn)
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        if given.unmatched:
            raise StartupError(given.unmatched[0])
        for label, known, names in (
            (fqn.rsplit('/', 1)[-1], table, [n for n, w in given.own.items() if w != P_SOURCE]),
            (
                ', '.join(name for name, _ in _NODES),
                tables,
                [n for n, w in given.own.items() if w == P_SOURCE],
            ),
        ):
            unknown = sorted(set(names) - known - set(ROS_OWN_PARAMS))
            if unknown:
                raise StartupError(unknown_message(label, unknown, known, given.own))
        out.append(given)
    return out


def log_sources(node: Node, given: GivenParameters | None) -> str:
    """Log once where each parameter came from: the files' sections, ``-p``, or the default.

    The defaults are named with their values: a node started on a default it was not meant
    to have (the paper's 40 N u_max on a 0.7 m rig, say) says so in its first lines.
    """
    by_source: dict[str, list[str]] = {}
    defaults: list[str] = []
    for name in sorted(node._parameters):
        if name in ROS_OWN_PARAMS:
            continue
        where = given.source(name) if given is not None else 'default'
        if where == 'default':
            defaults.append(f'{name}={node._parameters[name].value!r}')
        else:
            by_source.setdefault(where, []).append(name)
    parts = [f'{len(v)} from {k} ({", ".join(v)})' for k, v in by_source.items()]
    parts.append(f'{len(defaults)} defaults' + (f' ({", ".join(defaults)})' if defaults else ''))
    line = 'parameters: ' + '; '.join(parts)
    node.get_logger().info(line)
    return line


def hot_logger(node: Node, where: str) -> Callable[..., None]:
    """A log call for a control loop: the same rcutils and /rosout line, made cheaply.

    rclpy's logger finds its caller through ``inspect`` (source reads) on every call:
    measured 1-10 ms a line on this machine, enough to miss several 1 kHz deadlines.
    """
    name = node.get_logger().name

    def say(message: str, severity: LoggingSeverity = LoggingSeverity.INFO) -> None:
        _rclpy.rclpy_logging_rcutils_log(int(severity), name, message, where, __file__, 0)

    return say


class NeverSpun(CallbackGroup):
    """A callback group no executor ever runs: its entities stay out of the wait set.

    rclpy's executor builds its wait set from ``filter(self.can_execute, node.subscriptions)``
    (rclpy 7, executors.py ``_wait_for_ready_callbacks``), so a subscription here is on the
    node (``ros2 node info`` lists it) but costs no executor wake-up: the owner takes its
    messages itself.
    """

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def take_loop(
    context: Any,
    takers: list[tuple[Any, type, Callable[[Any, dict], None]]],
    stop: threading.Event,
    wait_ns: int = 50_000_000,
) -> None:
    """Until ``stop``: wait on the subscriptions, then take every message each one holds.

    ``takers``: (subscription, message type, handler(msg, info)). The subscriptions belong
    to ``NeverSpun`` so no executor wakes for them; one wait set wake takes a whole burst,
    where an executor pays its own overhead (hundreds of microseconds in rclpy) per message.
    """
    with context.handle:
        ws = _rclpy.WaitSet(len(takers), 0, 0, 0, 0, 0, context.handle)
        while not stop.is_set():
            ws.clear_entities()
            for sub, _, _ in takers:
                ws.add_subscription(sub.handle)
            ws.wait(wait_ns)
            for i, (sub, kind, handle) in enumerate(takers):
                if ws.is_ready('subscription', i):
                    while taken := sub.handle.take_message(kind, False):
                        handle(*taken)


# The services rclpy's ParameterService creates on every node (rclpy/parameter_service.py).
PARAMETER_SERVICES = (
    'describe_parameters',
    'get_parameters',
    'get_parameter_types',
    'list_parameters',
    'set_parameters',
    'set_parameters_atomically',
)


#: What serving one parameter request is assumed to cost before any was measured (s):
#: measured 0.5 ms for a controller set_parameters, the first up to 9 ms.
PARAMETER_COST_S = 1e-3
#: A request that has found no gap wide enough for this long is served anyway, delaying
#: one tick (counted in ``forced``): a loop whose gaps are all shorter than a request's
#: cost (a 1 kHz sim) still answers, about ten a second.
PARAMETER_MAX_WAIT_S = 0.1


class ParameterServer:
    """The node's parameter services, kept out of the executor and served between ticks.

    Why: with the services in the loop's executor a burst of ``set_parameters`` calls (a GUI
    slider: 200 a second) runs its callbacks whenever one is ready, and one that outlasts
    the slack delays the next tick (measured: 164-389 ticks/s against 200); in a thread of
    their own they take the GIL while a tick runs, and a thread at normal priority can be
    preempted holding it, so the real-time loop waits (measured under a 200/s storm on a
    loaded host: 175 ticks/s, tick to publish p99 218 us against 90 quiet). Here the
    services sit in a callback group no executor runs (NeverSpun); a node with a fixed-rate
    loop calls ``serve_ready(until)`` in its own thread after each tick, which answers the
    waiting requests (rclpy's own callback) while each still fits before ``until`` by the
    largest cost seen lately: a request that does not fit waits for the next gap, so a
    storm is answered more slowly but does not move a tick (unless no gap has been wide
    enough for PARAMETER_MAX_WAIT_S: then one is served anyway, and counted). A change it
    accepts becomes the node's pending configuration, swapped in at the start of a tick
    (never half a change in one step). A node without such a loop serves them in a thread
    (``start()``).
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        # rclpy names them relative to the node ('name/get_parameters') or fully qualified
        heads = {node.get_name(), node.get_fully_qualified_name().strip('/')}
        names = {f'{h}/{n}' for h in heads for n in PARAMETER_SERVICES}
        self.services = [s for s in node.services if s.srv_name.lstrip('/') in names]
        group = NeverSpun()
        for srv in self.services:
            srv.callback_group = group
        self.served = 0  # requests answered (diagnostics, tests)
        self.deferred = 0  # times a waiting request did not fit before the next tick
        self.forced = 0  # requests served after PARAMETER_MAX_WAIT_S without a wide gap
        self.cost = PARAMETER_COST_S  # the largest of the last 8 costs, s
        self._costs: deque[float] = deque(maxlen=8)
        self._waiting_since: float | None = None
        self._ws: Any = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='fdtsmc-params', daemon=True)

    def start(self) -> None:
        """Serve in a thread of its own (a node without a fixed-rate loop)."""
        from fdtsmc_ros.control.timing import SWITCH_INTERVAL_S

        if not self.services:  # a node built with start_parameter_services=False
            return
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def serve_ready(self, until: float) -> int:
        """Answer the requests waiting now, each only if it fits before ``until``.

        ``until`` is a ``time.perf_counter()`` instant (the loop's next tick, less its
        margin). Never waits for a request; returns how many were answered.
        """
        if not self.services:
            return 0
        clock = time.perf_counter
        n = 0
        with self.node.context.handle:
            while ready := self._ready(0):
                for srv in ready:
                    now = clock()
                    if now + self.cost >= until:
                        if self._waiting_since is None:
                            self._waiting_since = now
                        if now - self._waiting_since < PARAMETER_MAX_WAIT_S:
                            self.deferred += 1
                            return n
                        self.forced += 1
                    self._waiting_since = None
                    self._serve(srv)
                    self._costs.append(clock() - now)
                    self.cost = max(self._costs)
                    n += 1
        return n

    def _ready(self, timeout_ns: int) -> list[Any]:
        """The services with a request waiting, after up to ``timeout_ns`` (context held)."""
        if self._ws is None:
            self._ws = _rclpy.WaitSet(0, 0, 0, 0, len(self.services), 0, self.node.context.handle)
        ws = self._ws
        ws.clear_entities()
        index = [ws.add_service(s.handle) for s in self.services]
        ws.wait(timeout_ns)
        return [srv for srv, i in zip(self.services, index) if ws.is_ready('service', i)]

    def _run(self) -> None:
        from fdtsmc_ros.nodes.realtime import normal_scheduling_here

        normal_scheduling_here()  # never at a loop's real-time priority
        context = self.node.context
        try:
            with context.handle:
                while not self._stop.is_set() and context.ok():
                    for srv in self._ready(100_000_000):  # 0.1 s: stop() is seen within it
                        self._serve(srv)
        except Exception as exc:  # noqa: BLE001 - a shut-down context ends the thread
            if not self._stop.is_set() and context.ok():
                print(f'error: parameter services stopped: {exc}', file=sys.stderr)

    def _serve(self, srv: Any) -> None:
        with srv.handle:
            taken = srv.handle.service_take_request(srv.srv_type.Request)
        if taken is None:
            return
        request, header = taken
        response = srv.callback(request, srv.srv_type.Response())
        srv.send_response(response, header)
        self.served += 1


def refuse(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    return SetParametersResult(successful=True)


def run(make_node: Callable[[], Node | tuple[Node, ...]], args: list[str] | None = None) -> int:
    """rclpy.init, build the node(s), spin until SIGINT/SIGTERM, then each node's ``close()``.

    rclpy's own signal handlers are off: they would invalidate the context before
    ``close()`` could publish its last zero command. A bad params file, a refused
    parameter or a parameter name the node does not have (params file or ``-p``) ends the
    process with one clear line and exit code 2, not a traceback. ``make_node`` may build
    several nodes (a composed process, nodes.rig_node): one executor spins them all, each
    has its parameter services, and they are closed in the order built.
    """
    argv = sys.argv if args is None else args
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl raises RCLError for an unparsable params file
        print(f'error: could not start ROS 2: {exc}', file=sys.stderr)
        return 2
    nodes: tuple[Node, ...] = ()
    servers: list[ParameterServer] = []
    code = 0
    executor = SingleThreadedExecutor()
    try:
        givens = check_all_given_names(argv)
        built = make_node()
        nodes = built if isinstance(built, tuple) else (built,)
        for i, node in enumerate(nodes):
            given = givens[i] if givens is not None and i < len(givens) else None
            _log_start(node, given)
            params = ParameterServer(node)
            node.parameter_server = params  # type: ignore[attr-defined] - its diagnostics
            servers.append(params)
            executor.add_node(node)
        node = nodes[0]
        params = servers[0]
        loop = getattr(node, 'loop', None)
        for server in servers[0 if not hasattr(loop, 'run_here') else 1 :]:
            server.start()

        def stopped() -> bool:
            for n in nodes:
                failed = getattr(n, 'failed', None)
                if failed:
                    print(f'error: {failed}', file=sys.stderr)
                    return True
            return stop.is_set() or not rclpy.ok()

        if hasattr(loop, 'run_here'):
            # The node's fixed-rate loop drives this thread; callbacks and parameter requests
            # run between ticks (ParameterServer: only the requests that fit before the next).
            serve = params.serve_ready
            if hasattr(loop, 'between_ticks'):  # sample-clocked: its executor has a thread
                loop.between_ticks = serve
                loop.run_here(lambda t: executor.spin_once(timeout_sec=t), stopped)
            else:

                def idle(seconds: float) -> None:
                    until = time.perf_counter() + seconds
                    serve(until)
                    executor.spin_once(timeout_sec=max(0.0, until - time.perf_counter()))

                loop.run_here(idle, stopped)
        else:
            while not stopped():
                executor.spin_once(timeout_sec=0.05)
        if any(getattr(n, 'failed', None) for n in nodes):
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except Exception as exc:  # noqa: BLE001 - any crash still ends in close() (zero effort)
        print(f'error: {type(exc).__name__}: {exc}', file=sys.stderr)
        code = 1
    finally:
        for server in servers:
            server.stop()
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            executor.remove_node(node)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


def _log_start(node: Node, given: GivenParameters | None) -> None:
    """Where each parameter came from, and the wildcard names left to other nodes."""
    log_sources(node, given)
    others = sorted(
        (n, where)
        for n, where in (given.shared if given else {}).items()
        if n not in node._parameters
    )
    if others:
        node.get_logger().info(
            'left to the nodes that have them (wildcard sections): '
            + ', '.join(f'{n} from {where}' for n, where in others)
        )


class StartupError(RuntimeError):
    """A configuration the node refuses to start with; the message says which and why."""


def wants_help(argv: list[str]) -> bool:
    """``-h``/``--help`` before any ``--ros-args``."""
    head = argv[1 : argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return any(a in ('-h', '--help') for a in head)


def param_help(params) -> dict[str, str]:
    """Help lines from a table of core.config.Param-like entries."""
    return {p.name: f'{p.description} [default {p.default!r}]' for p in params}


def node_main(
    executable: str,
    node_name: str,
    doc: str,
    help_lines: dict[str, str],
    start: Callable[[list[str]], int],
    args: list[str] | None = None,
) -> int:
    """A node's console script: ``--help`` lists its parameters, else ``start(argv)``."""
    return nodes_main(executable, doc, [(node_name, help_lines)], start, args)


def nodes_main(
    executable: str,
    doc: str,
    tables: list[tuple[str, dict[str, str]]],
    start: Callable[[list[str]], int],
    args: list[str] | None = None,
) -> int:
    """A console script for one node or several composed (each: its name, its help lines)."""
    argv = sys.argv if args is None else args
    if wants_help(argv):
        node_name, help_lines = tables[0]
        print_help(executable, node_name, doc, help_lines)
        for other, lines in tables[1:]:
            print(f'\nnode name: {other}\nparameters:')
            for key, text in lines.items():
                print(f'  {key:22s} {text}')
        return 0
    _NODES[:] = [(name, set(lines)) for name, lines in tables]
    return start(argv)


def table_node_main(
    executable: str,
    node_name: str,
    doc: str,
    params: Iterable[Param],
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    more_help: dict[str, str] | None = None,
) -> int:
    """node_main for a node built from a Param table: help from the table, then run(make_node)."""
    return node_main(
        executable,
        node_name,
        doc,
        {**param_help(params), **(more_help or {})},
        lambda argv: run(make_node, argv),
        args,
    )


def print_help(name: str, node_name: str, doc: str, params: dict[str, str]) -> None:
    print(f'usage: {name} [--ros-args [--params-file FILE] [-p NAME:=VALUE] [-r FROM:=TO]]\n')
    print(doc.strip() + '\n')
    print(f'node name: {node_name}\nparameters:')
    for key, text in params.items():
        print(f'  {key:22s} {text}')
