"""Engage without a kick: the observer fed the applied force, the cart integral held while 0."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.control.control_core import ControlCore
from fdtsmc_ros.model.family import load_family
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.studies.engage import engage_transient
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.pure

SHIPPED = read_params(config_file('rig'))  # FDTSMC13 + observer + friction remedies + integral
# the node's default input (commanded), as a params file without observer_input runs
RIG = {k: v for k, v in SHIPPED.items() if k != 'observer_input'}
APPLIED = {**RIG, 'observer_input': 'applied'}


def _ticks(core: ControlCore, applied, n: int = 50, cart: float = 0.05):
    out = []
    for k in range(n):
        x = core.measure((k + 1) * 0.005, 0.0, cart, applied)
        out.append(core.act(x, True)[0])
    return out


def test_nothing_applied_holds_the_integral_and_the_observer_sees_no_force() -> None:
    core = ControlCore(controller_config(APPLIED))
    _ticks(core, 0.0)
    assert core._integral == 0.0  # held the whole time (the cart sat 5 cm off)
    assert abs(core.state[3]) < 1e-3  # the observer saw no force: the cart at rest
    fed_commanded = ControlCore(controller_config({**RIG, 'observer_input': 'commanded'}))
    _ticks(fed_commanded, 0.0)
    assert fed_commanded._integral == pytest.approx(fed_commanded.state[2] * 50 * 0.005)
    assert abs(fed_commanded.state[3]) > 10 * abs(core.state[3])


def test_commanded_input_or_no_report_is_the_old_behaviour() -> None:
    """observer_input: commanded ignores the report; a sample without one is fed u as before."""
    old = _ticks(ControlCore(controller_config(APPLIED)), None)
    assert _ticks(ControlCore(controller_config(RIG)), 0.0) == old  # the default: commanded
    ignored = _ticks(ControlCore(controller_config({**RIG, 'observer_input': 'commanded'})), 0.0)
    assert ignored == old
    nan = _ticks(ControlCore(controller_config(APPLIED)), math.nan)  # a report, not a number
    assert nan == old


def test_the_rig_files_ship_the_applied_input() -> None:
    rig_files = [
        p for p in Path(config_file('rig')).parent.glob('rig*.yaml') if p.stem != 'rig_family'
    ]
    assert len(rig_files) >= 5, rig_files  # rig, rig_lqr(_hand), rig_fdtsmc12, rig_fdtsmc13
    for path in rig_files:
        assert controller_config(read_params(path)).observer_input == 'applied', path.name


def test_observer_input_is_validated() -> None:
    with pytest.raises(ValueError, match='observer_input'):
        controller_config({**RIG, 'observer_input': 'measured'})


HAND_LQR = {
    k: v for k, v in read_params(config_file('rig_lqr_hand')).items() if k != 'observer_input'
}


@pytest.mark.parametrize('case', load_family().sample(4, 0), ids=lambda c: f'{c.plant.m_c:.3f}')
@pytest.mark.parametrize('name', ['rig', 'rig_lqr_hand'])
def test_arming_after_a_hold_does_not_kick(case, name) -> None:
    """Held 2 s (pole 0.01 rad off, cart 5 cm off), then armed: the first 100 ms.

    Fed the applied force, the law answers the rig as it is: what is left is its own answer
    to a cart held 5 cm off, which a stiff cart law gives in newtons. Measured on these rigs,
    applied against commanded (the behaviour before): the shipped FDTSMC13 set, peak |u|
    2.2-3.2 N against 3.4-6.1 N (44-65 %), the cart 6.5-9.9 mm against 12.5-15.4 mm (52-64 %);
    the hand-tuned LQR (weak cart weight), 0.17-0.79 N and 0.04-1.9 mm against 2.96 N and
    6-9 mm.
    """
    params = RIG if name == 'rig' else HAND_LQR
    applied = engage_transient(case, {**params, 'observer_input': 'applied'})
    commanded = engage_transient(case, {**params, 'observer_input': 'commanded'})
    assert applied['peak_u'] < 0.7 * commanded['peak_u'], (applied, commanded)
    assert applied['cart_excursion_m'] < 0.7 * commanded['cart_excursion_m'], (applied, commanded)
    if name == 'rig_lqr_hand':
        assert applied['peak_u'] < 1.5 and applied['cart_excursion_m'] < 3e-3, applied
        assert commanded['peak_u'] > 2.0 and commanded['cart_excursion_m'] > 4e-3, commanded
