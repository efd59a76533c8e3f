"""control.linearise against the per-tick core: every law's local gain is what ControlCore does.

The numerical Jacobian is a central difference of ``ControlCore.act`` (the node's tick: law,
cart integral, friction compensation), one fresh core per evaluation so no state carries.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fdtsmc_ros.control.config import ControllerConfig, controller_config
from fdtsmc_ros.control.control_core import ControlCore
from fdtsmc_ros.control.linearise import law_gain, match_lqr, seed_gains, tick_gain
from fdtsmc_ros.control.presets import recommended
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.pure

LAWS = ('FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC', 'LQR')
RIG = read_params(config_file('rig_lqr_hand'))  # the hand-tuned rig LQR, Q = diag(100, 1, 300, 1)
# One pole count off upright (500 cpr, x4): where the rig sits at rest.
ONE_COUNT = 2.0 * math.pi / 2000.0


def central_difference(cfg: ControllerConfig, h: float, x0=(0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """-du/dx of the tick at x0, column by column (u ~ -K x)."""
    k = np.zeros(4)
    for i in range(4):
        u = []
        for sign in (1.0, -1.0):
            x = list(x0)
            x[i] += sign * h
            u.append(ControlCore(cfg).act(tuple(x), True)[0])
        k[i] = -(u[0] - u[1]) / (2.0 * h)
    return k


def _config(system: str, law: str) -> ControllerConfig:
    gains = {k: v for k, v in vars(recommended(system, law)[1]).items() if k != 'lqr_q'}
    values = {'system': system, 'law': law, **gains, 'u_max': 1e6}
    if system == 'cartpole':  # the rig's remedies: they are part of the tick's gain
        values.update(friction_coulomb=0.8, friction_viscous=0.3, cart_integral=0.5)
    return controller_config(values)


@pytest.mark.parametrize('h', [1e-3, 1e-5])
@pytest.mark.parametrize('law', LAWS)
@pytest.mark.parametrize('system', ['cartpole', 'tora'])
def test_tick_gain_is_the_cores_central_difference(system: str, law: str, h: float) -> None:
    """The secant mode at step h is what a central difference of step h of the tick measures.

    This holds the reaching term k2 sig^rho (rho < 1, no slope at 0) too: the secant takes
    it at the sigma the step produces. Measured: 5e-7 relative at 1e-3, 5e-11 at 1e-5 (the
    remainder is tanh's curvature and the plant model's second order, O(h^2)).
    """
    cfg = _config(system, law)
    predicted = tick_gain(cfg, 'secant', h).K
    measured = central_difference(cfg, h)
    scale = np.maximum(np.abs(predicted), 1e-6)
    assert np.max(np.abs(measured - predicted) / scale) < 50.0 * h * h + 1e-9, (
        measured,
        predicted,
    )


def test_an_exponent_above_one_has_no_stiffness_at_the_centre() -> None:
    """FDTSMC13 with every exponent 1.4: at x = 0 exactly the cart gets no feedback at all.

    The Jacobian mode says so (M = C = 0, no cart gains), and the central difference of the
    tick agrees as h -> 0: the cart-position gain falls with every decade of the step (its
    terms go as h^0.4 .. h^0.96: the surfaces' powers composed, and the reaching term's).
    """
    values = {
        **RIG,
        'law': 'FDTSMC13',
        'gamma1': 1.4,
        'gamma2': 1.4,
        'gamma3': 1.4,
        'u_max': 1e6,
        'friction_coulomb': 0.0,
        'friction_viscous': 0.0,
        'cart_integral': 0.0,
    }
    cfg = controller_config(values)
    jac = law_gain(cfg.plant, 'FDTSMC13', cfg.gains, 'jacobian')
    assert jac.M == 0.0 and jac.C == 0.0
    assert jac.K[2] == 0.0 and jac.K[3] == 0.0
    k3 = [abs(central_difference(cfg, 10.0**-d)[2]) for d in range(2, 9)]
    assert all(a > b for a, b in zip(k3, k3[1:])), k3
    assert k3[-1] < 0.01 * k3[0], k3


def test_the_seeds_local_gain_is_the_tuned_lqr_gain() -> None:
    """The hand-tuned rig LQR K is matched exactly, and each decoupled seed's tick applies it.

    At the paper's open bound (every exponent 1 + 1e-9) a seed's Jacobian one count off
    upright is LQR's K to 1e-5 (measured 5.6e-7). Exactly at e = 0 the equivalent control's
    S'(e) is 0 ** 1e-9 = 0 (the pole-rate gain drops 6 %): a point of measure zero, so the
    check sits one count off, where the rig rests.
    """
    cfg = controller_config({**RIG, 'friction_coulomb': 0.0, 'cart_integral': 0.0})
    k_lqr = law_gain(cfg.plant, 'LQR', cfg.gains).K
    match = match_lqr(cfg.plant, k_lqr)
    assert match.exact and match.distance < 1e-12, match.why
    for law in ('FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC'):
        seed = seed_gains(cfg.plant, law, match, cfg.gains)
        values = {
            **RIG,
            'law': law,
            **seed.overrides,
            'friction_coulomb': 0.0,
            'cart_integral': 0.0,
            'u_max': 1e6,
        }
        k = central_difference(controller_config(values), 1e-5, (ONE_COUNT, 0.0, 0.0, 0.0))
        assert np.max(np.abs(k - k_lqr) / np.abs(k_lqr)) < 1e-5, (law, k, k_lqr)


def test_an_lqr_with_an_underdamped_pole_subloop_is_matched_only_nearly() -> None:
    """A K whose pole subloop s^2 + t_vm s + t_pm has complex roots: no real (k, M) exists.

    The nearest double root k = M is returned with the reason, and its gain is not LQR's.
    """
    cfg = controller_config(RIG)
    k_lqr = law_gain(cfg.plant, 'LQR', cfg.gains).K.copy()
    k_lqr[1] *= 0.3  # a weakly damped pole: t_vm^2 < 4 t_pm
    match = match_lqr(cfg.plant, k_lqr)
    assert not match.exact and 'underdamped' in match.why
    assert match.k == pytest.approx(match.M)
    assert 0.0 < match.distance < 1.0
