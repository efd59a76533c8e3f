"""The bag writer, checked with readers that are not ours: rosbags and mcap/mcap_ros2.

Messages are real CDR from the rclpy message classes (serialize_message needs no context).
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import textwrap

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2.errors import ReaderError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
import yaml

from fdtsmc_ros.bag.errors import (
    BagExistsError,
    BagPathError,
    BagWriteError,
    DiskFullError,
)
from fdtsmc_ros.bag.msgdef import full_definition, type_hash
from fdtsmc_ros.bag.recover import recover
from fdtsmc_ros.bag.writer import BagWriter, qos_profile, qos_profiles_yaml

pytestmark = pytest.mark.ros

T0 = 1_700_000_000_000_000_000
JS = '/joint_states'
EFFORT = '/effort_controller/commands'
DIAG = '/diagnostics'
RELIABLE = qos_profiles_yaml([qos_profile(reliability='reliable', depth=10)])
BEST_EFFORT = qos_profiles_yaml([qos_profile(reliability='best_effort', depth=5)])


def joint_state(i: int) -> bytes:
    msg = JointState()
    msg.header.stamp.sec = 1_700_000_000 + i // 1000
    msg.header.stamp.nanosec = (i % 1000) * 1_000_000
    msg.name = ['slider_to_cart', 'cart_to_pole']
    msg.position = [0.001 * i, 0.0126 * (i % 7)]
    msg.velocity = [0.5, -0.25]
    msg.effort = [0.0, -0.1 * (i % 3)]  # an empty trailing array: rosbags rejects 4 pad bytes
    return serialize_message(msg)


def killed_writer(
    bag: Path, n: int, chunk_size: int | None = None, step_ns: int = 1_000_000, flush: bool = False
) -> int:
    """A child writes ``n`` joint states (``step_ns`` apart) to ``bag`` and dies unclosed.

    ``os._exit(1)`` with no close(), as if killed; ``flush`` first forces the open chunk out.
    ``chunk_size`` None: the writer's default chunks. Returns the messages it still held.
    """
    chunks = '' if chunk_size is None else f', chunk_size={chunk_size}'
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_bag_writer import joint_state, JS, BEST_EFFORT, T0
        from fdtsmc_ros.bag.writer import BagWriter
        bag = BagWriter({str(bag)!r}{chunks})
        bag.add_topic(JS, 'sensor_msgs/msg/JointState', BEST_EFFORT)
        for i in range({n}):
            bag.write(JS, joint_state(i), T0 + i * {step_ns})
        if {flush}:
            bag.flush()
        print(bag.pending_messages, flush=True)
        os._exit(1)
        """)
    out = subprocess.run(
        [sys.executable, '-c', script], capture_output=True, text=True, check=False, timeout=60
    )
    assert out.returncode == 1, out.stderr
    return int(out.stdout.strip())


def effort(i: int) -> bytes:
    return serialize_message(Float64MultiArray(data=[0.1 * i]))


def diagnostics(i: int) -> bytes:
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN,
        name='fdtsmc',
        message=f'tick {i}',
        values=[KeyValue(key='i', value=str(i))],
    )
    return serialize_message(DiagnosticArray(status=[status]))


def write_demo_bag(path: Path, n: int = 1000, **options: object) -> Path:
    """1 kHz joint states and efforts, 10 Hz diagnostics, n ms long."""
    with BagWriter(path, **options) as bag:
        bag.add_topic(JS, 'sensor_msgs/msg/JointState', BEST_EFFORT)
        bag.add_topic(EFFORT, 'std_msgs/msg/Float64MultiArray', RELIABLE)
        bag.add_topic(DIAG, 'diagnostic_msgs/msg/DiagnosticArray', RELIABLE)
        for i in range(n):
            t = T0 + i * 1_000_000
            bag.write(JS, joint_state(i), t)
            bag.write(EFFORT, effort(i), t + 200_000, publish_time_ns=t + 100_000)
            if i % 100 == 0:
                bag.write(DIAG, diagnostics(i), t + 300_000)
    return path


def test_schema_text_has_dependencies_in_rosbag2_layout() -> None:
    text = full_definition('diagnostic_msgs/msg/DiagnosticArray')
    sections = text.split('\n' + '=' * 80 + '\n')
    assert (
        sections[0]
        .rstrip()
        .endswith('DiagnosticStatus[] status # an array of components being reported on')
    )
    names = [s.splitlines()[0] for s in sections[1:]]
    assert names == [
        'MSG: diagnostic_msgs/DiagnosticStatus',
        'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header',
        'MSG: builtin_interfaces/Time',
    ]
    # rosbags parses the text into the four dependent types.
    types = get_types_from_msg(text, 'diagnostic_msgs/msg/DiagnosticArray')
    assert set(types) == {
        'diagnostic_msgs/msg/DiagnosticArray',
        'diagnostic_msgs/msg/DiagnosticStatus',
        'diagnostic_msgs/msg/KeyValue',
        'std_msgs/msg/Header',
        'builtin_interfaces/msg/Time',
    }
    assert type_hash('sensor_msgs/JointState') == (
        'RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e'
    )


def test_rosbags_reads_counts_qos_hashes_and_values(tmp_path: Path) -> None:
    bag = write_demo_bag(tmp_path / 'run', 1000)
    store = get_typestore(Stores.EMPTY)
    with RosbagsReader(bag) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgcount for t, c in conns.items()} == {JS: 1000, EFFORT: 1000, DIAG: 10}
        assert conns[JS].msgtype == 'sensor_msgs/msg/JointState'
        assert conns[JS].digest == type_hash('sensor_msgs/msg/JointState')
        assert conns[JS].ext.offered_qos_profiles[0].reliability.name == 'BEST_EFFORT'
        assert conns[JS].ext.offered_qos_profiles[0].depth == 5
        assert conns[EFFORT].ext.offered_qos_profiles[0].reliability.name == 'RELIABLE'
        assert reader.message_count == 2010
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        seen = {JS: 0, EFFORT: 0, DIAG: 0}
        last = 0
        for conn, stamp, raw in reader.messages():
            assert stamp >= last
            last = stamp
            msg = store.deserialize_cdr(raw, conn.msgtype)
            i = seen[conn.topic] * (100 if conn.topic == DIAG else 1)
            if conn.topic == JS:
                assert stamp == T0 + i * 1_000_000
                assert list(msg.name) == ['slider_to_cart', 'cart_to_pole']
                assert msg.position.tolist() == [0.001 * i, 0.0126 * (i % 7)]
                assert msg.header.stamp.nanosec == (i % 1000) * 1_000_000
            elif conn.topic == EFFORT:
                assert stamp == T0 + i * 1_000_000 + 200_000
                assert msg.data.tolist() == [0.1 * i]
            else:
                assert msg.status[0].message == f'tick {i}'
                assert msg.status[0].values[0].value == str(i)
                assert msg.status[0].level == 1
            seen[conn.topic] += 1
        assert seen == {JS: 1000, EFFORT: 1000, DIAG: 10}


def test_mcap_ros2_reads_profile_schemas_channels_and_times(tmp_path: Path) -> None:
    bag = write_demo_bag(tmp_path / 'run', 500)
    file = bag / 'run_0.mcap'
    with open(file, 'rb') as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        assert header.profile == 'ros2'
        assert header.library.startswith('fdtsmc_ros')
        summary = reader.get_summary()
        assert summary.statistics.message_count == 1005
        assert summary.statistics.channel_message_counts == {1: 500, 2: 500, 3: 5}
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            'sensor_msgs/msg/JointState': 'ros2msg',
            'std_msgs/msg/Float64MultiArray': 'ros2msg',
            'diagnostic_msgs/msg/DiagnosticArray': 'ros2msg',
        }
        channel = next(c for c in summary.channels.values() if c.topic == JS)
        assert channel.message_encoding == 'cdr'
        assert (
            yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['reliability']
            == 'best_effort'
        )
        assert channel.metadata['topic_type_hash'] == type_hash('sensor_msgs/msg/JointState')
        assert summary.chunk_indexes and all(c.compression == 'zstd' for c in summary.chunk_indexes)
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
    efforts = [m for m in read_ros2_messages(str(file), topics=[EFFORT])]
    assert len(efforts) == 500
    assert efforts[7].ros_msg.data == [pytest.approx(0.7)]
    assert efforts[7].log_time_ns == T0 + 7_000_000 + 200_000
    assert efforts[7].publish_time_ns == T0 + 7_000_000 + 100_000
    assert efforts[7].schema.name == 'std_msgs/msg/Float64MultiArray'
    states = list(read_ros2_messages(str(file), topics=[JS]))
    assert [m.ros_msg.position[0] for m in states[:3]] == [0.0, 0.001, 0.002]


def test_metadata_yaml_has_rosbag2_jazzy_fields(tmp_path: Path) -> None:
    bag = write_demo_bag(tmp_path / 'run', 200, custom_data={'law': 'FDTSMC12'})
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run_0.mcap']
    assert info['message_count'] == 402
    assert info['starting_time'] == {'nanoseconds_since_epoch': T0}
    assert info['duration'] == {'nanoseconds': 199 * 1_000_000 + 200_000}
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['ros_distro'] == 'jazzy'
    assert info['custom_data'] == {'law': 'FDTSMC12'}
    assert info['files'] == [
        {
            'path': 'run_0.mcap',
            'starting_time': {'nanoseconds_since_epoch': T0},
            'duration': {'nanoseconds': 199_200_000},
            'message_count': 402,
        }
    ]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {n: t['message_count'] for n, t in topics.items()} == {JS: 200, EFFORT: 200, DIAG: 2}
    meta = topics[EFFORT]['topic_metadata']
    assert meta['type'] == 'std_msgs/msg/Float64MultiArray'
    assert meta['serialization_format'] == 'cdr'
    assert meta['type_description_hash'].startswith('RIHS01_')
    qos = meta['offered_qos_profiles']
    assert qos == [
        {
            'history': 'keep_last',
            'depth': 10,
            'reliability': 'reliable',
            'durability': 'volatile',
            'deadline': {'sec': 9223372036, 'nsec': 854775807},
            'lifespan': {'sec': 9223372036, 'nsec': 854775807},
            'liveliness': 'automatic',
            'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
            'avoid_ros_namespace_conventions': False,
        }
    ]


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_chunk_compressions_read_back(tmp_path: Path, compression: str) -> None:
    bag = write_demo_bag(tmp_path / 'run', 300, compression=compression)
    msgs = list(read_ros2_messages(str(bag / 'run_0.mcap')))
    assert len(msgs) == 603
    with RosbagsReader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == 603
    with open(bag / 'run_0.mcap', 'rb') as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    assert {c.compression for c in chunks} == {'' if compression == 'none' else compression}


def test_split_by_size_gives_several_complete_files(tmp_path: Path) -> None:
    bag = write_demo_bag(tmp_path / 'run', 5000, max_file_size=64 * 1024)
    files = sorted(bag.glob('*.mcap'), key=lambda p: int(p.stem.split('_')[-1]))
    assert len(files) >= 3
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f.name for f in files]
    total = 0
    for entry, file in zip(info['files'], files):
        with open(file, 'rb') as handle:
            summary = make_reader(handle).get_summary()
        assert summary is not None
        assert summary.statistics.message_count == entry['message_count'] > 0
        assert len(summary.channels) == 3  # every file declares every topic
        total += summary.statistics.message_count
        assert file.stat().st_size < 2 * 64 * 1024
    assert total == info['message_count'] == 10050
    with RosbagsReader(bag) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert len(stamps) == 10050


def test_split_by_duration(tmp_path: Path) -> None:
    bag = write_demo_bag(tmp_path / 'run', 3500, max_file_duration_ns=1_000_000_000)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(info['files']) == 4
    assert [f['message_count'] for f in info['files']] == [2010, 2010, 2010, 1005]
    assert all(f['duration']['nanoseconds'] < 1_000_000_000 for f in info['files'])
    assert sum(len(list(read_ros2_messages(str(bag / f['path'])))) for f in info['files']) == 7035


def _complete_chunk_messages(file: Path, cut: int) -> int:
    """Messages in the chunks that end before byte ``cut``, per the intact file's index."""
    with open(file, 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        keep = [c for c in summary.chunk_indexes if c.chunk_start_offset + c.chunk_length <= cut]
    data = file.read_bytes()
    total = 0
    for chunk in keep:
        # Count the chunk's messages through its message index records (16 bytes each).
        for offset in chunk.message_index_offsets.values():
            length = int.from_bytes(data[offset + 1 : offset + 9], 'little')
            entries = int.from_bytes(data[offset + 11 : offset + 15], 'little')
            assert length == 2 + 4 + entries
            total += entries // 16
    return total


def test_truncated_file_recovers_every_complete_chunk(tmp_path: Path) -> None:
    bag = write_demo_bag(tmp_path / 'run', 6000, chunk_size=32 * 1024)
    file = bag / 'run_0.mcap'
    data = file.read_bytes()
    cut = len(data) // 2
    expected = _complete_chunk_messages(file, cut)
    assert 0 < expected < 12060
    file.write_bytes(data[:cut])
    # an unfinished file is not readable as is
    with pytest.raises(ReaderError, match='magic'), RosbagsReader(bag) as reader:
        sum(1 for _ in reader.messages())
    report = recover(bag)
    assert report.files[0].messages_kept == expected
    assert not report.files[0].intact
    assert report.files[0].bytes_dropped > 0
    assert len(list(read_ros2_messages(str(file)))) == expected
    with RosbagsReader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == expected
        assert reader.message_count == expected
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == expected
    assert (bag / 'run_0.mcap.truncated').stat().st_size == cut
    # A second recovery finds the file intact and changes nothing.
    again = recover(bag)
    assert again.files[0].intact and again.files[0].messages_kept == expected


def test_killed_writer_leaves_closed_chunks_readable(tmp_path: Path) -> None:
    bag = tmp_path / 'crash'
    closed = 2500 - killed_writer(bag, 2500, chunk_size=16 * 1024)
    assert 0 < closed < 2500
    report = recover(bag)
    assert report.messages_kept == closed
    assert len(list(read_ros2_messages(str(bag / 'crash_0.mcap')))) == closed


def test_non_empty_directory_is_refused(tmp_path: Path) -> None:
    (tmp_path / 'old').mkdir()
    (tmp_path / 'old' / 'keep.txt').write_text('x')
    with pytest.raises(BagExistsError, match='not empty'):
        BagWriter(tmp_path / 'old')
    assert (tmp_path / 'old' / 'keep.txt').read_text() == 'x'
    BagWriter(tmp_path / 'empty_ok').close()
    (tmp_path / 'fresh').mkdir()
    with BagWriter(tmp_path / 'fresh') as bag:  # an empty directory is fine
        bag.add_topic(JS, 'sensor_msgs/msg/JointState')
    assert (tmp_path / 'fresh' / 'fresh_0.mcap').is_file()


def test_unwritable_paths_are_clear_errors(tmp_path: Path) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    with pytest.raises(BagPathError, match=str(blocker)):
        BagWriter(blocker / 'bag')
    with pytest.raises(BagPathError, match='not a directory'):
        BagWriter(blocker)
    with pytest.raises(BagPathError):
        BagWriter('/proc/fdtsmc_no_such_dir/bag')


def test_disk_full_is_a_clear_error_and_file_stays_recoverable(tmp_path: Path) -> None:
    bag_path = tmp_path / 'full'
    bag = BagWriter(bag_path, chunk_size=8 * 1024)
    bag.add_topic(JS, 'sensor_msgs/msg/JointState')
    for i in range(200):
        bag.write(JS, joint_state(i), T0 + i * 1_000_000)
    bag.flush()
    # From now on every write hits a device that reports ENOSPC.
    bag._file._sink.raw = open('/dev/full', 'wb', buffering=0)  # noqa: SIM115
    with pytest.raises(DiskFullError, match='disk full'):
        for i in range(200, 5000):
            bag.write(JS, joint_state(i), T0 + i * 1_000_000)
    with pytest.raises(DiskFullError):
        bag.write(JS, joint_state(0), T0)
    bag.close()  # no second traceback
    report = recover(bag_path)
    assert report.messages_kept == 200


def test_misuse_errors(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'b') as bag:
        bag.add_topic(JS, 'sensor_msgs/JointState')
        bag.add_topic(JS, 'sensor_msgs/msg/JointState')  # same again: fine
        with pytest.raises(BagWriteError, match='already recorded'):
            bag.add_topic(JS, 'std_msgs/msg/Float64MultiArray')
        with pytest.raises(BagWriteError, match='add_topic'):
            bag.write('/nope', b'', T0)
        with pytest.raises(BagWriteError, match='YAML list'):
            bag.add_topic('/x', 'std_msgs/msg/Float64MultiArray', 'just a string')
        with pytest.raises(LookupError, match='no_such_msgs'):
            bag.add_topic('/y', 'no_such_msgs/msg/Thing')
    with pytest.raises(BagWriteError, match='closed'):
        bag.write(JS, b'', T0)


def test_bag_package_does_not_import_rclpy() -> None:
    code = (
        'import sys, fdtsmc_ros.bag as b; b.BagWriter; sys.exit(1 if "rclpy" in sys.modules else 0)'
    )
    assert subprocess.run([sys.executable, '-c', code], check=False, timeout=120).returncode == 0
