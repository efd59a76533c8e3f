"""Catch by prediction: the catch law run forward on the nominal model decides each pass."""

from __future__ import annotations

import math

import pytest

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.control.control_core import ControlCore, catch_law
from fdtsmc_ros.control.swing_up_catch import CatchPredictor
from fdtsmc_ros.control.swing_up_modes import SwingUpModes
from fdtsmc_ros.control.swing_up_params import SwingUpConfig, swing_up_config
from fdtsmc_ros.model.family import load_family
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.studies import swing_up_study as st

pytestmark = pytest.mark.pure

RIG = CartPole(m_c=0.411, m_p=0.078, L=0.175)
SU = SwingUpConfig(enabled=True, catch_predict=2.0, catch_track=0.25)


def predictor(**kw) -> CatchPredictor:
    su = SwingUpConfig(**{**SU.__dict__, **kw})
    k = catch_law(RIG, su, 10.0).k
    return CatchPredictor(
        RIG, k, 10.0, 0.005, su.catch_predict, su.catch_track, su.release_angle, su.rate_tau
    )


def test_friction_is_felt_only_where_the_catch_law_saturates():
    """The believed friction is compensated while the effort has room, felt when it has not.

    A gentle pass: the same prediction with and without 2.7 N s/m of friction. A racing
    cart: the law saturates and the friction takes its share of the 10 N, so the cart runs
    further (seed 2 #10 of the family: predicted 0.248 m frictionless, ran to 0.345 m).
    """

    def peak(x, **friction):
        su = SU
        k = catch_law(RIG, su, 10.0).k
        p = CatchPredictor(
            RIG, k, 10.0, 0.005, su.catch_predict, 1.0, su.release_angle, su.rate_tau, **friction
        )
        p.keeps(x)
        return p.peak

    gentle = (0.05, -0.2, 0.0, 0.05)
    assert peak(gentle, coulomb=1.0, viscous=2.7) == pytest.approx(peak(gentle), abs=1e-3)
    racing = (0.28, -1.9, 0.08, -0.95)
    assert peak(racing, coulomb=1.0, viscous=2.7) > peak(racing) + 0.008  # 0.219 vs 0.207


def test_slow_pole_over_a_still_cart_is_caught_near_the_middle():
    p = predictor()
    assert p.keeps((0.1, -0.5, 0.0, 0.0))
    assert 0.0 < p.peak < 0.1 and p.why.startswith('caught')


def test_racing_cart_refused_by_the_window_accepted_when_the_law_can_stop_it():
    """The old window refuses any cart faster than 0.5 m/s; the law stops this one in time."""
    x = (0.2, -2.5, 0.0, -0.8)  # leans to -x3, the cart already moving under it
    assert not SwingUpModes(SU).catchable(x)  # no predictor: the fixed window
    p = predictor()
    assert p.keeps(x) and p.peak < SU.catch_track
    assert SwingUpModes(SU, p.keeps).catchable(x)


@pytest.mark.parametrize(
    'x',
    [
        (0.2, -1.0, -0.18, -0.8),  # cart out on the lean side, racing further out
        (0.25, -0.5, -0.2, -0.7),  # a family pass (rig #6 of seed 0) the window also refused
        (0.05, 0.0, 0.2, 1.5),  # the cart cannot even stop inside 0.25 m at u_max
    ],
)
def test_cart_that_would_leave_the_track_refused(x):
    p = predictor()
    assert not p.keeps(x)
    assert p.peak > SU.catch_track and 'cart would run' in p.why


def test_mirror_symmetric_and_deterministic():
    p = predictor()
    for x in ((0.2, -2.5, 0.0, -0.8), (0.15, -1.0, 0.1, 0.4), (0.25, -0.5, -0.2, -0.7)):
        a, pa = p.keeps(x), p.peak
        b, pb = p.keeps(tuple(-v for v in x)), p.peak
        assert a == b and pa == pytest.approx(pb, abs=1e-12)
        assert p.keeps(x) == a and p.peak == pa


def test_short_horizon_is_not_a_catch():
    p = predictor(catch_predict=0.05)  # 10 periods: not at rest yet
    assert not p.keeps((0.2, -1.0, 0.0, 0.0)) and 'horizon' in p.why


def test_falling_pole_refused():
    p = predictor(catch_track=10.0)  # no track: only the pole decides
    assert not p.keeps((0.5, 6.0, 0.0, 0.0))  # falling away at 6 rad/s
    assert p.why == 'the pole would fall'
    assert p.keeps((0.2, -1.0, 0.0, 0.0))


def test_window_angle_and_falling_away_still_gate_the_predictor():
    calls = []
    m = SwingUpModes(SU, lambda x: calls.append(x) or True)
    assert not m.catchable((0.35, -1.0, 0.0, 0.0))  # outside catch_angle
    assert not m.catchable((0.2, 2.0, 0.0, 0.0))  # falling away
    assert not m.catchable((0.2, -3.5, 0.0, 0.0))  # faster than catch_rate
    assert calls == []
    assert m.catchable((0.2, -1.0, -0.2, -1.0)) and len(calls) == 1
    off = SwingUpModes(
        SwingUpConfig(enabled=True, catch_predict=0.0), lambda x: calls.append(x) or True
    )
    assert not off.catchable((0.2, -1.0, -0.2, -1.0)) and len(calls) == 1


def test_parameters_checked():
    assert swing_up_config({'swing_up_catch_predict': 1.5}, 0.35).catch_predict == 1.5
    for name, value in (
        ('swing_up_catch_predict', -1.0),
        ('swing_up_catch_track', 0.0),
        ('swing_up_catch_track', 0.35),
    ):
        with pytest.raises(ParameterError) as e:
            swing_up_config({name: value}, 0.35)
        assert e.value.name == name


def test_control_core_predicts_with_its_catch_law_and_last_effort():
    cfg = controller_config(
        {
            'm_c': 0.411,
            'm_p': 0.078,
            'L': 0.175,
            'law': 'LQR',
            'track_limit': 0.35,
            'rate_hz': 200.0,
            'swing_up': True,
            'swing_up_catch_predict': 2.0,
        }
    )
    core = ControlCore(cfg)
    assert core.predictor.k == tuple(core.catcher.k) and core.predictor.period == 0.005
    x = (0.2, -1.0, 0.0, 0.0)
    core._u = 0.0
    a = core._catch_keeps(x)
    peak0 = core.predictor.peak
    core._u = -10.0  # the effort last applied acts for the first period
    assert core._catch_keeps(x) == a and core.predictor.peak != peak0


OLD_PUMPING = {'swing_up_energy_gain': 5.0, 'swing_up_energy_target': 0.0}
# These rigs pin the features they were written for on the fixed friction compensation of
# the time (the default): with the on-line estimate on (swing_up_friction_adapt 10) seed 0
# #20 is caught, but late (15.5 s), and #11/#21 under the old pumping differ.
FIXED_FRICTION = {'swing_up_friction_adapt': 0.0}


@pytest.mark.parametrize('index', [11, 21])
def test_family_catches_the_old_window_lost_stay_on_the_track(index):
    """Rigs #11 and #21 of the study's draw (seed 0), pumped as before the energy shaping.

    The fixed window took a catch that ran the cart past the 0.35 m track (42-45 cm); by
    prediction the same rigs are caught within 10 s and held with the cart inside 0.30 m.
    """
    case = load_family().sample(22, seed=0)[index]
    runs = {}
    for predict in (0.0, 2.0):
        ctrl, su, _ = st.controller_from(
            None, {**OLD_PUMPING, **FIXED_FRICTION, 'swing_up_catch_predict': predict}
        )
        runs[predict] = st.verdict(st.run_case(case, ctrl, su, 20.0), window=5.0)
    old, new = runs[0.0], runs[2.0]
    assert old['peak_cart_m'] > 0.35 and not old['held'], old
    assert new['caught_in_time'] and new['held'] and new['falls'] == 0, new
    assert new['peak_cart_m'] <= st.CART_GOAL, new
    assert math.isfinite(new['time_to_upright_s'])


@pytest.mark.parametrize('index', [20, 47])
def test_energy_shaping_brings_up_rigs_the_bang_bang_pumping_never_did(index):
    """Rigs #20 and #47 of the draw (seed 0): caught by the energy shaping, never before.

    The old pumping (k_E 5 on the upright energy: bang-bang up to the top) never brought
    them into a catch in 20 s; the default (k_E 0.8, target 0.4: the push eases off near the
    target) has them caught within 10 s and held.
    """
    case = load_family().sample(48, seed=0)[index]
    ctrl, su, _ = st.controller_from(None, {**OLD_PUMPING, **FIXED_FRICTION})
    old = st.verdict(st.run_case(case, ctrl, su, 20.0), window=5.0)
    ctrl, su, _ = st.controller_from(None, FIXED_FRICTION)
    new = st.verdict(st.run_case(case, ctrl, su, 20.0), window=5.0)
    assert old['catch_s'] is None, old
    assert new['caught_in_time'] and new['held'] and new['falls'] == 0, new
    assert new['peak_cart_m'] <= st.CART_GOAL, new


def test_no_prediction_while_a_law_acts_or_in_the_dwell():
    calls = []
    m = SwingUpModes(
        SwingUpConfig(enabled=True, catch_predict=2.0, dwell=0.5), lambda x: calls.append(x) or True
    )
    up = (0.04, -0.3, 0.0, 0.0)
    assert m.update(0.0, up, True) == 'catch' and len(calls) == 1
    for k in range(1, 300):  # catch, then balance: no prediction
        m.update(0.005 * k, up, True)
    assert m.mode == 'balance' and len(calls) == 1
    m.update(2.0, (1.0, 0.0, 0.0, 0.0), True)  # falls past release: swing-up, the dwell
    assert m.mode == 'swing_up'
    m.update(2.2, up, True)
    assert m.mode == 'swing_up' and len(calls) == 1
    m.update(2.5, up, True)  # the dwell is over: judged, caught
    assert m.mode == 'catch' and len(calls) == 2
