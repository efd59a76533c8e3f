"""Damage is counted as read, a bad metadata.yaml falls back, a crash's loss is bounded.

Independent readers (mcap, rosbags) give the expected figures.
"""

from __future__ import annotations

from pathlib import Path
import shutil

from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
import pytest
from rosbags.highlevel import AnyReader
from test_bag_writer import BEST_EFFORT, JS, joint_state, killed_writer

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bag.recover import recover
from fdtsmc_ros.bag.writer import CHUNK_DURATION_NS, BagWriter
from fdtsmc_ros.cli.main import main

pytestmark = pytest.mark.pure

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / 'bags' / 'cartpole_sim'
T0 = 1_700_000_000_000_000_000


def bag_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(['bag', *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def damage_second_chunk(tmp_path: Path) -> tuple[Path, int, int]:
    """A copy of the sample bag with its second chunk's payload zeroed: (bag, total, in it)."""
    bag = tmp_path / 'bag'
    shutil.copytree(SAMPLE, bag)
    file = next(bag.glob('*.mcap'))
    with open(file, 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        total = summary.statistics.message_count
        chunk = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
        in_chunk = sum(
            1
            for _s, _c, m in reader.iter_messages(log_time_order=False)
            if chunk.message_start_time <= m.log_time <= chunk.message_end_time
        )
    data = bytearray(file.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 64] = bytes(64)
    file.write_bytes(bytes(data))
    return bag, total, in_chunk


def test_info_counts_what_was_read_from_a_damaged_bag(capsys, tmp_path) -> None:
    bag, total, in_chunk = damage_second_chunk(tmp_path)
    assert 0 < in_chunk < total
    code, out, err = bag_cli(capsys, 'info', bag)
    assert code == 1
    readable = total - in_chunk
    assert f'Messages:          {readable} readable (of {total} listed)' in out
    counts = {
        line.split('Topic: ')[1].split(' |')[0]: int(line.split('Count: ')[1].split()[0])
        for line in out.splitlines()
        if 'Topic: ' in line
    }
    assert sum(counts.values()) == readable
    assert err.count('\n') == 1 and f'readable part ({readable} messages)' in err
    assert f'{in_chunk} messages lost' in err
    # Without verification the summary's figures are printed, as ros2 bag info does.
    code, out, _err = bag_cli(capsys, 'info', bag, '--no-verify')
    assert code == 0 and f'Messages:          {total}\n' in out


def test_binary_metadata_yaml_falls_back_to_the_mcap_files(capsys, tmp_path) -> None:
    bag = tmp_path / 'bag'
    shutil.copytree(SAMPLE, bag)
    (bag / 'metadata.yaml').write_bytes(bytes(range(256)) * 4)
    with AnyReader([SAMPLE]) as reader:
        total = sum(1 for _ in reader.messages())
    with BagReader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == total
        assert len(reader.problems) == 1
        assert 'metadata.yaml unreadable (not UTF-8 text)' in str(reader.problems[0])
    code, out, err = bag_cli(capsys, 'info', bag)
    assert code == 1 and f'Messages:          {total}\n' in out
    assert len(err.strip().splitlines()) == 1 and 'not UTF-8' in err
    # Text garbage and YAML that is not rosbag2's: the same fallback, one line each.
    for text in ('{{{: [', 'just: a mapping', '- a\n- list\n'):
        (bag / 'metadata.yaml').write_text(text)
        code, _out, err = bag_cli(capsys, 'info', bag)
        assert code == 1 and len(err.strip().splitlines()) == 1 and 'metadata.yaml' in err
    # Recovery regenerates it from the files.
    assert recover(bag).metadata_written
    code, _out, err = bag_cli(capsys, 'info', bag)
    assert code == 0 and err == ''


def test_a_killed_writer_loses_less_than_one_chunk_duration(tmp_path) -> None:
    """1 kHz log times; the process dies at an arbitrary message without closing the bag.

    Every message older than the chunk duration at that moment is on disk: the open chunk
    never spans more. Recovery says what it could not keep.
    """
    bag = tmp_path / 'crash'
    n = 2345
    pending = killed_writer(bag, n)  # default chunks: 256 KiB or 0.1 s
    assert 0 < pending <= CHUNK_DURATION_NS // 1_000_000
    with BagReader(bag) as reader:
        assert reader.message_count == n - pending
        assert 'open chunk were never written (up to 0.1 s' in str(reader.problems[-1])
    report = recover(bag)
    assert report.messages_kept == n - pending
    assert 'dropped 0 bytes' in str(report)
    assert (
        "lost: the writer's open chunk, never written (up to 0.1 s of messages, after "
        f'log time {(T0 + (n - pending - 1) * 1_000_000) / 1e9:.3f})' in str(report)
    )
    times = [m.log_time_ns for m in read_ros2_messages(str(bag / 'crash_0.mcap'))]
    assert times == [T0 + i * 1_000_000 for i in range(n - pending)]
    assert (n - 1) - (n - pending - 1) <= 100  # ms of log time lost, at 1 kHz


def test_a_quiet_topic_is_written_by_the_stale_chunk_check(tmp_path) -> None:
    with BagWriter(tmp_path / 'quiet') as bag:
        bag.add_topic(JS, 'sensor_msgs/msg/JointState', BEST_EFFORT)
        for i in range(30):
            bag.write(JS, joint_state(i), T0 + i * 1_000_000)
        assert bag.pending_messages == 30
        assert not bag.close_stale_chunk(T0 + 50_000_000)
        assert bag.pending_messages == 30
        assert bag.close_stale_chunk(T0 + CHUNK_DURATION_NS)
        assert bag.pending_messages == 0
        size = bag.files[0].stat().st_size
        assert size > 30 * 50  # the chunk is on disk before close()


def test_recovery_of_an_unfinished_file_whose_first_chunk_is_damaged(tmp_path) -> None:
    """A lost first chunk takes the topic definitions with it; reader and recovery say so.

    The library's writer defines schemas and channels inside the first chunk, so the later
    messages cannot be given a topic.
    """
    bag = tmp_path / 'crash'
    assert killed_writer(bag, 600, chunk_size=8 * 1024, step_ns=100_000, flush=True) == 0
    file = bag / 'crash_0.mcap'
    with BagReader(bag) as reader:
        first = reader.scans[0].chunks[0]
        in_first = sum(first.counts.values())
        total = reader.message_count
    assert 0 < in_first < total == 600
    data = bytearray(file.read_bytes())
    data[first.offset + 200 : first.offset + 264] = bytes(64)
    file.write_bytes(bytes(data))
    with BagReader(bag) as reader:
        assert reader.message_count == 0
        lost = {p.message: p.messages_lost for p in reader.problems}
        assert (
            lost['messages on channels whose definition was in a damaged chunk are unreadable']
            == 600 - in_first
        )
    report = recover(bag)
    text = str(report)
    assert report.messages_kept == 0
    assert report.files[0].orphaned == 600 - in_first
    assert (
        f'{600 - in_first} messages dropped: their channel was defined in a damaged chunk' in text
        and 'and 1 damaged chunks' in text
    )
