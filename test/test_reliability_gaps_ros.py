"""Issue 21's smaller faults met as a rig meets them.

- ENOSPC from a real full filesystem (a small tmpfs in a mount namespace of the child's own,
  so nothing outside the test sees it): the count the recorder reports (the writer's, which
  recorder_node logs at close) is what a reader finds after ``fdtsmc bag recover``, and no
  ``.metadata.yaml.tmp`` is left beside the bag.

ros tier: it starts a process (unshare).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest
from rosproc import ROOT

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bag.recover import recover
from fdtsmc_ros.bag.writer import METADATA_TMP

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


def test_enospc_reported_count_is_what_is_readable_and_no_tmp_is_left(tmp_path: Path) -> None:
    mnt, out = tmp_path / 'mnt', tmp_path / 'copy'
    mnt.mkdir()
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
