"""A fresh recording from the documented sample command replays bit for bit.

This runs ``python -m fdtsmc_ros.bag.samples`` (sim, controller and recorder as processes),
so the bit-exact claim is checked on a new run, not only on the checked-in bag.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bag.replay import load_params, make_config, replay

ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'config' / 'cartpole_sim.yaml'


def test_fresh_sample_recording_reads_back_and_replays_bit_exact(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    result = subprocess.run([sys.executable, '-m', 'fdtsmc_ros.bag.samples', '--out',
                             str(tmp_path), '--seconds', '1.5'], capture_output=True,
                            text=True, env=env, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    bag = tmp_path / 'cartpole_sim'
    assert sum(f.stat().st_size for f in bag.iterdir()) < 1_000_000

    with BagReader(bag) as ours:
        counts = {n: t.message_count for n, t in ours.topics.items()}
        assert not ours.problems
    theirs: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            theirs[conn.topic] = theirs.get(conn.topic, 0) + 1
    assert theirs == counts
    assert len(list(read_ros2_messages(str(next(bag.glob('*.mcap')))))) == sum(counts.values())

    values = load_params(PARAMS)
    same = replay(bag, make_config(values))
    assert same.identical, same.report()
    assert same.engaged.sum() > 200 and same.missing_samples == 0
    values['k1'] = 3.0
    changed = replay(bag, make_config(values))
    assert changed.compared == same.compared
    assert changed.mismatches > 100 and changed.max_abs_diff > 0.1
