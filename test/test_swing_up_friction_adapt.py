"""The swing-up's on-line friction estimate (control.swing_up_friction, swing_up_friction_adapt)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fdtsmc_ros.control.swing_up_friction import FrictionEstimator
from fdtsmc_ros.control.swing_up_params import swing_up_config
from fdtsmc_ros.model.encoder import wrap_angle
from fdtsmc_ros.model.family import realistic_rig
from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.studies.swing_up_study import controller_from, run_case
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.pure

NOMINAL = CartPole(m_c=0.411, m_p=0.078, L=0.175)
PERIOD = 0.005  # 200 Hz, as config/rig.yaml
CART_STEP = 2.0 * math.pi * 0.0125 / 500  # one cart count, m


def pushes(true: CartPole, est: FrictionEstimator, seconds: float) -> list[tuple[float, float]]:
    """A hand-made push sequence: +-3 N square wave at 0.9 Hz on a centring spring-damper.

    The true plant (friction, pivot damping) is stepped by RK4 at 1 ms; the estimator sees
    whole cart counts at 200 Hz and the force held over the interval before each sample.
    Returns the estimate after each sample.
    """
    x = (math.pi, 0.0, 0.0, 0.0)
    u_prev = 0.0
    out = []
    for k in range(int(round(seconds / PERIOD))):
        x3 = round(x[2] / CART_STEP) * CART_STEP
        est.update((wrap_angle(x[0]), x[1], x3), u_prev, PERIOD)
        out.append((est.coulomb, est.viscous))
        t = k * PERIOD
        u = 3.0 * math.copysign(1.0, math.sin(2.0 * math.pi * t / 1.1)) - 8.0 * x3 - 2.0 * x[3]
        for _ in range(5):
            x = rk4_scalar(true.rates, x, u, 0.0, 0.0, PERIOD / 5)
        u_prev = u
    return out


@pytest.mark.parametrize('coulomb, viscous', [(1.2, 0.5), (0.2, 2.5), (0.0, 0.0)])
def test_estimate_converges_to_the_carts_friction(coulomb: float, viscous: float) -> None:
    """From the shipped fixed compensation (0.75 N, 1.5 N s/m) to the cart's own in 15 s."""
    true = CartPole(
        m_c=0.411,
        m_p=0.078,
        L=0.175,
        cart_coulomb=coulomb,
        cart_viscous=viscous,
        pole_damping=0.001,
    )
    est = FrictionEstimator(NOMINAL, 50.0, 0.75, 1.5, 2.0, 4.0)
    trace = np.array(pushes(true, est, 15.0))
    # within 0.15 N and 0.35 N s/m (the two regressors are nearly collinear on a square wave)
    assert abs(est.coulomb - coulomb) <= 0.15
    assert abs(est.viscous - viscous) <= 0.35
    # and it got there: the last 5 s stay near the truth, not crossing it by chance
    tail = trace[-1000:]
    assert np.max(np.abs(tail[:, 0] - coulomb)) <= 0.25
    assert est.samples > 2500


def test_estimate_stays_inside_its_bound() -> None:
    """A cart stickier than the bound: the estimate saturates at it, never beyond."""
    true = CartPole(m_c=0.411, m_p=0.078, L=0.175, cart_coulomb=2.0, cart_viscous=4.0)
    est = FrictionEstimator(NOMINAL, 50.0, 0.75, 1.5, 1.0, 2.0)
    trace = np.array(pushes(true, est, 10.0))
    assert np.all(trace[:, 0] <= 1.0) and np.all(trace[:, 1] <= 2.0)
    assert np.all(trace >= 0.0)
    assert est.coulomb == pytest.approx(1.0) and est.viscous == pytest.approx(2.0)
    # a frictionless cart started high: the estimate comes down to 0 and stops there
    est = FrictionEstimator(NOMINAL, 50.0, 1.5, 3.0, 2.0, 4.0)
    trace = np.array(pushes(NOMINAL, est, 10.0))
    assert np.all(trace >= 0.0)
    assert est.coulomb <= 0.1 and est.viscous <= 0.3


def test_rate_zero_holds_the_start_and_a_gap_restarts_the_filters() -> None:
    true = CartPole(m_c=0.411, m_p=0.078, L=0.175, cart_coulomb=1.2, cart_viscous=0.5)
    est = FrictionEstimator(NOMINAL, 0.0, 0.75, 1.5, 2.0, 4.0)
    trace = np.array(pushes(true, est, 3.0))
    assert np.all(trace[:, 0] == 0.75) and np.all(trace[:, 1] == 1.5)
    est = FrictionEstimator(NOMINAL, 50.0, 0.75, 1.5, 2.0, 4.0)
    pushes(true, est, 1.0)
    n, c = est.samples, est.coulomb
    est.update((math.pi, 0.0, 0.01), 3.0, 0.2)  # a 200 ms stall: no step across it
    est.update((math.pi, 0.0, 0.02), 3.0, PERIOD)  # the filters warm up again first
    assert (est.samples, est.coulomb) == (n, c)


def _run(**overrides: float) -> tuple[dict, object]:
    ctrl, su, _ = controller_from(None, overrides)
    return run_case(realistic_rig(), ctrl, su, duration=8.0), su


def test_rate_zero_leaves_the_swing_up_as_it_was() -> None:
    """Off (the shipped 0), the new bounds change nothing; on, the efforts differ."""
    off, su = _run(swing_up_friction_adapt=0.0)
    assert su.friction_adapt == 0.0
    moved, _ = _run(
        swing_up_friction_adapt=0.0,
        swing_up_friction_coulomb_max=0.1,
        swing_up_friction_viscous_max=0.1,
    )
    np.testing.assert_array_equal(off['u'], moved['u'])
    assert off['catches'] >= 1
    on, _ = _run(swing_up_friction_adapt=20.0)
    assert np.max(np.abs(on['u'] - off['u'])) > 0.1


def test_core_feeds_the_estimate_to_the_swing_up_and_the_catch() -> None:
    """On the realistic rig (0.5 N, 1.0 N s/m) the compensation moves towards the cart's."""
    from fdtsmc_ros.control.control_core import ControlCore

    seen: list[tuple[float, float]] = []
    real = ControlCore._estimate_friction

    def spy(self: ControlCore, applied: object, dt: float) -> None:
        real(self, applied, dt)
        seen.append((self.swing.coulomb, self.swing.viscous))
        assert self.predictor is not None

    ControlCore._estimate_friction = spy  # type: ignore[method-assign]
    try:
        run, _ = _run(swing_up_friction_adapt=20.0)
    finally:
        ControlCore._estimate_friction = real  # type: ignore[method-assign]
    assert run['catches'] >= 1
    c, b = seen[-1]
    # started at 0.75 N and 1.5 N s/m; the rig is 0.5 N and 1.0 N s/m
    assert abs(c - 0.5) < abs(0.75 - 0.5) and abs(b - 1.0) < abs(1.5 - 1.0)


def test_bad_parameters_are_refused_with_a_reason() -> None:
    with pytest.raises(ParameterError, match=r'swing_up_friction_adapt must be >= 0'):
        swing_up_config({'swing_up_friction_adapt': -1.0})
    with pytest.raises(ParameterError, match=r'swing_up_friction_coulomb_max must be > 0'):
        swing_up_config({'swing_up_friction_coulomb_max': 0.0})
    with pytest.raises(
        ParameterError,
        match=r'swing_up_friction_coulomb must be at most swing_up_friction_coulomb_max \(0.5\)',
    ):
        swing_up_config(
            {
                'swing_up_friction_adapt': 10.0,
                'swing_up_friction_coulomb': 1.0,
                'swing_up_friction_coulomb_max': 0.5,
            }
        )
    with pytest.raises(ParameterError, match=r'swing_up_friction_viscous must be at most'):
        swing_up_config(
            {
                'swing_up_friction_adapt': 10.0,
                'swing_up_friction_viscous': 1.5,
                'swing_up_friction_viscous_max': 1.0,
            }
        )
    # off, the bound does not apply: the fixed compensation is all there is
    su = swing_up_config(
        {
            'swing_up_friction_adapt': 0.0,
            'swing_up_friction_coulomb': 1.0,
            'swing_up_friction_coulomb_max': 0.5,
        }
    )
    assert su.friction_adapt == 0.0 and su.friction_coulomb == 1.0
    with pytest.raises(ParameterError, match=r'swing_up_friction_handover must be true or false'):
        swing_up_config({'swing_up_friction_handover': 1})


@pytest.mark.parametrize('handover', [False, True])
def test_hand_over_to_the_balancing_law(handover: bool) -> None:
    """At BALANCE the law compensates the swing-up's Coulomb estimate, or keeps its own.

    Without the hand-over the balancing law's own adaptation is off (friction_adapt 0), so
    "its own" is the params file's fixed friction_coulomb (adapted, it moves toward the rig's
    0.5 N too); with it, the shipped file runs as it ships, its adaptation on.
    """
    from fdtsmc_ros.control.control_core import ControlCore

    seen: list[tuple[float, float, bool]] = []
    real = ControlCore._hand_over_friction

    def spy(self: ControlCore) -> None:
        real(self)
        est = self.friction_est
        assert est is not None
        seen.append((self.friction_estimate, est.coulomb, self._shift_on))

    ControlCore._hand_over_friction = spy  # type: ignore[method-assign]
    try:
        law_over = {} if handover else {'friction_adapt': 0.0}
        run, _ = _run(swing_up_friction_adapt=20.0, swing_up_friction_handover=handover, **law_over)
    finally:
        ControlCore._hand_over_friction = real  # type: ignore[method-assign]
    assert len(seen) == 1 and run['falls'] == 0
    law, est, shift = seen[0]
    assert abs(est - 0.5) < 0.2  # the realistic rig's 0.5 N
    if handover:
        assert law == est and shift
    else:
        own = read_params(config_file('rig'))['friction_coulomb']
        assert law == own and not shift  # config/rig.yaml's friction_coulomb
