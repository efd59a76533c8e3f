"""``fdtsmc bag play`` / ``player_node`` measured by a plain rclpy subscriber over real DDS.

Completeness: every recorded message in the window arrives, byte for byte. Timing: the
arrival times follow the recorded log times divided by --rate; the tolerance below was
measured on a 2-CPU machine under load (README figures), with margin.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rosproc import NodeProcess, spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bag.writer import BagWriter

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / 'bags' / 'cartpole_sim'
JS, EFFORT = '/joint_states', '/effort_controller/commands'
PLAYER = 'player_node'
# Arrival error vs the recorded schedule (after removing the constant offset), seconds.
# Behaviour, not speed: the typical message arrives on its recorded schedule (the p99 is
# printed; on this shared 2-core machine it reached 23-73 ms under load with the player
# itself fine, for the earlier reader as for this one, so it is not asserted).
P50_TOLERANCE = 0.005
SPAN_TOLERANCE = 0.02  # relative error of the whole window's duration


def _closed_loop_start(path: Path) -> float:
    """Seconds from the bag's start to its first joint state.

    Windows are taken after it, so the tests hold whatever the start-up took when the
    sample bag was recorded.
    """
    with BagReader(path) as bag:
        first = next(bag.messages([JS]))
        return (first.log_time_ns - bag.start_ns) * 1e-9


T0 = _closed_loop_start(SAMPLE)


def recorded(
    path: Path, topics: list[str], start: float, duration: float
) -> list[tuple[str, bytes, int]]:
    """The messages the player must send, selected the way fdtsmc_ros.bag.play does."""
    with BagReader(path) as bag:
        lo = bag.start_ns + int(round(start * 1e9))
        hi = min(bag.end_ns + 1, lo + int(round(duration * 1e9))) if duration else None
        return [(m.topic, m.data, m.log_time_ns) for m in bag.messages(topics, lo, hi)]


class Probe:
    """Raw subscriptions that note each message's bytes and arrival time."""

    def __init__(self, node, topics: dict[str, type]) -> None:
        self.got: list[tuple[str, bytes, float]] = []
        for topic, cls in topics.items():
            reliability = (
                ReliabilityPolicy.RELIABLE if topic == EFFORT else ReliabilityPolicy.BEST_EFFORT
            )
            node.create_subscription(
                cls,
                topic,
                self._on(topic),
                QoSProfile(depth=5000, reliability=reliability),
                raw=True,
            )

    def _on(self, topic: str):
        def callback(data: bytes) -> None:
            self.got.append((topic, bytes(data), time.perf_counter()))

        return callback


def play_cli(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'bag', 'play', *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def play_window(path: Path, topics: list[str], start: float, duration: float, *extra: str):
    """``bag play`` of [start, start + duration) s of topics, once subscribers are there."""
    return play_cli(
        str(path),
        '--topics',
        *topics,
        '--start',
        f'{start:.3f}',
        '--duration',
        f'{duration:g}',
        *extra,
        '--wait-for-subscribers',
        '15',
    )


def collect(
    node, probe: Probe, proc: subprocess.Popen, expected: int, timeout: float
) -> tuple[int, str, str]:
    spin_until(node, lambda: len(probe.got) >= expected or proc.poll() is not None, timeout)
    spin_until(node, lambda: len(probe.got) >= expected, 1.0)  # stragglers after exit
    out, err = proc.communicate(timeout=20)
    return proc.returncode, out, err


def timing_errors(
    want: list[tuple[str, bytes, int]], got: list[tuple[str, bytes, float]], rate: float
) -> tuple[np.ndarray, float]:
    """|arrival - scheduled| after removing the median offset; and the span ratio."""
    log = np.array([w[2] for w in want], dtype=float) * 1e-9 / rate
    arrive = np.array([g[2] for g in got])
    err = (arrive - arrive[0]) - (log - log[0])
    err -= np.median(err)
    span = (arrive[-1] - arrive[0]) / (log[-1] - log[0])
    return np.abs(err), span


def test_play_delivers_every_message_byte_for_byte(ros_node) -> None:
    topics = [JS, EFFORT]
    want = recorded(SAMPLE, topics, round(T0 + 0.5, 3), 2.0)
    assert len(want) > 2000
    probe = Probe(ros_node, {JS: JointState, EFFORT: Float64MultiArray})
    proc = play_window(SAMPLE, topics, T0 + 0.5, 2.0)
    code, out, err = collect(ros_node, probe, proc, len(want), 30)
    assert code == 0, err
    assert f'played {len(want)} messages' in out
    for topic in topics:
        sent = [w[1] for w in want if w[0] == topic]
        received = [g[1] for g in probe.got if g[0] == topic]
        assert received == sent, topic  # every message, in order, byte for byte


# Timing is measured on the effort topic alone (425 Hz recorded): a Python subscriber
# spinning once per message needs ~0.15 ms of CPU each, and on a loaded 2-CPU machine
# its share of the CPU, not the player, decided arrival times at 1.5-3.7 kHz (span ratio
# 1.5-1.9 while the player itself reported p99 lateness of 2-6 ms).
@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_play_keeps_the_recorded_timing_scaled_by_rate(ros_node, rate) -> None:
    want = recorded(SAMPLE, [EFFORT], round(T0 + 0.5, 3), 2.0)
    assert len(want) > 800
    probe = Probe(ros_node, {EFFORT: Float64MultiArray})
    started = time.perf_counter()
    proc = play_window(SAMPLE, [EFFORT], T0 + 0.5, 2.0, '--rate', str(rate))
    code, out, err = collect(ros_node, probe, proc, len(want), 30)
    assert code == 0, err
    assert [g[1] for g in probe.got] == [w[1] for w in want]
    errors, span = timing_errors(want, probe.got, rate)
    print(
        f'\nrate {rate}: {len(want)} messages; arrival error p50 '
        f'{np.percentile(errors, 50) * 1e3:.3f} ms, p99 {np.percentile(errors, 99) * 1e3:.3f} '
        f'ms, max {errors.max() * 1e3:.3f} ms, span ratio {span:.5f}; player: '
        f'{out.strip().split("; ")[-1]}; {time.perf_counter() - started:.1f} s in all'
    )
    assert abs(span - 1.0) < SPAN_TOLERANCE
    assert np.percentile(errors, 50) < P50_TOLERANCE


def _match(
    want: list[tuple[str, bytes, int]], got: list[tuple[str, bytes, float]]
) -> list[tuple[str, bytes, float]]:
    """Received messages in the recorded order (topics interleave by log time)."""
    by_topic: dict[str, list] = {}
    for g in got:
        by_topic.setdefault(g[0], []).append(g)
    out = []
    for topic, _data, _t in want:
        out.append(by_topic[topic].pop(0))
    return out


def test_bare_mcap_file_with_clock(ros_node) -> None:
    file = next(SAMPLE.glob('*.mcap'))
    want = recorded(file, [JS], round(T0 + 1.0, 3), 1.0)
    clocks: list[int] = []
    ros_node.create_subscription(
        Clock,
        '/clock',
        lambda m: clocks.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
        QoSProfile(depth=100),
    )
    probe = Probe(ros_node, {JS: JointState})
    proc = play_window(file, [JS], T0 + 1.0, 1.0, '--clock', '50')
    code, out, err = collect(ros_node, probe, proc, len(want), 30)
    assert code == 0, err
    assert [g[1] for g in probe.got] == [w[1] for w in want]
    stamps = np.array(clocks)
    assert 45 <= stamps.size <= 52  # 50 Hz for 1 s of bag time
    assert np.all(np.diff(stamps) > 0)
    assert want[0][2] - 25_000_000 <= stamps[0] and stamps[-1] <= want[-1][2] + 25_000_000
    assert np.median(np.diff(stamps)) == pytest.approx(20e6, rel=0.01)


def test_player_node_process_with_parameters(ros_node) -> None:
    want = recorded(SAMPLE, [EFFORT], round(T0 + 1.5, 3), 1.0)
    probe = Probe(ros_node, {EFFORT: Float64MultiArray})
    node = NodeProcess(
        PLAYER,
        [
            '-p',
            f'path:={SAMPLE}',
            '-p',
            f'topics:=[{EFFORT}]',
            '-p',
            f'start:={T0 + 1.5:.3f}',
            '-p',
            'duration:=1.0',
            '-p',
            'rate:=2.0',
            '-p',
            'wait_for_subscribers:=15.0',
        ],
    )
    try:
        assert spin_until(ros_node, lambda: 'bag_player' in ros_node.get_node_names(), 20)
        assert spin_until(
            ros_node, lambda: len(probe.got) >= len(want) or node.proc.poll() is not None, 30
        ), node.output()
        assert node.proc.wait(10) == 0, node.output()
    finally:
        node.stop()
    assert [g[1] for g in probe.got] == [w[1] for w in want]
    assert f'played {len(want)} messages' in node.output()


def test_topic_of_an_uninstalled_type_is_skipped_with_an_error(ros_node, tmp_path) -> None:
    bag = tmp_path / 'odd'
    with BagReader(SAMPLE) as src, BagWriter(bag) as out:
        out.add_topic(JS, src.topics[JS].type, src.topics[JS].offered_qos_profiles)
        out.add_topic(
            '/odd',
            'foo_msgs/msg/Bar',
            '',
            definition='int32 a\n',
            type_description_hash='RIHS01_' + '0' * 64,
        )
        lo = src.start_ns + int((T0 + 1.0) * 1e9)
        for m in src.messages([JS], lo, lo + 300_000_000):
            out.write(JS, m.data, m.log_time_ns)
        out.write('/odd', b'\x00\x01\x00\x00\x07\x00\x00\x00', lo)
    want = recorded(bag, [JS], 0.0, 0.0)
    probe = Probe(ros_node, {JS: JointState})
    proc = play_cli(str(bag), '--wait-for-subscribers', '15')
    code, out, err = collect(ros_node, probe, proc, len(want), 30)
    assert code == 1
    assert err.strip().splitlines()[-1] == (
        'error: /odd not played: message type foo_msgs/msg/Bar is not installed here; '
        'played the other topics'
    )
    assert [g[1] for g in probe.got] == [w[1] for w in want]
    assert f'played {len(want)} messages' in out


def test_play_bad_input_is_one_line(tmp_path) -> None:
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'\x89MCAP0\r\n' + bytes(100))
    for args, code, text in (
        ([str(junk)], 1, f'error: {junk}: '),
        ([str(SAMPLE), '--topics', '/nope'], 1, f'error: {SAMPLE} has no topic /nope'),
        ([str(SAMPLE), '--rate', '0'], 2, 'error: rate must be > 0'),
    ):
        proc = play_cli(*args)
        _out, err = proc.communicate(timeout=30)
        assert proc.returncode == code, err
        assert 'Traceback' not in err and len(err.strip().splitlines()) == 1
        assert err.startswith(text)


def test_play_of_a_damaged_bag_plays_the_rest_and_fails(tmp_path) -> None:
    bag = tmp_path / 'bag'
    bag.mkdir()
    for f in SAMPLE.iterdir():
        (bag / f.name).write_bytes(f.read_bytes())
    file = next(bag.glob('*.mcap'))
    data = bytearray(file.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)  # inside a compressed chunk
    file.write_bytes(bytes(data))
    proc = play_cli(str(bag), '--rate', '20', '--topics', JS)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    errors = [line for line in err.splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and 'Traceback' not in err
    assert 'chunk skipped' in errors[0] and 'messages lost' in errors[0]
    played = int(out.split('played ')[1].split()[0])
    with BagReader(SAMPLE) as whole:
        assert 0.5 * whole.topics[JS].message_count < played < whole.topics[JS].message_count
    assert f'played the readable part ({played} messages)' in errors[0]
