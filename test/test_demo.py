"""``fdtsmc demo`` end to end, as a user runs it: three node processes, a bag, a plot."""
from __future__ import annotations

import math
from pathlib import Path
import subprocess
import sys

from rosbags.highlevel import AnyReader


def test_demo_runs_balances_and_leaves_bag_and_plot(tmp_path: Path):
    bag = tmp_path / 'bag'
    res = subprocess.run([sys.executable, '-m', 'fdtsmc_ros.cli', 'demo', '--duration', '8',
                          '--bag', str(bag)], capture_output=True, text=True, timeout=120)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert 'summary' in out and 'peak |u|' in out
    assert (tmp_path / 'demo.png').stat().st_size > 20000
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        sensed = [reader.deserialize(raw, c.msgtype).position[1]
                  for c, _, raw in reader.messages() if c.topic == '/joint_states']
        truth = [reader.deserialize(raw, c.msgtype).position[1]
                 for c, _, raw in reader.messages()
                 if c.topic == '/cartpole_sim/ground_truth']
    assert counts['/joint_states'] > 4000        # 1 kHz for 8 s, minus start-up
    assert counts['/effort_controller/commands'] > 2000
    assert counts['/fdtsmc_controller/status'] > 2000
    # The sensor stream starts at the paper's x0, one 500 count/rev quantum below it
    # (the sim holds x0 until the recorder listens) ...
    assert -0.5235987755982988 - 2 * math.pi / 500 < sensed[0] <= -0.5235987755982988
    # ... and the pole is up at the end.
    assert max(abs(a) for a in truth[-1000:]) < 0.1


def test_demo_help_and_bad_arguments():
    res = subprocess.run([sys.executable, '-m', 'fdtsmc_ros.cli', 'demo', '--help'],
                         capture_output=True, text=True)
    assert res.returncode == 0 and '--duration' in res.stdout
    res = subprocess.run([sys.executable, '-m', 'fdtsmc_ros.cli', 'demo', '--duration', '0'],
                         capture_output=True, text=True)
    assert res.returncode == 2 and 'duration must be > 0' in res.stderr
