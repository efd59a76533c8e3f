"""``rig_node``: the CAN bridge and the controller composed in one process, no DDS in the loop.

On the rig the two-process loop is: count reply on CAN, the bridge publishes JointState, DDS,
the controller's tick, DDS, the bridge sends the torque frame; nearly all of that chain's
latency and all of its tail are the two middleware hops and executors
(docs/design/composed.md). Here the bridge's bus thread calls the controller's tick as soon
as a period's second count reply is in, and the tick's torque frame goes out from the same
call. Everything else is as with the two nodes: the same node names (``can_bridge``,
``fdtsmc_controller``), topics (joint_states, effort, status, diagnostics, still published
for recording and monitoring, after the torque frame), parameters (both tables; a params
file needs a section for each node; a ``-p`` reaches both, as in any ROS 2 process, so
``rate_hz``, the bridge's poll rate and the law's rate, is refused there and must come from
each node's section),
services (``~/arm``, ``~/disarm``, ``~/estop``, the lifecycle ones, ``~/swing_up_start``)
and safety behaviour: the bridge's watchdogs judge the effort the tick commands, a second
effort publisher on the topic still faults the drive, and an exception in the controller's
code ends the bus thread, which sends zero torque and IDLE (the process then exits 1).
Live tuning is applied at the start of a tick. The law keeps its own ``rate_hz``: each
control instant is served by the first joint sample after it (the bridge polls the counts
at its ``rate_hz``, 500 Hz in config/rig.yaml against the law's 200), as ``timer: sample``
does. With FDTSMC_FAULT_DRILL=1 in the environment (``fdtsmc hil`` sets it) SIGUSR1 is a
fault drill: the next tick raises inside the bus thread, as a bug in the law would, and the
drive must end at zero torque and IDLE.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

from fdtsmc_ros.can.bridge_config import BRIDGE_PARAMS
from fdtsmc_ros.control.config import CONTROLLER_PARAMS
from fdtsmc_ros.nodes import controller_node
from fdtsmc_ros.nodes.can_bridge_node import NODE_NAME as BRIDGE_NAME
from fdtsmc_ros.nodes.can_bridge_node import CanBridgeNode
from fdtsmc_ros.nodes.common import (
    StartupError,
    check_all_given_names,
    nodes_main,
    param_help,
    run,
)
from fdtsmc_ros.nodes.controller_node import ControllerNode
from fdtsmc_ros.nodes.param_sources import P_SOURCE

EXECUTABLE = 'rig_node'
DRILL_ENV = 'FDTSMC_FAULT_DRILL'  # '1': SIGUSR1 is the fault drill


#: Declared by both nodes with different meanings, so one value given to the whole process
#: (a ``-p``, a ``/**`` section) cannot serve both: the bridge's poll rate and the law's rate.
PER_NODE_ONLY = {
    'rate_hz': "the bridge's poll rate and the law's rate (500 and 200 Hz in config/rig.yaml)"
}


def refuse_process_wide(argv: list[str]) -> None:
    """StartupError when a PER_NODE_ONLY name reaches both nodes from a process-wide source.

    ROS 2 gives a ``-p`` to every node of a process; for these names that would set two
    different quantities to one value without a word, so the name must come from each
    node's own section of the params file.
    """
    given = check_all_given_names(argv)
    if not given:
        return
    for name, why in PER_NODE_ONLY.items():
        sources = [
            g.own.get(name) or ('a /** section' if name in g.shared else None) for g in given
        ]
        if all(src in (P_SOURCE, 'a /** section') for src in sources):
            how = '-p' if P_SOURCE in sources else 'a /** section'
            raise StartupError(
                f'{EXECUTABLE}: {name} given by {how} reaches both nodes of the process, and it '
                f"is {why}: set it in the params file's {BRIDGE_NAME} or "
                f'{controller_node.NODE_NAME} section'
            )


def _start(argv: list[str]) -> int:
    try:
        refuse_process_wide(argv)
    except StartupError as exc:  # one line and exit 2, as run() reports a bad parameter
        print(f'error: {exc}', file=sys.stderr)
        return 2
    return run(make_nodes, argv)


def realtime_note(
    controller_asks: bool, bridge_realtime: bool, fifo_already: bool, bridge_line: str
) -> tuple[bool, str]:
    """(warn, line): whose scheduling the composed loop runs at, said once at start.

    The tick runs in the bridge's bus thread, so the controller's ``realtime`` and
    ``rt_priority`` do nothing here; a params file that asks for them on the controller
    alone would otherwise run the loop at normal priority without a word.
    """
    if bridge_realtime:
        return False, f"composed: the tick runs in the bridge's bus thread ({bridge_line})"
    if fifo_already:
        return (
            False,
            "composed: the tick runs in the bridge's bus thread, at the real-time policy the "
            'process was started with',
        )
    if controller_asks:
        return True, (
            "composed: the controller's realtime and rt_priority do not apply (the tick runs "
            f"in the bridge's bus thread) and the bridge's realtime is off, so the loop runs at "
            f'normal priority: set realtime: true in the {BRIDGE_NAME} section'
        )
    return (
        False,
        "composed: the tick runs in the bridge's bus thread, at normal priority (realtime off)",
    )


def _say_realtime(bridge: CanBridgeNode, controller: ControllerNode) -> None:
    try:
        fifo_already = os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except (OSError, AttributeError):
        fifo_already = False
    warn, line = realtime_note(
        controller.realtime_on or bool(controller.config.rt_priority),
        bridge.config.realtime,
        fifo_already,
        bridge.realtime_line,
    )
    (bridge.get_logger().warning if warn else bridge.get_logger().info)(line)


class FaultDrill(RuntimeError):
    """SIGUSR1's drill: the next tick raises, as a bug in the law would (``fdtsmc hil``)."""


def make_nodes() -> tuple[CanBridgeNode, ControllerNode]:
    """The controller, then the bridge calling it; closed bridge first (zero torque, IDLE)."""
    controller = ControllerNode(clocked_by_bridge=True)
    drill = threading.Event()

    def tick(stamp: float, pole: float, cart: float, force: float) -> None:
        if drill.is_set():
            raise FaultDrill('fault drill (SIGUSR1): the controller raised in the bus thread')
        controller.tick_on(stamp, pole, cart, force)

    if os.environ.get(DRILL_ENV) == '1':  # fdtsmc hil sets it: never armed on a rig by accident
        signal.signal(signal.SIGUSR1, lambda *_: drill.set())
    try:
        bridge = CanBridgeNode(composed_tick=tick)
    except BaseException:
        controller.close()
        controller.destroy_node()
        raise
    controller.command = bridge.command_effort
    _say_realtime(bridge, controller)
    return bridge, controller


def main(args: list[str] | None = None) -> int:
    controller_help = {
        **param_help(CONTROLLER_PARAMS),
        **{n: f'{d} [default {v!r}]' for n, (v, d) in controller_node.NODE_PARAMS.items()},
    }
    return nodes_main(
        EXECUTABLE,
        __doc__,
        [(BRIDGE_NAME, param_help(BRIDGE_PARAMS)), (controller_node.NODE_NAME, controller_help)],
        _start,
        args,
    )


if __name__ == '__main__':
    sys.exit(main())
