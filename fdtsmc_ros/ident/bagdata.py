"""What identification needs from a bag, read with the mcap library and its ROS 2 decoder.

Joint states give the two positions (whole counts, as the sim and the bridge publish them)
stamped at sampling; effort commands give the force and, as their time, the recorder's
receive time less the recorder's own latency, measured on the joint states (the command
carries no stamp; it reaches the drive or the sim about as soon as it reaches the
recorder: command_shift). The excitation's description (``fdtsmc excite``) is read when
present. Any failure is an IdentError naming what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path

import numpy as np

from fdtsmc_ros.model.joints import CART_JOINT, POLE_JOINT
from fdtsmc_ros.model.names import EFFORT_TOPIC, GROUND_TRUTH_TOPIC, JOINT_STATES_TOPIC, absolute

DESCRIPTION_TOPIC = '/fdtsmc_excite/description'
# The channels a bag of a rig in the root namespace holds (the nodes' names are relative).
JS_CHANNEL = absolute(JOINT_STATES_TOPIC)
EFFORT_CHANNEL = absolute(EFFORT_TOPIC)
TRUTH_CHANNEL = absolute(GROUND_TRUTH_TOPIC)  # the sim's true state, when it was recorded


class IdentError(Exception):
    """Bad input for identification; the message is the one line the user sees."""


@dataclass
class Record:
    """Samples of one run: joint-state times and positions, command times and forces."""

    t_js: np.ndarray
    pole: np.ndarray
    cart: np.ndarray
    t_cmd: np.ndarray
    u_cmd: np.ndarray
    description: dict = field(default_factory=dict)
    source: str = ''
    simulated: bool = False  # joint states from sim_node (its ground truth is in the bag)
    # s the command times were moved earlier: the recorder's latency (read_record)
    command_shift: float = 0.0

    @property
    def duration(self) -> float:
        return float(self.t_js[-1] - self.t_js[0]) if len(self.t_js) > 1 else 0.0


def _mcap_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(path.glob('*.mcap'))
        if files:
            return files
        raise IdentError(f'{path}: no .mcap file in the bag directory')
    raise IdentError(f'{path}: no such bag (a rosbag2 MCAP directory or .mcap file)')


def read_record(path: str | Path) -> Record:
    """Joint states, effort commands and the excitation description from a bag."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    t_js, pole, cart, t_cmd, u_cmd = [], [], [], [], []
    latency: list[float] = []  # joint states: recorder log time - stamp
    description: dict = {}
    seen: set[str] = set()
    wanted = (JS_CHANNEL, EFFORT_CHANNEL, DESCRIPTION_TOPIC)
    simulated = False
    for file in _mcap_files(path):
        try:
            with open(file, 'rb') as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                try:
                    summary = reader.get_summary()
                    if summary is not None and any(
                        c.topic == TRUTH_CHANNEL for c in summary.channels.values()
                    ):
                        simulated = True
                except (McapError, ValueError, EOFError):
                    pass
                for _, channel, message, msg in reader.iter_decoded_messages(topics=wanted):
                    seen.add(channel.topic)
                    if channel.topic == JS_CHANNEL:
                        names = list(msg.name)
                        if (
                            POLE_JOINT not in names
                            or CART_JOINT not in names
                            or len(msg.position) < len(names)
                        ):
                            continue
                        st = msg.header.stamp
                        t = (
                            st.sec + st.nanosec * 1e-9
                            if (st.sec or st.nanosec)
                            else message.log_time * 1e-9
                        )
                        if st.sec or st.nanosec:
                            latency.append(message.log_time * 1e-9 - t)
                        t_js.append(t)
                        pole.append(msg.position[names.index(POLE_JOINT)])
                        cart.append(msg.position[names.index(CART_JOINT)])
                    elif channel.topic == EFFORT_CHANNEL:
                        if len(msg.data) >= 1 and np.isfinite(msg.data[0]):
                            t_cmd.append(message.log_time * 1e-9)
                            u_cmd.append(float(msg.data[0]))
                    else:
                        try:
                            description = json.loads(msg.data)
                        except (TypeError, ValueError):
                            pass
        except (McapError, OSError, ValueError, EOFError) as exc:
            if not t_js:
                raise IdentError(f'{file}: unreadable MCAP ({exc})') from exc
            break  # a damaged tail: keep what was read
    for topic, got in ((JS_CHANNEL, t_js), (EFFORT_CHANNEL, t_cmd)):
        if topic not in seen:
            raise IdentError(
                f'{path}: no {topic} in the bag (identification needs '
                f'{JS_CHANNEL} and {EFFORT_CHANNEL})'
            )
        if not got:
            raise IdentError(
                f'{path}: {topic} has no usable message (joint states need '
                f'{CART_JOINT} and {POLE_JOINT}; commands a finite force)'
            )
    order = np.argsort(t_js, kind='stable')
    corder = np.argsort(t_cmd, kind='stable')
    shift = command_shift(latency)
    return Record(
        np.asarray(t_js)[order],
        np.unwrap(np.asarray(pole)[order]),
        np.asarray(cart)[order],
        np.asarray(t_cmd)[corder] - shift,
        np.asarray(u_cmd)[corder],
        description,
        str(path),
        simulated or description.get('plant') == 'simulation',
        shift,
    )


MAX_COMMAND_SHIFT = 0.02  # s: a larger recorder latency is not a latency (clocks differ)


def command_shift(latency: list[float]) -> float:
    """How much later than they arrived the recorder logged the commands (s), from the bag.

    A command carries no stamp: its time is the recorder's log time, which is its arrival
    plus the recorder's own latency (a normal-priority Python process taking messages in
    batches). The joint states carry both, their stamp and their log time, through the same
    recorder: the median of log time - stamp is that latency, and the commands are moved
    earlier by it. Measured on the emulated ODrive path (family seed 2027 #3, 60 s): the
    bridge's reported applied force matched the logged commands 2-3 ms later, the joint
    states' median latency was 1.6 ms, and without the shift the delay came out 1.3-2.3 ms
    short on all four draws. 0 when there is no stamp, or the median is negative or over
    MAX_COMMAND_SHIFT (different clocks, not a latency).
    """
    if len(latency) < 10:
        return 0.0
    lat = float(np.median(latency))
    return lat if 0.0 < lat <= MAX_COMMAND_SHIFT else 0.0


def with_command_timeout(rec: Record, timeout: float) -> Record:
    """The force the receiver applied: zero from ``timeout`` after a command until the next.

    sim_node (command_timeout, 50 ms) and the CAN bridge (effort_stale_periods, 50 ms at
    500 Hz) both zero the force when commands stop coming; a stalled sender leaves exactly
    such holes, and the recorded last command did not act through them.
    """
    if timeout <= 0 or len(rec.t_cmd) < 2:
        return rec
    late = np.flatnonzero(np.diff(rec.t_cmd) > timeout)
    if not len(late):
        return rec
    t = np.insert(rec.t_cmd, late + 1, rec.t_cmd[late] + timeout)
    u = np.insert(rec.u_cmd, late + 1, 0.0)
    return Record(
        rec.t_js,
        rec.pole,
        rec.cart,
        t,
        u,
        rec.description,
        rec.source,
        rec.simulated,
        rec.command_shift,
    )
