"""The rig chain's latency from a candump -L log: encoder reply in, torque out.

    python -m fdtsmc_ros.bench.rig_latency FILE.log

The log is the bridge's (``can_log:=FILE``, or ``fdtsmc hil --can-log FILE``): every frame
received and sent, stamped with the bridge process's wall clock (received frames when the
bus read them, sent frames when they were written). The chain measured is the whole loop
as the drive sees it: the second Get_Encoder_Count reply of a poll (the bridge publishes a
joint state as soon as both axes' counts are in) -> DDS -> the controller -> DDS -> the
bridge -> Set_Input_Torque on the bus.

Attribution. A torque frame carries no trace of the sample it was computed from, so each
torque is attributed to the newest complete sample (both axes' replies) before it, and
each sample to its first torque only (a controller slower than the poll rate skips
samples, and a repeated command on the same sample is not a new latency). This is exact
while the chain is shorter than the poll period (2 ms at the 500 Hz rig default); a longer
chain is attributed to a later sample and reads short by whole poll periods, which
``late_suspect`` counts: torques whose attributed sample is younger than ``floor_us``
(default 150 us, below any DDS round trip measured here) are more likely a later sample's.

Only torques the bridge forwards while armed count: the zero torques in the arming and
disarm sequences go out in the same write as a Set_Axis_State frame (same stamp) and are
left out, as is everything while the motor axis was last commanded to anything but
CLOSED_LOOP_CONTROL.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
import json
from pathlib import Path
import sys

import can
import numpy as np

from fdtsmc_ros.can.protocol import AxisState, Cmd, split_id
from fdtsmc_ros.control.timing import percentile_summary
from fdtsmc_ros.runs.entry import standalone

FLOOR_US = 150.0


@dataclass
class RigLatency:
    """What the log showed; `latencies_us` in the order of the torques."""

    latencies_us: list[float] = field(default_factory=list)
    samples: int = 0
    torques: int = 0  # armed, forwarded torque frames
    repeats: int = 0  # torques whose newest sample already had one
    late_suspect: int = 0  # attributed latency under floor_us (see module doc)
    first_at: float | None = None  # wall-clock stamps of the first and last armed torque
    last_at: float | None = None

    def summary(self) -> dict[str, float | int]:
        """p50/p99/max in us and n (NaN figures when the log has no armed torque)."""
        return percentile_summary(np.asarray(self.latencies_us, dtype=float), '_us')


def analyse(
    frames: Iterable[can.Message],
    motor_node: int = 0,
    pole_node: int = 1,
    floor_us: float = FLOOR_US,
) -> RigLatency:
    """Latency of each armed torque from the newest complete sample before it."""
    out = RigLatency()
    nodes = {motor_node, pole_node}
    batch: list[can.Message] = []
    seen: set[int] = set()
    sample_at: float | None = None
    sample_used = True
    closed_loop = False

    def flush() -> None:
        nonlocal closed_loop, sample_used
        state_frames = [
            m for m in batch if split_id(m.arbitration_id) == (motor_node, Cmd.SET_AXIS_STATE)
        ]
        for m in state_frames:
            closed_loop = (
                len(m.data) >= 4
                and int.from_bytes(bytes(m.data[:4]), 'little') == AxisState.CLOSED_LOOP_CONTROL
            )
        if state_frames or not closed_loop:
            return
        for m in batch:
            if split_id(m.arbitration_id) != (motor_node, Cmd.SET_INPUT_TORQUE):
                continue
            out.torques += 1
            if out.first_at is None:
                out.first_at = m.timestamp
            out.last_at = m.timestamp
            if sample_at is None:
                continue
            if sample_used:
                out.repeats += 1
                continue
            sample_used = True
            lat = (m.timestamp - sample_at) * 1e6
            out.latencies_us.append(lat)
            if lat < floor_us:
                out.late_suspect += 1

    for msg in frames:
        if msg.is_error_frame or msg.is_extended_id:
            continue
        node, cmd = split_id(msg.arbitration_id)
        if cmd == Cmd.GET_ENCODER_COUNT and not msg.is_remote_frame and node in nodes:
            if batch:
                flush()
                batch = []
            seen.add(node)
            if seen >= nodes:
                seen = set()
                sample_at, sample_used = msg.timestamp, False
                out.samples += 1
            continue
        if cmd in (Cmd.SET_INPUT_TORQUE, Cmd.SET_AXIS_STATE) and node == motor_node:
            if batch and batch[-1].timestamp != msg.timestamp:
                flush()
                batch = []
            batch.append(msg)
    if batch:
        flush()
    return out


def from_candump(path: str | Path, motor_node: int = 0, pole_node: int = 1) -> dict:
    """Encoder reply (drive -> host) to the torque from it: {p50_us, p99_us, max_us, n}.

    Also the armed window, first and last torque (wall clock, s; None without one).
    """
    r = analyse(can.CanutilsLogReader(str(path)), motor_node, pole_node)
    return {**r.summary(), 'armed_from': r.first_at, 'armed_to': r.last_at}


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    ap.add_argument('log', help='candump -L log (the bridge can_log, fdtsmc hil --can-log)')
    ap.add_argument('--motor-node', type=int, default=0)
    ap.add_argument('--pole-node', type=int, default=1)


def run(a: argparse.Namespace) -> int:
    try:
        r = analyse(can.CanutilsLogReader(a.log), a.motor_node, a.pole_node)
    except (OSError, ValueError) as exc:
        print(f'error: cannot read {a.log}: {exc}', file=sys.stderr)
        return 2
    print(
        json.dumps(
            {
                **r.summary(),
                'samples': r.samples,
                'torques': r.torques,
                'repeats': r.repeats,
                'late_suspect': r.late_suspect,
            }
        )
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return standalone('fdtsmc_ros.bench.rig_latency', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
