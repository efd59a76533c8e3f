"""The adaptive Coulomb compensation (``friction_adapt``).

Refused where it cannot work, converging from either side on rigs at both ends of the
family, holding while nothing is applied, the same arithmetic on a stack, and carried over
(or restarted) by reconfigure.
"""

from __future__ import annotations

import numpy as np
import pytest

from fdtsmc_ros.control import control_core
from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.control.control_core import ControlCore
from fdtsmc_ros.model.family import RigCase
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.sim.simulate import simulate_rig
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.pure

RIG = read_params(config_file('rig_fdtsmc13'))


def _rig(coulomb: float, viscous: float = 0.5) -> RigCase:
    """The nominal rig with this cart friction, a 2 ms delay and off-centre encoder zeros."""
    return RigCase(
        CartPole(
            m_c=0.411,
            m_p=0.078,
            L=0.175,
            cart_coulomb=coulomb,
            cart_viscous=viscous,
            pole_damping=0.001,
        ),  # fmt: skip
        delay=0.002,
        pole_zero_offset=0.3,
        cart_zero_offset=0.7,
        x0=(0.05, 0.0, 0.0, 0.0),
    )


class _Spy(ControlCore):
    made: list[ControlCore] = []

    def __init__(self, *a, **k) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*a, **k)
        _Spy.made.append(self)


def _estimate_after(monkeypatch, case: RigCase, params: dict, duration: float) -> float:
    """simulate_rig (the node's measure/act on one rig) and the core's final estimate."""
    monkeypatch.setattr(control_core, 'ControlCore', _Spy)
    run = simulate_rig(case, controller_config(params), duration)
    assert run.meta['survived']
    return float(_Spy.made[-1].friction_estimate)


def test_refused_without_the_observer_and_above_its_bound() -> None:
    with pytest.raises(ParameterError, match='friction_adapt must be 0 unless estimator is obs'):
        controller_config({**RIG, 'estimator': 'lowpass', 'friction_adapt': 0.5})
    with pytest.raises(ParameterError, match='at most friction_adapt_max'):
        controller_config({**RIG, 'friction_adapt': 0.5, 'friction_coulomb': 2.0,
                           'friction_adapt_max': 1.5})  # fmt: skip
    with pytest.raises(ParameterError, match='friction_adapt'):
        controller_config({**RIG, 'friction_adapt': -0.1})
    # off, the bound is not a constraint on the fixed compensation
    controller_config(
        {**RIG, 'friction_adapt': 0.0, 'friction_coulomb': 2.0, 'friction_adapt_max': 1.5}
    )


@pytest.mark.parametrize(('truth', 'start'), [(0.15, 0.8), (1.4, 0.4)])
def test_the_estimate_closes_on_the_rigs_friction_at_both_ends(monkeypatch, truth, start):
    """From a start far on the other side, 40 s of balancing bring it within 40 % of the truth.

    The bound is loose on purpose: the estimate also takes the model error and viscous
    friction the compensation does not model (it settled 6-34 % above the Coulomb truth on
    5 rigs of the family); what matters is that it leaves a wrong start for the right side.
    """
    params = {**RIG, 'friction_coulomb': start, 'friction_adapt': 0.5}
    est = _estimate_after(monkeypatch, _rig(truth), params, 40.0)
    assert abs(est - truth) < 0.4 * truth + 0.05
    assert abs(est - truth) < 0.5 * abs(start - truth)


def test_fixed_without_adaptation(monkeypatch):
    params = {**RIG, 'friction_coulomb': 0.8, 'friction_adapt': 0.0}
    assert _estimate_after(monkeypatch, _rig(1.4), params, 5.0) == 0.8


def _moving_samples(n: int = 400, rate: float = 200.0):
    """A cart sliding at 0.05 m/s with the pole still, whatever the law commands."""
    for k in range(1, n + 1):
        t = k / rate
        yield t, 0.0, 0.05 * t


def test_holds_while_nothing_is_applied() -> None:
    """Disarmed (the bridge reports 0 applied) or not engaged: a hand is not friction."""
    cfg = controller_config({**RIG, 'friction_coulomb': 0.5, 'friction_adapt': 1.0,
                             'observer_input': 'applied'})  # fmt: skip
    core = ControlCore(cfg)
    for t, p1, p3 in _moving_samples():
        x = core.measure(t, p1, p3, 0.0)
        core.act(x, True)
    assert core.friction_estimate == 0.5
    moved = ControlCore(cfg)
    for t, p1, p3 in _moving_samples():
        x = moved.measure(t, p1, p3, moved._u)  # the drive applies what was commanded
        moved.act(x, True)
    assert moved.friction_estimate != 0.5  # the same samples with force applied: it moves
    idle = ControlCore(cfg)
    for t, p1, p3 in _moving_samples():
        x = idle.measure(t, p1, p3, 1.0)
        idle.act(x, False)  # the law does not act
    assert idle.friction_estimate == 0.5


def test_a_stack_adapts_as_its_scalar_cores_do() -> None:
    configs = [
        controller_config({**RIG, 'friction_coulomb': c, 'friction_adapt': a})
        for c, a in ((0.3, 0.5), (1.0, 2.0), (0.6, 0.0))
    ]
    scalar = [ControlCore(c) for c in configs]
    stack = ControlCore.stacked(configs)
    rng = np.random.default_rng(3)
    p1 = np.zeros(3)
    p3 = np.zeros(3)
    for k in range(1, 600):
        t = k / 200.0
        p1 = p1 + rng.normal(0.0, 0.004, 3)
        p3 = p3 + 0.0004 * np.sin(3.0 * t) + rng.normal(0.0, 0.0002, 3)
        xs = stack.measure(t, p1, p3, stack._u)
        stack.act(xs, np.ones(3, dtype=bool))
        for i, core in enumerate(scalar):
            x = core.measure(t, float(p1[i]), float(p3[i]), core._u)
            core.act(x, True)
    got = np.asarray(stack.friction_estimate)
    want = np.array([c.friction_estimate for c in scalar])
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert got[2] == 0.6 and got[0] != 0.3 and got[1] != 1.0


def test_reconfigure_keeps_the_estimate_or_restarts_it() -> None:
    base = {**RIG, 'friction_coulomb': 0.5, 'friction_adapt': 1.0}
    core = ControlCore(controller_config(base))
    core._f_coul = 1.2  # as if adapted on the rig
    core.reconfigure(controller_config({**base, 'k1': 30.0}))  # a gain: the estimate stays
    assert core.friction_estimate == 1.2
    core.reconfigure(controller_config({**base, 'friction_adapt_max': 1.0}))  # clipped
    assert core.friction_estimate == 1.0
    core.reconfigure(controller_config({**base, 'friction_coulomb': 0.7}))  # a new start
    assert core.friction_estimate == 0.7
    core.reconfigure(controller_config({**base, 'friction_coulomb': 0.7, 'friction_adapt': 0.0}))
    assert core.friction_estimate == 0.7  # off: the fixed value
