"""Issue 21's smaller faults met as a rig meets them.

- ENOSPC from a real full filesystem (a small tmpfs in a mount namespace of the child's own,
  so nothing outside the test sees it): the count the recorder reports (the writer's, which
  recorder_node logs at close) is what a reader finds after ``fdtsmc bag recover``, and no
  ``.metadata.yaml.tmp`` is left beside the bag.
- The emulated ODrive as a process on a pty hub: when the hub is killed under it, it ends by
  itself, non-zero, saying the bus went away (the runner's logic on a clock of the test's own
  is in test_reliability_gaps.py).
- The controller node bound to its joints: a JointState with a position count that differs
  from its name count, taken from DDS as the loop takes it, is counted in
  ``ignored_length_mismatch`` (the diagnostics) and never acted on: the last good sample
  stays the node's sample.

ros tier: each starts processes (unshare; the hub and the emulator) or a ROS 2 context.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap
import time

import can
import pytest
from rosproc import ROOT

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bag.recover import recover
from fdtsmc_ros.bag.writer import METADATA_TMP
from fdtsmc_ros.can.buses import open_bus
from fdtsmc_ros.emulator.emulator import process_command
from fdtsmc_ros.emulator.emulator_config import EmulatorConfig
from fdtsmc_ros.runs.procs import start_pty_hub

pytestmark = pytest.mark.ros

TMPFS_KB = 256  # room for a few hundred 1 KB messages, then ENOSPC

# Runs inside the new mount namespace with the tmpfs mounted at argv[1]; copies the bag out
# to argv[2] before it exits (the tmpfs goes with the namespace) and prints what it saw.
DISK_FULL_CHILD = textwrap.dedent(
    """
    import json, os, shutil, sys
    from fdtsmc_ros.bag.errors import BagError
    from fdtsmc_ros.bag.writer import BagWriter

    mnt, out = sys.argv[1], sys.argv[2]
    bag = os.path.join(mnt, 'bag')
    # 10 ms chunks of 1 ms messages: the chunk open at the error holds several messages
    writer = BagWriter(bag, compression='none', chunk_duration_ns=10_000_000)
    writer.add_topic('/x', 'std_msgs/msg/Float64MultiArray')
    payload = b'\\x00\\x01\\x00\\x00' + bytes(range(256)) * 4
    accepted, error = 0, None
    try:
        for i in range(100_000):
            writer.write('/x', payload, 1_000_000 * (i + 1))
            accepted += 1
    except BagError as exc:
        error = [type(exc).__name__, str(exc)]
    writer.close()
    report = {
        'accepted': accepted,
        'error': error,
        'reported': writer.topics['/x'].message_count,
        'files_count': writer.message_count,
        'lost': writer.lost,
        'listing': sorted(os.listdir(bag)),
    }
    shutil.copytree(bag, out)
    print(json.dumps(report))
    """
)


def _in_mount_namespace(script: str, mnt: Path, out: Path) -> subprocess.CompletedProcess[str]:
    """``script`` in a child with a TMPFS_KB tmpfs at ``mnt``, seen by that child only."""
    flags = '-m' if os.getuid() == 0 else '-rm'
    shell = f'mount -t tmpfs -o size={TMPFS_KB}k fdtsmc_full "$1" && exec "$2" -c "$3" "$1" "$4"'
    return subprocess.run(
        ['unshare', flags, 'sh', '-c', shell, 'sh', str(mnt), sys.executable, script, str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=False,
    )


def _can_mount_tmpfs(mnt: Path) -> str | None:
    """None if a private tmpfs can be mounted here; else why not.

    No mount namespace for this user: Ubuntu's restricted user namespaces, a container's
    seccomp profile.
    """
    flags = '-m' if os.getuid() == 0 else '-rm'
    probe = subprocess.run(
        [
            'unshare',
            flags,
            'sh',
            '-c',
            f'mount -t tmpfs -o size={TMPFS_KB}k probe "$1"',
            'sh',
            str(mnt),
        ],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    return None if probe.returncode == 0 else probe.stderr.strip() or f'exit {probe.returncode}'


def test_enospc_reported_count_is_what_is_readable_and_no_tmp_is_left(tmp_path: Path) -> None:
    mnt, out = tmp_path / 'mnt', tmp_path / 'copy'
    mnt.mkdir()
    why = _can_mount_tmpfs(mnt)
    if why is not None:
        pytest.skip(f'no private tmpfs here (a full disk cannot be made): {why}')
    done = _in_mount_namespace(DISK_FULL_CHILD, mnt, out)
    assert done.returncode == 0, f'child failed ({done.returncode}): {done.stderr[-2000:]}'
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    name, text = seen['error']
    assert name == 'DiskFullError' and 'disk full' in text
    assert 'fdtsmc bag recover' in text
    # the disk, not the loop, ended it: at least a hundred messages went in first
    assert seen['accepted'] >= 100
    reported = seen['reported']
    assert seen['files_count'] == reported  # metadata's per-file and per-topic counts agree
    assert reported + seen['lost'] == seen['accepted'] and 0 < reported < seen['accepted']
    assert not [n for n in seen['listing'] if n.endswith('.tmp')], seen['listing']
    assert METADATA_TMP not in os.listdir(out)
    recover(out)
    with BagReader(out) as r:
        readable = sum(1 for _ in r.messages())
    assert readable == reported


def test_emulator_process_ends_saying_why_when_its_hub_is_killed(tmp_path: Path) -> None:
    hub, paths = start_pty_hub(tmp_path, 2, cwd=ROOT, preexec=None)
    emu = subprocess.Popen(
        process_command(paths[0], interface='slcan-fast'),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    port = None
    try:
        assert emu.stdout is not None
        assert 'emulated ODrive on' in emu.stdout.readline()
        port = open_bus('slcan-fast', paths[1])
        # alive on the bus first: its heartbeats (every 0.1 s) reach the other port
        end = time.monotonic() + 10.0
        while (msg := port.recv(0.5)) is None and time.monotonic() < end:
            pass
        assert msg is not None, 'no frame from the emulator'
        assert emu.poll() is None
        hub.proc.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        try:
            out, err = emu.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            pytest.fail('the emulator kept running 10 s after its hub was killed')
        took = time.monotonic() - killed
    finally:
        if port is not None:
            try:
                port.shutdown()
            except can.CanError:
                pass
        if emu.poll() is None:
            emu.kill()
            emu.wait()
        hub.stop()
    assert emu.returncode == 1, err
    assert 'fdtsmc emulator: the bus went away: bus failed for' in err
    assert 'Traceback' not in err
    # the runner's limit, plus a loaded host's start-up of the exit path
    assert EmulatorConfig().bus_lost_after_s <= took < EmulatorConfig().bus_lost_after_s + 3.0


def _wait(predicate, timeout: float, what: str, each=None) -> None:  # noqa: ANN001
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        if each is not None:
            each()
        time.sleep(0.02)


def test_length_mismatch_is_counted_and_the_last_good_sample_kept() -> None:
    rclpy = pytest.importorskip('rclpy')
    from sensor_msgs.msg import JointState

    from fdtsmc_ros.model.joints import PUBLISHED_JOINTS
    from fdtsmc_ros.nodes.common import sensor_qos
    from fdtsmc_ros.nodes.controller_node import IGNORED_KINDS, ControllerNode

    cart_pole = list(PUBLISHED_JOINTS['cartpole'])  # (cart, pole)
    # rclpy timer: nothing ticks unless spun, so the test takes the samples as a tick does
    rclpy.init(args=['--ros-args', '-p', 'timer:=rclpy'])
    node = probe = None
    try:
        node = ControllerNode()
        probe = rclpy.create_node(f'test_gaps_probe_{os.getpid()}')
        pub = probe.create_publisher(JointState, '/joint_states', sensor_qos())
        stamp = [0]

        def send(positions: list[float]) -> None:
            stamp[0] += 1
            msg = JointState(name=cart_pole, position=positions)
            msg.header.stamp.sec = stamp[0]
            pub.publish(msg)

        def take() -> None:
            node._take_samples()

        # a good sample first: cart 0.05 m, pole 3.0 rad
        _wait(
            lambda: node._sample is not None,
            10.0,
            'the good sample',
            lambda: (send([0.05, 3.0]), take()),
        )
        good = node._sample
        assert (good[2], good[3]) == (3.0, 0.05)  # (x1 pole, x3 cart): the names were read
        node._new_sample = False
        # then fewer positions than names, and more
        for bad in ([0.2], [0.3, 1.0, 7.0]):
            before = node.ignored['length_mismatch']
            _wait(
                lambda before=before: node.ignored['length_mismatch'] > before,
                10.0,
                f'the {len(bad)}-position sample to be counted',
                lambda bad=bad: (send(bad), take()),
            )
        assert node._sample is good and not node._new_sample  # never acted on
        assert all(node.ignored[k] == 0 for k in IGNORED_KINDS if k != 'length_mismatch')
        # the diagnostics say so
        sent: list = []
        node.diag_pub = type('Capture', (), {'publish': staticmethod(sent.append)})()
        node._publish_diagnostics()
        values = {kv.key: kv.value for kv in sent[0].status[0].values}
        assert int(values['ignored_length_mismatch']) == node.ignored['length_mismatch'] >= 2
        assert values['ignored_foreign'] == '0'
    finally:
        for n in (probe, node):
            if n is not None:
                n.destroy_node()
        rclpy.shutdown()
