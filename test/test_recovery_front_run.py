"""fdtsmc recovery-front end to end on one rig, one knock and a short precision run (slow)."""

from __future__ import annotations

import json

import pytest
from test_recovery_front import _sets

from fdtsmc_ros.studies import compare
from fdtsmc_ros.studies import recovery_front as rf

pytestmark = pytest.mark.slow


def test_the_command_end_to_end_on_one_rig(tmp_path, capsys) -> None:
    """Every variant scored; the reference paired with itself ties on every rig."""
    src = tmp_path / 'compare.json'
    src.write_text(json.dumps({'sets': _sets()}))
    out = tmp_path / 'front.json'
    argv = ['--compare', str(src), '--rigs', '1', '--seed', '3', '--out', str(out)]
    assert rf.main([*argv, '--duration', '4', '--knocks', '1.5']) == 0
    res = json.loads(out.read_text())
    assert (res['seed'], res['rigs']) == (3, 1)
    assert list(res['sets']) == list(rf.variants(_sets()))
    lqr = res['sets']['LQR']
    assert (lqr['better'], lqr['worse']) == (0, 0)
    for r in res['sets'].values():
        assert 0 <= r['tight'] <= r['survived'] <= 1
        assert r['better'] + r['worse'] <= 1
        assert 0.0 <= r['recovery_cost'] <= compare.KNOCK_FELL_COST
    printed = capsys.readouterr().out
    assert '| FDTSMC12 + cart 2 sig^1.3 |' in printed
    assert '1 rigs of the family, seed 3; knocks 1.5 rad/s' in printed
    assert set(lqr['back_median_s']) == {'1.5'}
