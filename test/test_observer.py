"""The state observer: converges on a simulated run and beats first differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rig_lqr import RIG_LQR

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.control.control_core import ControlCore
from fdtsmc_ros.control.observer import StateObserver, discretise
from fdtsmc_ros.model.encoder import wrap_angle
from fdtsmc_ros.model.family import realistic_rig
from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.sim.simulate import simulate_rig

pytestmark = pytest.mark.pure

RIG = RIG_LQR


def test_discretise_matches_a_fine_euler_integration():
    a, b = CartPole(m_c=0.411, m_p=0.078, L=0.175).linearization()
    ad, bd = discretise(a, b, 0.005)
    x = np.array([0.1, 0.0, 0.0, 0.0])
    y = x.copy()
    for _ in range(50000):
        y = y + 1e-7 * (a @ y + b * 1.0)
    np.testing.assert_allclose(ad @ x + bd * 1.0, y, rtol=1e-5, atol=1e-8)


def _rate_errors(estimator: str, seconds: float = 8.0):
    case = realistic_rig()
    cfg = controller_config({**RIG, 'estimator': estimator, 'velocity_tau': 0.02})
    run = simulate_rig(case, cfg, seconds)
    assert run.meta['survived']
    half = run.t >= seconds / 2
    err = run.measured[half] - run.x[half]
    return np.sqrt(np.mean(err[:, 1] ** 2)), np.sqrt(np.mean(err[:, 3] ** 2)), run


def test_observer_rates_beat_first_differences_on_a_rig_with_friction():
    obs_pole, obs_cart, run = _rate_errors('observer')
    fd_pole, fd_cart, _ = _rate_errors('first_difference')
    assert obs_pole < 0.5 * fd_pole and obs_cart < 0.5 * fd_cart


def test_observer_converges_from_a_wrong_start():
    """A swinging hanging pole and a moving cart, the estimate wrong at first.

    The pole crosses the +-pi wrap; the estimate starts 1 rad/s and 0.5 m/s off and the
    error falls 10-30x within 2 s (the gain's slowest mode decays by 0.968 a 5 ms sample).
    """
    plant = CartPole(m_c=0.411, m_p=0.078, L=0.175)
    qp, qc = 2 * np.pi / 500, 2 * np.pi * 0.0125 / 500
    obs = StateObserver(plant, 0.005, qp, qc, 2.0)
    x = (np.pi - 0.4, 0.0, 0.0, 0.1)
    obs.x = (wrap_angle(x[0]), 1.0, 0.0, -0.4)
    errs = []
    for _ in range(600):
        p1 = wrap_angle(math.floor(x[0] / qp) * qp)
        p3 = math.floor(x[2] / qc) * qc
        est = obs.update(p1, p3, 0.2, 0.005)
        errs.append(abs(est[1] - x[1]) + abs(est[3] - x[3]))
        for _ in range(5):
            x = rk4_scalar(plant.rates, x, 0.2, 0.0, 0.0, 0.001)
    assert errs[0] > 1.0
    assert max(errs[400:]) < errs[0] / 10 and np.mean(errs[400:]) < errs[0] / 30


def test_observer_is_a_validated_parameter():
    with pytest.raises(ParameterError, match='observer_force'):
        controller_config({**RIG, 'estimator': 'observer', 'observer_force': 0.0})
    with pytest.raises(ParameterError, match='estimator'):
        controller_config({'system': 'tora', 'law': 'FDTSMC13', 'estimator': 'observer'})
    core = ControlCore(controller_config({**RIG, 'estimator': 'observer'}))
    assert core.observer is not None


def test_switching_to_the_observer_live_keeps_the_rates():
    core = ControlCore(controller_config({**RIG, 'estimator': 'lowpass'}))
    q = 2 * np.pi / 500
    for k in range(40):
        core.measure(0.005 * (k + 1), round(0.4 * k) * q, 0.0)
        core.act(core.state, True)
    before = core.state[1]
    core.reconfigure(controller_config({**RIG, 'estimator': 'observer'}))
    core.measure(0.005 * 41, round(0.4 * 40) * q, 0.0)
    assert core.state[1] == pytest.approx(before, rel=0.3)
