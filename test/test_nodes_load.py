"""The rig loop under foreign traffic and a parameter storm, as real processes (issue 21).

The shipped sim and controller (the rig case: config/rig.yaml's controller, sample mode at
200 Hz, on the realistic sim plant) run quiet, then beside a foreign JointState flood
(``nodes.load_sources flood``: another robot's joints, unthrottled; the nodes real-time
from exec where the host permits it, as ``fdtsmc demo`` starts them), then beside a storm of
200 set_parameters calls a second. In each phase: ticks a second within 2 % of 200 (over the
ticks that neither a logged ~330 ms publish block nor, with the loop real-time, a measured
host stall overlaps: at most 1.5 s a phase set aside, two blocks), tick
to publish p99 at most 1.5 times the quiet phase's, the pole engaged throughout; the
flood is counted in the diagnostics (``ignored_foreign``), the storm's changes applied.
"""

from __future__ import annotations

from pathlib import Path
import re
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rosproc import CONTROLLER, SIM, collect_status, nodes, spin_for, spin_until

from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.nodes.common import reliable_qos
from fdtsmc_ros.runs.demo_cases import rig_case
from fdtsmc_ros.runs.procs import raise_priority, start

pytestmark = pytest.mark.ros

PHASE_S = 8.0
RATE_HZ = 200.0
# A tick's interval is taken from its publish stamp and period; the probe wakes every 2 ms
MARGIN_S = 0.005
# What a phase may set aside (figures()): 1.5 s (a CI VM pause reached 815 ms, the publish
# block is ~330 ms), of which at most two publish blocks; more, and it measured too little
BLOCKS_MAX = 2
SET_ASIDE_S_MAX = 1.5
# The publish block's signature: the health check's 333 ms less what it had already slept
BLOCK_MIN_MS = 250.0
SLOW_PUBLISH_LINE = re.compile(r'\[WARN\] \[(\d+\.\d+)\] \[[^]]*\]: publish calls took (\d+) ms')


class Watch:
    """The controller's status rows and its last diagnostics, as received here."""

    def __init__(self, node) -> None:
        self.rows = collect_status(node, 1000)
        self.diag: dict[str, str] = {}
        self.diag_stamp = -1.0
        self.wall_minus_mono: list[float] = []  # per phase, taken as it starts
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, reliable_qos())

    def _diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name.startswith('fdtsmc_controller'):
                self.diag = {kv.key: kv.value for kv in s.values}
                self.diag_stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def diag_after(self, node, t: float) -> dict[str, str]:
        """The first diagnostics stamped after wall time ``t`` (a queued older one is not)."""
        self.diag, self.diag_stamp = {}, -1.0
        assert spin_until(node, lambda: self.diag_stamp > t, 5.0), 'no diagnostics after t'
        return dict(self.diag)

    def phase(self, node, seconds: float) -> np.ndarray:
        """The status rows of the next ``seconds``."""
        self.wall_minus_mono.append(time.time() - time.monotonic())
        first = len(self.rows)
        spin_for(node, seconds)
        rows = np.array(self.rows[first:])
        assert len(rows) > 0.8 * RATE_HZ * seconds, f'{len(rows)} status rows in {seconds} s'
        return rows


def slow_publishes(log: str, at_least_ms: float = 0.0) -> list[tuple[float, float]]:
    """(start, end) wall-clock s of each tick's publish calls the controller logged as slow."""
    return [
        (float(t) - float(ms) / 1e3, float(t))
        for t, ms in SLOW_PUBLISH_LINE.findall(log)
        if float(ms) >= at_least_ms
    ]


def figures(
    rows: np.ndarray, blocks: list[tuple[float, float]], stalls: list[tuple[float, float]]
) -> dict[str, float]:
    """A phase's figures; the tick rate over the ticks no ``blocks`` or ``stalls`` overlap.

    Both are wall-clock intervals. ``blocks``: the ticks whose publish calls the controller
    logged as blocked for the known ~330 ms (a Fast DDS write, in the quiet phase as under
    load: docs/design/reliability.md). ``stalls``: the host stalls the probe beside the
    tests measured (a VM pause stops the sim, the controller and the load alike: a 476 ms
    one took 9 ticks/s off an 8 s phase in CI). The time set aside and the blocks are
    figures of their own, bounded by the test.
    """
    period = rows[:, F['period_s']]
    end = rows[:, F['stamp']]  # each tick's publish instant (wall clock)
    start = end - period
    aside = np.zeros(len(rows), dtype=bool)
    for a, b in blocks + stalls:
        aside |= (start < b + MARGIN_S) & (end + MARGIN_S > a)
    kept = (period > 0) & ~aside
    t0, t1 = float(np.min(end - period)), float(np.max(end))
    return {
        'ticks_per_s': 1.0 / float(np.mean(period[kept])),
        'set_aside_s': float(np.sum(period[aside])),
        'blocks': sum(1 for a, b in blocks if a < t1 and b > t0),
        'longest_period_ms': float(np.max(period) * 1e3),
        'publish_p99_us': float(np.percentile(rows[:, F['compute_s']], 99) * 1e6),
        'engaged': float(np.mean(rows[:, F['engaged']])),
    }


def load(kind: str, seconds: float, out: Path, *extra: str):
    cmd = [sys.executable, '-m', 'fdtsmc_ros.nodes.load_sources', kind, str(seconds), *extra]
    return start(kind, cmd, out)


def test_flood_and_storm_move_neither_the_tick_rate_nor_the_publish_time(
    ros_node, tmp_path, host_stalls
):
    case = rig_case('realistic', tmp_path)
    base = ['--params-file', str(case.params)]
    watch = Watch(ros_node)
    # As fdtsmc demo starts them: real-time from exec where permitted (the DDS threads too)
    with nodes(
        (SIM, [*base, '-p', 'wait_for_subscribers:=1']),
        (CONTROLLER, [*base, '-p', 'realtime:=true']),
        preexec=raise_priority,
    ) as procs:
        assert spin_until(
            ros_node, lambda: len(watch.rows) > 400 and watch.rows[-1][F['engaged']] == 1.0, 30
        ), procs[1].output()[-3000:]
        quiet = watch.phase(ros_node, PHASE_S)

        flood = load('flood', PHASE_S + 4.0, tmp_path)
        spin_for(ros_node, 2.0)  # the flood under way (a Python process starts slowly)
        flooded = watch.phase(ros_node, PHASE_S)
        assert flood.proc.wait(30) == 0, flood.output()
        sent = int(flood.output().split('flood sent ')[1].split()[0])
        ignored = int(watch.diag_after(ros_node, time.time()).get('ignored_foreign', 0))

        storm = load('storm', PHASE_S + 4.0, tmp_path, '--rate', '200')
        spin_for(ros_node, 2.0)
        stormed = watch.phase(ros_node, PHASE_S)
        assert storm.proc.wait(30) == 0, storm.output()
        served_all = watch.diag_after(ros_node, time.time())
        counted_until = watch.diag_stamp
        served = {k: v for k, v in served_all.items() if k.startswith('parameter_')}
        assert all(p.alive() for p in procs), procs[1].output()[-3000:]
    ctl = procs[1].output()
    # Set aside only what is known not to be the load's doing: the ~330 ms publish block
    # (logged by the controller), and host stalls only where the loop ran real-time, since
    # a stall the normal-priority probe measures can be the load's own contention otherwise.
    realtime = served_all.get('realtime', '').startswith('realtime granted')
    blocks = slow_publishes(ctl, BLOCK_MIN_MS)
    rows = {'quiet': quiet, 'flood': flooded, 'storm': stormed}
    measured = host_stalls(0.0, time.monotonic()) if realtime else []
    figs = {}
    for (name, r), offset in zip(rows.items(), watch.wall_minus_mono):
        stalls = [(x.start + offset, x.end + offset) for x in measured]
        figs[name] = figures(r, blocks, stalls)
    # the controller counts each slow tick it logs (some are rate-limited: at least as many)
    logged = [p for p in slow_publishes(ctl) if p[1] < counted_until]
    assert int(served_all.get('publish_slow', -1)) >= len(logged), (served_all, logged)
    for name, f in figs.items():
        assert f['blocks'] <= BLOCKS_MAX, (name, figs)
        assert f['set_aside_s'] <= SET_ASIDE_S_MAX, (name, figs)
        assert abs(f['ticks_per_s'] - RATE_HZ) <= 0.02 * RATE_HZ, (name, figs, served)
        assert f['engaged'] == 1.0, (name, figs, ctl[-3000:])
    for name in ('flood', 'storm'):
        assert figs[name]['publish_p99_us'] <= 1.5 * figs['quiet']['publish_p99_us'], figs
    # The flood reached the controller, was counted and never acted on: at least 5 foreign
    # messages a tick received over the phase (its joint states are best effort, so DDS drops
    # what a busy host's reader cannot take: a CI run received 22128 of 48942 sent, 9 a
    # tick), and never more counted than sent.
    assert sent > 5 * RATE_HZ * PHASE_S, sent
    assert 5 * RATE_HZ * PHASE_S < ignored <= sent, (ignored, sent, figs)
    # the storm's changes were applied (u_max back and forth)
    assert ctl.count('parameter u_max set to') > 100, ctl[-2000:]
    assert 'storm sent' in storm.output()
    print(figs, f'blocks {blocks}; flood sent {sent}, ignored {ignored};', storm.output(), served)
