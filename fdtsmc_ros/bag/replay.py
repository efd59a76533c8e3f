"""Offline replay of a recorded sensor stream through the controller's own per-tick code.

For each recorded ``/fdtsmc_controller/status`` row, in order, the ``/joint_states`` sample
with that row's ``sample_stamp`` is looked up and fed to :class:`ControlCore` exactly as the
node does (``measure`` then ``act`` with the recorded engaged flag, and with swing-up on the
operator's arming read from the recorded mode: the mode logic is disarmed exactly when the
gate was shut; the tick's time is the sample's stamp, in the node as here), so the same parameters
reproduce the recorded effort bit for bit and changed gains show what they would have done
on the same data. Rows before the first sample present in the bag (the recorder joined
late) are skipped; later rows whose sample is missing are counted, since they make the
replay diverge. The messages are decoded by the small CDR reader here (JointState and
Float64MultiArray only), so this module needs neither rclpy nor a ROS install.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import struct
from typing import Any

import numpy as np
import yaml

from fdtsmc_ros.bag.errors import BagError, MissingTopicError, UnsupportedEncodingError
from fdtsmc_ros.bag.reader import BagReader, Problem
from fdtsmc_ros.control.config import DEFAULTS, PARAM_NAMES, ControllerConfig, controller_config
from fdtsmc_ros.control.control_core import ControlCore
from fdtsmc_ros.model.joints import (
    STATE_JOINTS,
    STATUS_FIELDS,
    STATUS_FIELDS_BEFORE_SWING_UP,
)
from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.params import files
from fdtsmc_ros.params.rules import ParameterError

JOINT_STATES = '/joint_states'
STATUS = '/fdtsmc_controller/status'
EFFORT = '/effort_controller/commands'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
ROW_SIZES = (len(STATUS_FIELDS), len(STATUS_FIELDS_BEFORE_SWING_UP))
DISARMED_CODE = 0.0  # core.swing_up_modes.MODE_CODE['disarmed']


# --------------------------------------------------------------------------- CDR


class CdrError(ValueError):
    """A message's bytes do not decode as the type its topic says."""


class _Cdr:
    """Sequential reader of little/big-endian CDR (XCDR1) with alignment from the body."""

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise CdrError('not a CDR encapsulation header')
        self.data = memoryview(data)[4:]
        self.end = '<' if data[1] == 1 else '>'
        self.pos = 0

    def _align(self, n: int) -> None:
        self.pos += -self.pos % n

    def _take(self, fmt: str, size: int) -> Any:
        self._align(size)
        if self.pos + size > len(self.data):
            raise CdrError('message cut short')
        value = struct.unpack_from(self.end + fmt, self.data, self.pos)[0]
        self.pos += size
        return value

    def u32(self) -> int:
        return self._take('I', 4)

    def i32(self) -> int:
        return self._take('i', 4)

    def string(self) -> str:
        n = self.u32()
        if self.pos + n > len(self.data):
            raise CdrError('string runs past the end of the message')
        raw = bytes(self.data[self.pos : self.pos + max(n - 1, 0)])
        self.pos += n
        return raw.decode('utf-8', 'replace')

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]

    def f64s(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0)
        self._align(8)
        if self.pos + 8 * n > len(self.data):
            raise CdrError('float64 array runs past the end of the message')
        out = np.frombuffer(self.data, dtype=self.end + 'f8', count=n, offset=self.pos)
        self.pos += 8 * n
        return out.astype(float)


@dataclass
class JointStateSample:
    """One decoded JointState: the stamp and positions the controller node would have seen."""

    sec: int
    nanosec: int
    names: list[str]
    position: np.ndarray
    effort: np.ndarray  # what the sim or the bridge reports applied (empty: none)

    @property
    def stamp(self) -> float:
        """The stamp as the controller node computes it (the same float operations)."""
        return self.sec + self.nanosec * 1e-9


def decode_joint_state(data: bytes) -> JointStateSample:
    """Header stamp, joint names and positions of a sensor_msgs/msg/JointState."""
    r = _Cdr(data)
    sec, nanosec = r.i32(), r.u32()
    r.string()  # frame_id
    names = r.strings()
    position = r.f64s()
    try:
        r.f64s()  # velocity
        effort = r.f64s()
    except CdrError:  # a message cut after its positions still replays, without a report
        effort = np.zeros(0)
    return JointStateSample(sec, nanosec, names, position, effort)


def decode_float64_array(data: bytes) -> np.ndarray:
    """The data of a std_msgs/msg/Float64MultiArray (layout skipped)."""
    r = _Cdr(data)
    for _ in range(r.u32()):
        r.string()
        r.u32()
        r.u32()
    r.u32()  # data_offset
    return r.f64s()


# --------------------------------------------------------------------------- params


def load_params(path: str | os.PathLike[str], node: str = 'fdtsmc_controller') -> dict[str, Any]:
    """The controller values ``node``'s blocks of a params file give (params.files.section).

    However the file keys them (``fdtsmc_controller``, ``/**/fdtsmc_controller``,
    ``/r1/fdtsmc_controller``, ``/**``), merged as rcl merges them; names the controller
    does not read (``use_sim_time``, another node's in a ``/**`` block) left out. The one
    reader of a controller's file for the replay, the tuner and the studies.
    Raises ParameterError (params.files.ParamsFileError: unreadable, or no block).
    """
    values = files.section(Path(path), node)
    return {k: v for k, v in values.items() if k in PARAM_NAMES}


def parse_set(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings to values, VALUE read as YAML (``4``, ``4.0``, ``true``)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ParameterError('--set', 'NAME=VALUE', item)
        if name not in PARAM_NAMES:
            raise ParameterError(name, 'a controller parameter', text)
        out[name] = yaml.safe_load(text)
    return out


def make_config(values: Mapping[str, Any]) -> ControllerConfig:
    """Validated config; lists become tuples and ints doubles the way the node passes them."""
    flat = dict(values)
    if 'lqr_q' in flat:
        flat['lqr_q'] = tuple(flat['lqr_q'])
    for name, value in flat.items():
        # A double parameter given as '4' on the command line means 4.0, as in `ros2 param`.
        if (
            isinstance(DEFAULTS.get(name), float)
            and isinstance(value, int)
            and not isinstance(value, bool)
        ):
            flat[name] = float(value)
    return controller_config(flat)


# --------------------------------------------------------------------------- replay


@dataclass
class ReplayResult:
    """Recorded vs recomputed effort per compared status row, and what could not be used."""

    time_s: np.ndarray
    recorded: np.ndarray
    recomputed: np.ndarray
    engaged: np.ndarray
    status_rows: int
    skipped_before_first_sample: int
    missing_samples: int
    effort_messages: int
    problems: list[Problem] = field(default_factory=list)
    core_faults: int = 0

    @property
    def diff(self) -> np.ndarray:
        return self.recomputed - self.recorded

    @property
    def compared(self) -> int:
        return int(self.recorded.size)

    @property
    def max_abs_diff(self) -> float:
        return float(np.max(np.abs(self.diff))) if self.compared else 0.0

    @property
    def rms_diff(self) -> float:
        return float(np.sqrt(np.mean(self.diff**2))) if self.compared else 0.0

    @property
    def mismatches(self) -> int:
        return int(np.count_nonzero(self.recomputed != self.recorded))

    @property
    def identical(self) -> bool:
        return self.compared > 0 and self.mismatches == 0 and self.missing_samples == 0

    def report(self) -> str:
        lines = [
            f'status rows:        {self.status_rows} ({self.effort_messages} effort messages)',
            f'compared:           {self.compared} rows, {int(self.engaged.sum())} engaged',
        ]
        if self.skipped_before_first_sample:
            lines.append(
                f'skipped:            {self.skipped_before_first_sample} rows before '
                'the first recorded joint state they used'
            )
        if self.missing_samples:
            lines.append(
                f'missing samples:    {self.missing_samples} rows whose joint state '
                'is not in the bag (the replay diverges there)'
            )
        if self.core_faults:
            lines.append(
                f'core faults:        {self.core_faults} ticks the controller could '
                'not compute (zero effort and a fresh core, as the node does)'
            )
        lines += [
            f'max |du|:           {self.max_abs_diff:.6g} N',
            f'rms du:             {self.rms_diff:.6g} N',
            f'rows differing:     {self.mismatches}',
            'identical:          ' + ('bit-exact' if self.identical else 'no'),
        ]
        return '\n'.join(lines)


def _check_type(bag: BagReader, topic: str, expected: str) -> None:
    found = bag.topics[topic].type
    if found != expected:
        raise UnsupportedEncodingError(
            f'{bag.path}: topic {topic} has type {found!r}, expected {expected}'
        )


def replay(path: str | os.PathLike[str], config: ControllerConfig) -> ReplayResult:
    """Run ``config``'s controller over the bag's sensor stream; BagError if it cannot."""
    with BagReader(path) as bag:
        bag.require_topics([JOINT_STATES, STATUS])
        _check_type(bag, JOINT_STATES, JOINT_STATE_TYPE)
        _check_type(bag, STATUS, ARRAY_TYPE)
        topics = [JOINT_STATES, STATUS] + ([EFFORT] if EFFORT in bag.topics else [])
        samples: dict[float, tuple[float, float]] = {}
        rows: list[np.ndarray] = []
        efforts = 0
        j1, j3 = STATE_JOINTS[config.system]
        index: tuple[tuple[str, ...], int, int] | None = None
        for message in bag.messages(topics):
            try:
                if message.topic == JOINT_STATES:
                    js = decode_joint_state(message.data)
                    names = tuple(js.names)
                    if index is None or index[0] != names:
                        if j1 not in names or j3 not in names:
                            raise MissingTopicError(
                                f'{bag.path}: {JOINT_STATES} lacks joint {j1!r} or {j3!r} '
                                f'(has {list(names)}); is --set system right?'
                            )
                        index = (names, names.index(j1), names.index(j3))
                    eff = js.effort
                    applied = float(eff[index[2]]) if eff.size == len(names) else None
                    samples[js.stamp] = (
                        float(js.position[index[1]]),
                        float(js.position[index[2]]),
                        applied,
                    )
                elif message.topic == STATUS:
                    row = decode_float64_array(message.data)
                    if row.size not in ROW_SIZES:
                        raise CdrError(
                            f'status row has {row.size} values, expected '
                            f'{len(STATUS_FIELDS)} ({",".join(STATUS_FIELDS)}) or '
                            f'the {ROW_SIZES[1]} recorded before swing-up'
                        )
                    rows.append(row)
                else:
                    efforts += 1
            except (CdrError, IndexError) as exc:
                raise BagError(
                    f'{bag.path}: cannot decode a {message.topic} message at '
                    f'{message.log_time_ns} ns: {exc}'
                ) from None
        problems = list(bag.problems)
    if not rows:
        raise MissingTopicError(f'{path}: {STATUS} has no messages')
    core = ControlCore(config)
    stale_timeout = config.safety.stale_timeout
    started = False
    skipped = missing = faults = 0
    t, rec_u, new_u, engaged = [], [], [], []
    for row in rows:
        stamp = float(row[F['sample_stamp']])
        flag = bool(row[F['engaged']])
        if math.isnan(stamp):
            x = core.state  # the node's tick before any sample
        else:
            sample = samples.get(stamp)
            if sample is None:
                if started:
                    missing += 1
                else:
                    skipped += 1
                continue
            started = True
        # Armed unless the recorded mode says the swing-up's gate was shut (disarmed).
        armed = not (row.size > F['mode'] and row[F['mode']] == DISARMED_CODE)
        # Not engaged with the last fresh sample older than the timeout: the supervisor's
        # STALE (a sensing gap, which may resume the swing-up), not the track limit.
        gap = not flag and not row[F['sample_age_s']] <= stale_timeout
        try:
            if not math.isnan(stamp):
                x = core.measure(stamp, sample[0], sample[1], sample[2])
            u, _diag = core.act(x, flag, None, armed, gap)
        except (ArithmeticError, ValueError):
            # The node's tick fault path (controller_node): zero effort, a fresh core.
            faults += 1
            core, u = ControlCore(config), 0.0
        t.append(row[F['stamp']])
        rec_u.append(row[F['u']])
        new_u.append(u)
        engaged.append(flag)
    times = np.asarray(t, dtype=float)
    return ReplayResult(
        times - times[0] if times.size else times,
        np.asarray(rec_u, float),
        np.asarray(new_u, float),
        np.asarray(engaged, bool),
        len(rows),
        skipped,
        missing,
        efforts,
        problems,
        faults,
    )


def plot_replay(result: ReplayResult, out: Path, title: str) -> Path:
    """Recorded vs recomputed effort, and their difference, over time (PNG)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    # Break the lines where rows were skipped, rather than drawing a ramp across the gap.
    t = result.time_s
    gaps = np.flatnonzero(np.diff(t) > 0.05) + 1
    t = np.insert(t, gaps, np.nan)
    recorded, recomputed, diff = (
        np.insert(a, gaps, np.nan) for a in (result.recorded, result.recomputed, result.diff)
    )
    top.plot(t, recorded, label='recorded u', lw=1.0)
    top.plot(t, recomputed, label='recomputed u', lw=1.0, alpha=0.8)
    top.set_ylabel('effort u, N')
    top.legend(loc='upper right')
    top.set_title(title)
    bottom.plot(t, diff, color='tab:red', lw=1.0)
    bottom.set_ylabel('recomputed - recorded, N')
    bottom.set_xlabel('time since first status row, s')
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
