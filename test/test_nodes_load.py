"""The rig loop under foreign traffic and a parameter storm, as real processes (issue 21).

The shipped sim and controller (the rig case: config/rig.yaml's controller, sample mode at
200 Hz, on the realistic sim plant) run quiet, then beside a foreign JointState flood
(``nodes.load_sources flood``: another robot's joints, unthrottled; the nodes real-time
from exec where the host permits it, as ``fdtsmc demo`` starts them), then beside a storm of
200 set_parameters calls a second. In each phase: ticks a second within 2 % of 200, tick
to publish p99 at most 1.5 times the quiet phase's, the pole engaged throughout; the
flood is counted in the diagnostics (``ignored_foreign``), the storm's changes applied.
"""

from __future__ import annotations

from pathlib import Path
import sys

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


class Watch:
    """The controller's status rows and its last diagnostics, as received here."""

    def __init__(self, node) -> None:
        self.rows = collect_status(node, 1000)
        self.diag: dict[str, str] = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, reliable_qos())

    def _diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name.startswith('fdtsmc_controller'):
                self.diag = {kv.key: kv.value for kv in s.values}

    def phase(self, node, seconds: float) -> dict[str, float]:
        """Figures over the next ``seconds`` of status rows."""
        first = len(self.rows)
        spin_for(node, seconds)
        rows = np.array(self.rows[first:])
        assert len(rows) > 0.8 * RATE_HZ * seconds, f'{len(rows)} status rows in {seconds} s'
        period = rows[:, F['period_s']]
        return {
            'ticks_per_s': 1.0 / float(np.mean(period[period > 0])),
            'publish_p99_us': float(np.percentile(rows[:, F['compute_s']], 99) * 1e6),
            'engaged': float(np.mean(rows[:, F['engaged']])),
        }


def load(kind: str, seconds: float, out: Path, *extra: str):
    cmd = [sys.executable, '-m', 'fdtsmc_ros.nodes.load_sources', kind, str(seconds), *extra]
    return start(kind, cmd, out)


def test_flood_and_storm_move_neither_the_tick_rate_nor_the_publish_time(ros_node, tmp_path):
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
        watch.diag = {}
        spin_until(ros_node, lambda: bool(watch.diag), 3.0)  # the next one (1 Hz), after it
        ignored = int(watch.diag.get('ignored_foreign', 0))

        storm = load('storm', PHASE_S + 4.0, tmp_path, '--rate', '200')
        spin_for(ros_node, 2.0)
        stormed = watch.phase(ros_node, PHASE_S)
        assert storm.proc.wait(30) == 0, storm.output()
        watch.diag = {}
        spin_until(ros_node, lambda: bool(watch.diag), 3.0)
        served = {k: v for k, v in watch.diag.items() if k.startswith('parameter_')}
        assert all(p.alive() for p in procs), procs[1].output()[-3000:]
    ctl = procs[1].output()
    figures = {'quiet': quiet, 'flood': flooded, 'storm': stormed}
    for name, f in figures.items():
        assert abs(f['ticks_per_s'] - RATE_HZ) <= 0.02 * RATE_HZ, (name, figures, served)
        assert f['engaged'] == 1.0, (name, figures, ctl[-3000:])
    for name in ('flood', 'storm'):
        assert figures[name]['publish_p99_us'] <= 1.5 * quiet['publish_p99_us'], figures
    # The flood reached the controller, was counted and never acted on: at least 5 foreign
    # messages a tick received over the phase (its joint states are best effort, so DDS drops
    # what a busy host's reader cannot take: a CI run received 22128 of 48942 sent, 9 a
    # tick), and never more counted than sent.
    assert sent > 5 * RATE_HZ * PHASE_S, sent
    assert 5 * RATE_HZ * PHASE_S < ignored <= sent, (ignored, sent, figures)
    # the storm's changes were applied (u_max back and forth)
    assert ctl.count('parameter u_max set to') > 100, ctl[-2000:]
    assert 'storm sent' in storm.output()
    print(figures, f'flood sent {sent}, ignored {ignored};', storm.output().strip(), served)
