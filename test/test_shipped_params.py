"""Every shipped rig params file loads as the nodes load it and balances the realistic rig."""

from __future__ import annotations

from pathlib import Path

import pytest

from fdtsmc_ros.control.config import PARAM_NAMES, SIM_PARAMS, controller_config
from fdtsmc_ros.model.family import realistic_rig
from fdtsmc_ros.params.files import node_params
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.sim.metrics import rig_verdict
from fdtsmc_ros.sim.simulate import simulate_rig

pytestmark = pytest.mark.pure

CONFIG = Path(config_file('rig')).parent
RIG_FILES = sorted(CONFIG.glob('rig*.yaml'))
RIG_FILES = [p for p in RIG_FILES if p.name != 'rig_family.yaml']


def test_the_rig_files_are_there() -> None:
    names = {p.name for p in RIG_FILES}
    assert 'rig.yaml' in names


@pytest.mark.parametrize('path', RIG_FILES, ids=lambda p: p.name)
def test_a_rig_file_loads_in_every_node_it_names_and_balances_the_realistic_rig(path) -> None:
    """The controller's block as the node reads it (every name known), then 30 s closed loop.

    The realistic rig (model.family.realistic_rig) is the one the demo and hil run on; it
    must end tight over the last 15 s: pole within 2 counts, cart within 3 cm, sum |du|
    within 50 N/s.
    """
    ctl = node_params(path, 'fdtsmc_controller')
    ctl.check_known(PARAM_NAMES)
    cfg = controller_config(ctl.values)
    sim = node_params(path, 'cartpole_sim', required=False)
    if sim.own:
        sim.check_known([p.name for p in SIM_PARAMS])
    run = simulate_rig(realistic_rig(), cfg, 30.0)
    v = rig_verdict(run, cfg.pole_encoder.step, {**_goal(), 'window_s': 15.0})
    assert v['survived'] and v['tight'], v


def _goal() -> dict[str, float]:
    from fdtsmc_ros.sim.metrics import RIG_GOAL

    return dict(RIG_GOAL)


def test_the_default_rig_file_runs_the_set_compare_ships_for_fdtsmc13() -> None:
    """rig.yaml is the default; rig_fdtsmc13.yaml is what `fdtsmc compare --ship` writes.

    The controller blocks hold one set: a retune that rewrites one file and not the other
    fails here (docs/design/decisions.md says why the default is FDTSMC13).
    """
    default = node_params(CONFIG / 'rig.yaml', 'fdtsmc_controller').values
    shipped = node_params(CONFIG / 'rig_fdtsmc13.yaml', 'fdtsmc_controller').values
    assert default['law'] == 'FDTSMC13'
    assert default == shipped
    for node in ('can_bridge', 'mcap_recorder'):
        a = node_params(CONFIG / 'rig.yaml', node).values
        assert a == node_params(CONFIG / 'rig_fdtsmc13.yaml', node).values, node
