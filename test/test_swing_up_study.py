"""Seeded swing-up runs on rigs of the family, through ControlCore as the node runs it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fdtsmc_ros.control.swing_up_modes import BALANCE, CATCH, MODE_CODE, SWING_UP
from fdtsmc_ros.model.family import load_family, realistic_rig, worst_corner
from fdtsmc_ros.studies import swing_up_study as st

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def configs():
    return st.controller_from(None)


@pytest.fixture(scope='module')
def realistic(configs):
    ctrl, su, _ = configs
    return st.run_case(realistic_rig(), ctrl, su, 20.0)


def test_realistic_rig_from_hanging(realistic, configs):
    ctrl, su, _ = configs
    r, v = realistic, st.verdict(realistic, window=5.0)
    assert v['catch_s'] is not None and v['catch_s'] <= st.CATCH_BY
    assert v['falls'] == 0
    assert v['peak_cart_m'] <= st.CART_GOAL
    assert np.max(np.abs(r['u'])) <= ctrl.gains.u_max
    # Modes in order: wait for rest, swing, catch, then hand over to the rig's law.
    news = [e[2] for e in r['events']]
    assert news[:4] == ['wait_rest', SWING_UP, CATCH, BALANCE]
    # No force before the swing-up starts, and the pole really went from hanging to upright.
    t_swing = next(e[0] for e in r['events'] if e[2] == SWING_UP)
    assert np.all(r['u'][r['t'] < t_swing] == 0.0)
    assert abs(abs(r['x'][0, 0]) - math.pi) < 0.05
    assert np.max(np.abs([math.remainder(a, 2 * math.pi) for a in r['x'][-400:, 0]])) < 0.05


def test_swing_up_keeps_the_cart_in_its_track(realistic, configs):
    _, su, _ = configs
    swinging = realistic['mode'] == MODE_CODE[SWING_UP]
    assert swinging.sum() > 100
    # The brake envelope stops the cart inside the swing-up track (plus one count of slack).
    assert np.max(np.abs(realistic['x'][swinging, 2])) <= su.track_limit + 0.002


def test_runs_are_bit_for_bit_reproducible(configs):
    ctrl, su, _ = configs
    case = load_family().sample(1, seed=7)[0]
    a = st.run_case(case, ctrl, su, 4.0)
    b = st.run_case(case, ctrl, su, 4.0)
    assert np.array_equal(a['u'], b['u']) and np.array_equal(a['x'], b['x'])
    assert a['events'] == b['events']


# Two rigs of the study's draw (seed 0) that it stands up: a regression check of the whole path.
@pytest.mark.parametrize('index', [13, 19])
def test_family_rigs_caught_within_10_s_and_tight(index, configs):
    ctrl, su, _ = configs
    case = load_family().sample(20, seed=0)[index]
    v = st.verdict(st.run_case(case, ctrl, su, 30.0), window=10.0)
    assert v['caught_in_time'], v
    assert v['falls'] == 0 and v['peak_cart_m'] <= st.CART_GOAL, v
    assert v['held'] and v['pole_counts'] <= 2.0 and v['cart_tail_m'] <= 0.03, v
    assert v['tv_per_s'] <= 60.0, v


def test_limits_hold_where_the_swing_up_fails(configs):
    """The family's worst corner: beyond the swing-up's reach, within its limits.

    Every friction, the pivot damping and the delay at their maxima (docs/guides/swing_up.md).
    """
    ctrl, su, _ = configs
    r = st.run_case(worst_corner(), ctrl, su, 15.0)
    v = st.verdict(r, window=3.0)
    assert np.max(np.abs(r['u'])) <= ctrl.gains.u_max
    assert v['peak_cart_m'] <= st.CART_GOAL and v['falls'] == 0, v


def test_outcome_is_the_first_goal_missed():
    good = {
        'ok': False,
        'catch_s': 3.0,
        'falls': 0,
        'caught_in_time': True,
        'held': True,
        'peak_cart_m': 0.25,
        'tight': False,
    }
    assert st.outcome({**good, 'ok': True}) == 'ok'
    assert st.outcome({**good, 'catch_s': None, 'caught_in_time': False}) == 'never caught'
    assert st.outcome({**good, 'falls': 1}) == 'lost'
    assert st.outcome({**good, 'held': False, 'peak_cart_m': 0.45}) == 'lost'
    assert (
        st.outcome({**good, 'catch_s': 14.0, 'caught_in_time': False, 'peak_cart_m': 0.32})
        == 'late'
    )
    assert st.outcome({**good, 'peak_cart_m': 0.31}) == 'beyond 0.30 m'
    assert st.outcome(good) == 'not tight'
    rows = [
        {
            **good,
            'ok': True,
            'time_to_upright_s': 2.0,
            'swings': 1.0,
            'pole_counts': 1.0,
            'cart_tail_m': 0.01,
            'tv_per_s': 30.0,
            'rig': 'a',
            'pivot_accel': 1.0,
        },
        {
            **good,
            'catch_s': None,
            'caught_in_time': False,
            'time_to_upright_s': None,
            'swings': 9.0,
            'pole_counts': 250.0,
            'cart_tail_m': 0.2,
            'tv_per_s': 90.0,
            'rig': 'b',
            'pivot_accel': 3.0,
        },
    ]
    out = st.summary(rows)['outcomes']
    assert out['ok'] == 1 and out['never caught'] == 1 and sum(out.values()) == 2


def test_cli_writes_the_summary(tmp_path, capsys):
    assert st.main(['--n', '1', '--seed', '3', '--duration', '6', '--out', str(tmp_path)]) == 0
    res = json.loads((tmp_path / 'swing_up.json').read_text())
    assert res['summary']['rigs'] == 1 and res['seed'] == 3
    assert 'time to upright' in (tmp_path / 'swing_up.md').read_text()
    assert sum(res['summary']['outcomes'].values()) == 1
    assert 'rigs of the family' in capsys.readouterr().out


def test_cli_bad_input_is_one_line(capsys):
    assert st.main(['--n', '1', '--set', 'swing_up_accel=-1']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'swing_up_accel must be > 0' in err[0]


def test_identifying_the_rig_first_stands_up_a_rig_the_defaults_cannot():
    """Identify, then swing up: what the defaults cannot stand up, the rig's own values do.

    Seed 0 #2 (viscous 2.99 N s/m, pivot 0.0029 N m s): the family-middle friction
    compensation never brings it up; the params `fdtsmc identify` writes for it do.
    """
    case = load_family().sample(48, seed=0)[2]
    base = st.read_params(None)
    ctrl, su, _ = st.controller_from(base)
    before = st.verdict(st.run_case(case, ctrl, su, 20.0), window=5.0)
    assert before['catch_s'] is None, before
    data, ident = st.identified_params(case, base, seed=2)
    p = case.plant
    assert ident['m_c'] == pytest.approx(p.m_c, rel=0.05)
    assert ident['cart_viscous'] == pytest.approx(p.cart_viscous, rel=0.2)
    section = data['/**/fdtsmc_controller']['ros__parameters']  # the base file's key
    assert section['swing_up_friction_viscous'] == pytest.approx(ident['cart_viscous'], abs=1e-4)
    assert section['m_p'] == pytest.approx(ident['m_p'], abs=1e-5)
    ctrl, su, _ = st.controller_from(data)
    r = st.run_case(case, ctrl, su, 20.0)
    after = st.verdict(r, window=5.0)
    assert after['caught_in_time'] and after['falls'] == 0, after
    assert after['peak_cart_m'] <= st.CART_GOAL, after
    assert after['held'] and after['pole_counts'] <= 2.0 and after['cart_tail_m'] <= 0.03, after
    assert np.max(np.abs(r['u'])) <= ctrl.gains.u_max


def test_identification_raises_the_excitation_when_the_pole_stays_unknown():
    """A sticky cart is identified at a higher --u-max, as docs/identification.md says.

    Seed 0 #37 (Coulomb 1.44 N): before the excitation pumped the pole at rest (9607572) the
    pole barely swung at excite's 5 N and the study raised --u-max to 8 N to get m_p, L and
    the pivot; with the pump 5 N identifies them (measured: excite_u_max 5.0). Either way the
    sticky cart must end identified within 5 %.
    """
    case = load_family().sample(48, seed=0)[37]
    data, ident = st.identified_params(case, st.read_params(None), seed=38)
    p = case.plant
    assert ident['excite_u_max'] in (5.0, 8.0) and ident['unidentifiable'] == []
    assert ident['m_p'] == pytest.approx(p.m_p, rel=0.05)
    assert ident['L'] == pytest.approx(p.L, rel=0.05)
    assert data['/**/fdtsmc_controller']['ros__parameters']['m_p'] == pytest.approx(p.m_p, rel=0.05)


@pytest.mark.parametrize(
    'argv', (['--set', 'a=1', '--set', 'b=2'], ['--set', 'a=1', 'b=2'], ['--set', 'a=1 ', 'b=2'])
)
def test_every_set_override_is_kept(argv) -> None:
    """``--set`` repeated kept only the last one (it was nargs='*').

    A grid run with two --set flags silently ran the default for all but the last.
    """
    import argparse

    ap = argparse.ArgumentParser()
    st.add_arguments(ap)
    assert [s.strip() for s in ap.parse_args(argv).set] == ['a=1', 'b=2']
