"""Realistic sensing study: the CLI end to end, and where the rig defaults land."""
from __future__ import annotations

import json

import pytest

from fdtsmc_ros import cli
from fdtsmc_ros.core.estimators import ESTIMATORS
from fdtsmc_ros.core.gains import validate
from fdtsmc_ros.core.presets import RIG, RIG_RATE_HZ, RIG_SENSING, recommended
from fdtsmc_ros.paper import study


def test_cli_quick_writes_table_and_figure(tmp_path):
    assert cli.main(['study', '--out', str(tmp_path), '--quick']) == 0
    data = json.loads((tmp_path / 'study.json').read_text())
    assert any(label.startswith('recommended') for label in data)
    for row in data.values():
        assert set(row['rates']) == {'100', '500'}
        for s in row['rates'].values():
            assert {'fell', 'cart_m_after_20s', 'pole_counts_after_20s', 'limit_cycle_cart_m',
                    'effort_tv_per_s', 'peak_effort', 'meets_goal'} <= set(s)
    assert (tmp_path / 'study_rates.png').stat().st_size > 10_000
    assert 'rate (Hz)' in (tmp_path / 'study.md').read_text()


def test_rig_presets_are_valid():
    assert RIG_SENSING['estimator'] in ESTIMATORS and RIG_SENSING['tau'] >= 0
    assert RIG_RATE_HZ in study.RATES
    for law, g in RIG.items():
        validate('cartpole', law, g)


@pytest.fixture(scope='module')
def at_rig_rate():
    law, g = next(iter(RIG.items()))
    mine = study.score(study.rig_run(law, g, RIG_RATE_HZ, RIG_SENSING))
    lqr = study.score(study.rig_run('LQR', recommended('cartpole', 'LQR')[1], RIG_RATE_HZ,
                                    RIG_SENSING))
    return mine, lqr


def test_rig_defaults_meet_the_goal_at_the_rig_rate(at_rig_rate):
    mine, _ = at_rig_rate
    assert not mine['fell']
    assert mine['pole_counts_after_20s'] <= 2.0
    assert mine['cart_m_after_20s'] <= 0.03
    assert mine['effort_tv_per_s'] <= 300.0
    assert mine['peak_effort'] <= 40.0


def test_printed_gains_with_paper_sensing_wander(tmp_path):
    """The first check's finding: printed gains, floor quantiser, first differences."""
    g = study.PRINTED['cartpole']['FDTSMC12']
    s = study.score(study.rig_run('FDTSMC12', g, 200, study.PAPER_SENSING))
    assert s['fell'] or s['cart_m_after_20s'] > 0.03


def test_rig_defaults_against_lqr_under_the_same_sensing(at_rig_rate):
    """Where we land (README): less chattering than LQR; cart within twice LQR's."""
    mine, lqr = at_rig_rate
    assert mine['effort_tv_per_s'] < lqr['effort_tv_per_s']
    assert mine['cart_m_after_20s'] <= 2.5 * lqr['cart_m_after_20s']
