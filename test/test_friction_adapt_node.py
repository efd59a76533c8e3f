"""The adaptive friction compensation in the controller node over real DDS, on the sim rig.

The sim's cart has 1.4 N of Coulomb friction, the controller starts believing 0.4 N: its
diagnostics report the estimate in use (``friction_coulomb_n``), which must leave the
start for the truth while the pole stays up.
"""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rosproc import CONTROLLER, SIM, collect_status, nodes, spin_for, spin_until
import yaml

from fdtsmc_ros.model.joints import STATUS_FIELDS
from fdtsmc_ros.nodes.common import reliable_qos
from fdtsmc_ros.params import files
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.runs.demo_cases import rig_params

pytestmark = pytest.mark.ros

F = {name: i for i, name in enumerate(STATUS_FIELDS)}


def test_the_node_adapts_its_friction_compensation_on_the_sim_rig(ros_node, tmp_path: Path):
    params = rig_params('realistic', config_file('rig_fdtsmc13'))
    files.block(params, 'cartpole_sim')['cart_coulomb'] = 1.4
    ctl = files.block(params, 'fdtsmc_controller')
    # stale_periods 25 as rosproc.RIG_CONTROLLER: a loaded host's 25 ms stall is not a fault here
    ctl.update({'friction_coulomb': 0.4, 'friction_adapt': 1.0, 'stale_periods': 25})
    path = tmp_path / 'adapt.yaml'
    path.write_text(yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    args = ['--params-file', str(path)]
    status = collect_status(ros_node)
    seen: list[float] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.name.startswith('fdtsmc_controller') and 'friction_coulomb_n' in values:
                seen.append(float(values['friction_coulomb_n']))

    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, reliable_qos(10))
    with nodes((SIM, args), (CONTROLLER, args)) as (_sim, controller):
        assert spin_until(ros_node, lambda: any(s[F['engaged']] == 1.0 for s in status), 30), (
            controller.output()
        )
        assert spin_until(ros_node, lambda: len(seen) > 0, 5)
        spin_for(ros_node, 25.0)
        assert seen and seen[-1] > 0.8, (seen, controller.output())
        assert seen[-1] < 3.0  # friction_adapt_max's default bound
        tail = status[-2000:]
        assert tail and all(s[F['engaged']] == 1.0 for s in tail)  # the pole stayed up
