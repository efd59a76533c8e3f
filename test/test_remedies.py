"""The rig remedies behind ControlCore: validated, off by default, and doing what they say."""

from __future__ import annotations

import math

import pytest
from rig_lqr import RIG_LQR

from fdtsmc_ros.control.config import DEFAULTS, controller_config
from fdtsmc_ros.control.control_core import INTEGRAL_LIMIT, ControlCore
from fdtsmc_ros.params.rules import ParameterError

pytestmark = pytest.mark.pure

BASE = {**RIG_LQR, 'lqr_q': [100.0, 1.0, 300.0, 1.0]}


def test_defaults_keep_todays_behaviour():
    for name in ('friction_coulomb', 'friction_viscous', 'cart_integral', 'observer_disturbance'):
        assert DEFAULTS[name] == 0.0
    assert DEFAULTS['estimator'] == 'first_difference'


@pytest.mark.parametrize(
    'name, bad',
    [
        ('friction_coulomb', -0.1),
        ('friction_coulomb', 21.0),
        ('cart_integral', float('nan')),
        ('friction_velocity', 0.0),
        ('observer_disturbance', 'x'),
    ],
)
def test_bad_values_are_refused_by_name(name, bad):
    with pytest.raises(ParameterError, match=name):
        controller_config({**BASE, name: bad})


def _u(extra, x):
    core = ControlCore(controller_config({**BASE, **extra}))
    return core.act(x, True)[0], core


def test_friction_compensation_adds_the_modelled_force():
    x = (0.0, 0.0, 0.0, 0.01)
    u0, _ = _u({}, x)
    u1, _ = _u({'friction_coulomb': 1.0, 'friction_velocity': 0.02, 'friction_viscous': 2.0}, x)
    assert u1 - u0 == pytest.approx(1.0 * math.tanh(0.5) + 2.0 * 0.01, rel=1e-12)


def test_cart_integral_shifts_the_cart_and_winds_up_no_further_than_its_limit():
    x = (0.0, 0.0, 0.02, 0.0)
    u0, _ = _u({}, x)
    core = ControlCore(controller_config({**BASE, 'cart_integral': 0.5}))
    us = [core.act(x, True)[0] for _ in range(2000)]  # 10 s at 2 cm
    assert us[0] != u0 and abs(us[-1]) > abs(us[0])  # the integral grows the push
    assert 0.5 * core._integral == pytest.approx(INTEGRAL_LIMIT)
    core.act(x, False)
    assert core._integral == 0.0  # a fresh start on the next engage
