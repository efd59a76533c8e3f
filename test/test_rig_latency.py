"""rig_latency.from_candump on a synthetic candump -L log with known latencies (no ROS)."""

from __future__ import annotations

import math

import can
import pytest

from fdtsmc_ros.bench.rig_latency import analyse, from_candump, main
from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmingConfig, arm_frames, disarm_frames

pytestmark = pytest.mark.pure


def _write(path, frames) -> None:
    w = can.CanutilsLogWriter(str(path), channel='pty')
    for t, msg, rx in frames:
        msg.timestamp, msg.is_rx = t, rx
        w.on_message_received(msg)
    w.stop()


def _poll_period(t: float, reply_after=(0.0003, 0.0005)):
    """One bridge period: two polls out, two replies in."""
    out = [
        (t, p.poll(p.Cmd.GET_ENCODER_COUNT, 0), False),
        (t, p.poll(p.Cmd.GET_ENCODER_COUNT, 1), False),
    ]
    out += [
        (t + reply_after[0], p.encoder_count(0, 5, 5), True),
        (t + reply_after[1], p.encoder_count(1, 7, 7), True),
    ]
    return out


def test_known_latencies_are_recovered(tmp_path) -> None:
    frames = []
    t = 100.0
    for _ in range(5):  # disarmed: polls only; stray zero torques ignored
        frames += _poll_period(t)
        t += 0.002
    frames += [(t, m, False) for m in arm_frames(ArmingConfig())]
    t += 0.002
    truth = []
    for k in range(200):
        frames += _poll_period(t)
        sample = t + 0.0005  # the later reply completes the sample
        if k % 5 in (0, 3):  # a slower controller skips samples
            lat = 0.0004 + 0.00001 * (k % 37)
            frames.append((sample + lat, p.set_input_torque(0, 0.01), False))
            truth.append(lat * 1e6)
            if k % 10 == 0:  # a second command on the same sample: a repeat
                frames.append((sample + lat + 0.0001, p.set_input_torque(0, 0.01), False))
        t += 0.002
    disarmed_at = t
    frames += [(t, m, False) for m in disarm_frames(0)]
    for _ in range(5):  # after the disarm: nothing counts
        frames += _poll_period(t + 0.002)
        frames.append((t + 0.003, p.set_input_torque(0, 0.0), False))
        t += 0.002
    path = tmp_path / 'rig.log'
    _write(path, frames)
    r = analyse(can.CanutilsLogReader(str(path)))
    assert r.latencies_us == pytest.approx(truth, abs=2.0)  # log stamps: 1 us resolution
    assert r.repeats == 20 and r.late_suspect == 0
    s = from_candump(path)
    assert s['n'] == len(truth) == 80
    assert s['max_us'] == pytest.approx(max(truth), abs=2.0)
    assert s['p50_us'] == pytest.approx(sorted(truth)[40], abs=10.0)
    assert s['p50_us'] < s['p99_us'] <= s['max_us']
    # the armed window (the bench judges host stalls inside it): first torque at k = 0
    assert s['armed_from'] == pytest.approx(100.012 + 0.0005 + 0.0004, abs=2e-6)
    assert s['armed_from'] + 0.39 < s['armed_to'] < disarmed_at


def test_an_empty_or_disarmed_log_gives_nan_and_zero(tmp_path, capsys) -> None:
    path = tmp_path / 'idle.log'
    _write(path, _poll_period(1.0) + _poll_period(1.002))
    s = from_candump(path)
    assert s['n'] == 0 and all(math.isnan(s[k]) for k in ('p50_us', 'p99_us', 'max_us'))
    assert s['armed_from'] is None and s['armed_to'] is None
    assert main([str(path)]) == 0 and '"n": 0' in capsys.readouterr().out
    assert main([str(tmp_path / 'missing.log')]) == 2
    assert 'cannot read' in capsys.readouterr().err
