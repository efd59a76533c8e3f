"""The rig's observer over any sample spacing from 1 ms to 1 s (issue 21), as a property.

The controller's estimate must stay finite and inside physical bounds whatever the spacing
of the samples it gets: a busy host or bus delivers them 8-40 ms apart at times, a stall
leaves a second. The samples are a slow true motion (pole +-0.05 rad at 3 rad/s, cart
+-2 cm), quantised as the rig's encoders; the bounds are physical (a pole rate of 20 rad/s
is a pole falling flat in 80 ms), not accuracy.

ControlCore restarts the observer from the counts past OBSERVER_RESTART_GAP (50 ms); between
1.5 control periods and that it takes the interval in sub-steps of about one period, each
corrected against the sample, so every step is the one its gain was designed for (in one
step of 8-40 ms the constant gain was unstable: 269 rad/s, then 5.8e27, then a math domain
error). Measured: worst rates 0.37-0.41 rad/s and 0.10-0.12 m/s over 8-40 ms spacings,
0.39 and 0.11 at a steady 5 ms (the true motion's 0.15 and 0.02: encoder quantisation).
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from fdtsmc_ros.control.config import PARAM_NAMES, controller_config
from fdtsmc_ros.control.control_core import OBSERVER_RESTART_GAP, OBSERVER_SUBSTEP, ControlCore
from fdtsmc_ros.params import files
from fdtsmc_ros.params.resources import config_file

pytestmark = pytest.mark.pure

POLE_RATE_MAX = 20.0  # rad/s
CART_RATE_MAX = 5.0  # m/s


def rig_config():
    values = files.node_params(config_file('rig'), 'fdtsmc_controller').values
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return controller_config({k: v for k, v in values.items() if k in PARAM_NAMES})


CONFIG = rig_config()
PERIOD = 1.0 / CONFIG.rate_hz


def worst_rates(spacings: list[float]) -> tuple[float, float]:
    """Largest |pole rate|, |cart rate| estimated over samples ``spacings`` apart."""
    core = ControlCore(CONFIG)
    t, w1, w3 = 1.0, 0.0, 0.0
    for dt in spacings:
        t += dt
        x = core.measure(t, 0.05 * math.sin(3.0 * t), 0.02 * math.sin(t))
        core.act(x, True)
        assert all(map(math.isfinite, x)), (t, x)
        w1, w3 = max(w1, abs(x[1])), max(w3, abs(x[3]))
    return w1, w3


MIN_SPACING, MAX_SPACING = 1e-3, 1.0
# Log-uniform over the whole range, so each decade is drawn about as often (1-10 ms, the
# sub-stepped band up to the restart gap, and past it), plus the edges between the regimes:
# the period, where sub-steps begin (OBSERVER_SUBSTEP periods), the restart gap.
SPACING = st.one_of(
    st.floats(math.log(MIN_SPACING), math.log(MAX_SPACING)).map(
        lambda e: min(MAX_SPACING, max(MIN_SPACING, math.exp(e)))
    ),
    st.sampled_from(
        [
            MIN_SPACING,
            PERIOD,
            OBSERVER_SUBSTEP * PERIOD,
            math.nextafter(OBSERVER_SUBSTEP * PERIOD, 1.0),
            OBSERVER_RESTART_GAP,
            math.nextafter(OBSERVER_RESTART_GAP, 1.0),
            MAX_SPACING,
        ]
    ),
)


# The same examples on every run (a pure test is deterministic).
@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(st.lists(SPACING, min_size=20, max_size=80))
def test_bounded_for_every_spacing_from_1_ms_to_1_s(spacings: list[float]) -> None:
    assert all(MIN_SPACING <= dt <= MAX_SPACING for dt in spacings)
    w1, w3 = worst_rates(spacings)
    assert w1 <= POLE_RATE_MAX and w3 <= CART_RATE_MAX, (w1, w3)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_bounded_for_spacings_between_the_period_and_the_restart_gap(seed) -> None:
    """8-40 ms apart, as issue 21 measured them on a loaded host."""
    import random

    rng = random.Random(seed)
    w1, w3 = worst_rates([rng.uniform(0.008, 0.040) for _ in range(300)])
    assert w1 <= POLE_RATE_MAX and w3 <= CART_RATE_MAX, (w1, w3)
