"""The shipped sample bags: read whole by an independent reader, replayed within rounding.

Recorded on another machine, so not bit for bit: within test/replay_bound.py's bound.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest
from replay_bound import replay_tolerance
from rosbags.highlevel import AnyReader

from fdtsmc_ros.bag.replay import load_params, make_config

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
# The params each sample was recorded with (bags store topics, not parameters; config/ moves
# on as the defaults are retuned, so a copy is kept beside the bags).
SAMPLES = {
    name: ROOT / 'bags' / 'params' / f'{name}.yaml'
    for name in ('cartpole_sim', 'hil_rig', 'swing_up_sim')
}


@pytest.mark.parametrize('name', sorted(SAMPLES))
def test_sample_bag_is_whole_and_replays_within_rounding(name: str, tmp_path: Path) -> None:
    bag = ROOT / 'bags' / name
    assert sum(f.stat().st_size for f in bag.glob('*.mcap')) < 2 << 20  # small in the repo
    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts['/joint_states'] > 1000
    assert counts['/fdtsmc_controller/status'] > 500
    res = subprocess.run(
        [
            sys.executable,
            '-m',
            'fdtsmc_ros.cli.main',
            'bag',
            'replay-controller',
            str(bag),
            '--params',
            str(SAMPLES[name]),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,  # a replay that is not bit-identical writes its plot and CSV here
    )
    assert res.returncode == 0, res.stderr
    report = dict(
        (k.strip(), v.strip()) for k, _, v in (ln.partition(':') for ln in res.stdout.splitlines())
    )
    compared = int(report['compared'].split()[0])
    max_du = float(report['max |du|'].removesuffix(' N'))
    assert compared > 500 and 'missing samples' not in report and 'core faults' not in report
    u_max = make_config(load_params(SAMPLES[name])).gains.u_max
    assert max_du <= replay_tolerance(compared, u_max), res.stdout
