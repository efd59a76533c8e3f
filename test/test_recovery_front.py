"""fdtsmc recovery-front: the variants move only what they say, the pairing, the refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.control.laws import MATH_OPS, make_core
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.studies import compare
from fdtsmc_ros.studies import recovery_front as rf
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.pure  # the end-to-end run: test_recovery_front_run.py (slow)


def _sets() -> dict[str, dict]:
    return {
        'LQR': read_params(config_file('rig_lqr')),
        'FDTSMC12': read_params(config_file('rig_fdtsmc12')),
        'FDTSMC13': read_params(config_file('rig_fdtsmc13')),
    }


def _tick(params: dict, x: tuple[float, float, float, float]) -> tuple[float, float]:
    """(u, z) of the law's per-tick core at state x."""
    cfg = controller_config(params)
    core = make_core(MATH_OPS, cfg.plant, cfg.law_name, cfg.gains)
    u, _, _, z = core(*x, 0.0, 1.0 / cfg.rate_hz)
    return float(u), float(z)


def _u(params: dict, x: tuple[float, float, float, float]) -> float:
    return _tick(params, x)[0]


def test_a_lower_z_bound_keeps_the_slope_and_lowers_the_ceiling() -> None:
    base = _sets()['FDTSMC13']
    low = rf.z_bound(base, 0.3)
    assert low['z_max'] == 0.3
    assert low['z_max'] / low['phi_z'] == pytest.approx(base['z_max'] / base['phi_z'], rel=1e-12)
    near = (0.01, 0.0, 0.02, 0.0)  # sigma_s / phi_z well inside the linear band
    assert _u(low, near) == pytest.approx(_u(base, near), rel=1e-9)
    far = (0.0, 0.0, 0.3, 0.5)  # the cart far off and moving: z at the lower bound
    assert abs(_tick(low, far)[1]) == pytest.approx(0.3, rel=1e-12)
    assert abs(_tick(base, far)[1]) > 0.45  # sigma_s / phi_z there: about 0.48


def test_the_cart_term_has_no_slope_at_upright_and_pushes_when_far() -> None:
    base = _sets()['FDTSMC12']
    plus = rf.cart_term(base, 3.0, 1.5)
    assert (plus['lambda3'], plus['gamma3']) == (3.0, 1.5)

    def added(x3: float) -> float:
        x = (0.0, 0.0, x3, 0.0)
        return _u(plus, x) - _u(base, x)

    # the added force scales as |x3|^1.5 (a linear term would scale as |x3|): 100 times
    # closer to upright, 1000 times smaller, so no slope at upright
    ratio = added(1e-6) / added(1e-4)
    assert 0.5e-3 < ratio < 2e-3, ratio
    assert abs(added(0.1)) > 0.3  # and a push when the cart is far off


def test_the_reaching_term_is_sublinear_near_upright() -> None:
    """k2 sig^rho(sigma), rho < 1: 100 times closer, only 100^rho times less force."""
    base = _sets()['FDTSMC13']
    plus = rf.reaching(base, 5.0)
    assert {k for k in plus if plus[k] != base.get(k)} == {'k2'}

    def added(a: float) -> float:
        x = (a, 0.0, 0.0, 0.0)
        return _u(plus, x) - _u(base, x)

    rho = controller_config(base).gains.rho
    assert 0 < rho < 1
    # 0.01^rho = 0.031 if sigma were linear in the pole angle (a linear term: 0.01); the
    # surface's own exponents (gamma > 1) make sigma a little superlinear: 0.028 here
    ratio = added(1e-6) / added(1e-4)
    assert 0.02 < ratio < 0.04, (ratio, 0.01**rho)


def test_variants_are_all_valid_and_start_with_the_reference() -> None:
    v = rf.variants(_sets())
    names = list(v)
    assert names[0] == 'LQR'
    cart_only = [n for n in names if n.startswith('FDTSMC12 + cart') and 'reach' not in n]
    assert len(cart_only) == len(rf.CART_TERMS)
    for law in compare.PAPER_LAWS:
        for k2 in rf.REACHING_K2:
            assert v[f'{law} + reach k2 {k2:g}']['k2'] == k2
    both = v[f'FDTSMC12 + cart 1 sig^1.5 + reach k2 {rf.REACHING_K2[-1]:g}']
    assert (both['lambda3'], both['gamma3'], both['k2']) == (1.0, 1.5, rf.REACHING_K2[-1])
    assert 'FDTSMC13 z_max 0.3' in v and 'FDTSMC13 z_max 1' not in v
    assert v['FDTSMC12 as tuned'] == _sets()['FDTSMC12']


def test_rows_pair_each_rig_with_the_reference() -> None:
    k = len(compare.KNOCKS)
    n = 3
    # set 0: every knock survived, back in 1 s; set 1: falls at the first knock on rig 2
    survived = np.ones((2, n, k), dtype=bool)
    survived[1, 2, :] = False
    recover = np.full((2, n, k), 1.0)
    recover[1, 2, :] = math.inf
    recover[1, 0, :] = 0.5  # faster than set 0 on rig 0
    knocks = {'survived': survived, 'recover_s': recover, 'peak_pole': np.zeros((2, n, k))}
    prec = {
        'tight': np.array([[True, True, False], [True, False, False]]),
        'survived': np.ones((2, n), dtype=bool),
        'pole_counts': np.ones((2, n)),
        'cart_m': np.full((2, n), 0.01),
        'tv_per_s': np.full((2, n), 20.0),
    }
    ref = compare.recovery_cost({kk: v[0] for kk, v in knocks.items()}, per_rig=True)
    r0 = rf.rows(prec, knocks, ref, 0)
    r1 = rf.rows(prec, knocks, ref, 1)
    assert (r0['better'], r0['worse'], r0['tight']) == (0, 0, 2)
    assert (r1['better'], r1['worse'], r1['tight']) == (1, 1, 1)
    assert r1['p'] == pytest.approx(1.0)  # one win, one loss: no evidence either way
    assert r0['recovery_cost'] == pytest.approx(1.0 / compare.KNOCK_GAP)
    assert r1['survive_largest'] == 2 and r1['largest_median'] == max(compare.KNOCKS)
    assert r1['recovery_cost'] == pytest.approx(
        (0.5 / compare.KNOCK_GAP + 1.0 / compare.KNOCK_GAP + compare.KNOCK_FELL_COST) / 3
    )


def test_run_refuses_the_heldout_draw_and_a_file_without_the_sets(tmp_path) -> None:
    good = tmp_path / 'compare.json'
    good.write_text(json.dumps({'sets': _sets()}))
    with pytest.raises(SystemExit, match='held-out draw'):
        rf.main(['--compare', str(good), '--seed', str(compare.HELDOUT_SEED)])
    partial = tmp_path / 'partial.json'
    partial.write_text(json.dumps({'sets': {'LQR': _sets()['LQR']}}))
    with pytest.raises(SystemExit, match='no set for FDTSMC12, FDTSMC13'):
        rf.main(['--compare', str(partial)])
    with pytest.raises(SystemExit, match='cannot read the sets'):
        rf.main(['--compare', str(tmp_path / 'absent.json')])
    with pytest.raises(SystemExit, match='--rigs must be at least 1'):
        rf.main(['--compare', str(good), '--rigs', '0'])
    with pytest.raises(SystemExit, match='every --knocks size must be > 0'):
        rf.main(['--compare', str(good), '--knocks', '1', '0'])
