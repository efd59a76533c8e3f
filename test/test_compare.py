"""``fdtsmc compare`` end to end on a tiny family: seeded, the same twice, held-out unseen."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fdtsmc_ros.model.family import load_family
from fdtsmc_ros.studies import compare

pytestmark = pytest.mark.slow

TINY = [
    '--laws', 'LQR', 'FDTSMC13',
    '--pop', '4', '--gens', '1', '--refine', '1',
    '--train-plants', '2', '--train-duration', '3', '--train-window', '1.5',
    '--plants', '3', '--duration', '4',
    '--knocks', '0.5',
    '--train-knocks', '1.0',
    '--catch-rigs', '1', '--catch-duration', '3',
    '--workers', '1',
]  # fmt: skip


def _without_wall_times(res: dict) -> dict:
    res = json.loads(json.dumps(res))
    for k in ('tune_wall_s', 'score_wall_s'):
        res['budget'].pop(k)
    for t in res['tuned'].values():
        t.pop('wall_s')
    return res


def test_compare_is_seeded_and_never_tunes_on_a_scoring_draw(tmp_path, monkeypatch) -> None:
    seen: list[list] = []
    real_tune_all = compare.tune_all

    def spy(laws, base, cases, executor, args):
        seen.append(list(cases))
        return real_tune_all(laws, base, cases, executor, args)

    monkeypatch.setattr(compare, 'tune_all', spy)
    outs = []
    for run in ('a', 'b'):
        assert compare.main([*TINY, '--out', str(tmp_path / run)]) == 0
        outs.append(json.loads((tmp_path / run / 'compare.json').read_text()))
    a, b = outs
    assert _without_wall_times(a) == _without_wall_times(b)
    # tuning saw only the training draw; neither scoring draw shares a rig with it
    family = load_family()
    train = family.sample(2, compare.TRAIN_SEED)
    assert seen[0] == train
    for seed in (compare.HELDOUT_SEED, compare.PACKAGE_SEED):
        scored = family.sample(3, seed)
        assert not {repr(c) for c in scored} & {repr(c) for c in seen[0]}
    assert a['seeds']['train'] == [compare.TRAIN_SEED]
    assert compare.HELDOUT_SEED not in a['seeds']['train']
    # what the page reports is there: both draws, knocks, the catch, paired, convergence
    row = a['table']['FDTSMC13']
    assert set(row) >= {'heldout', 'package', 'catch'}
    assert row['heldout']['plants'] == 3 and 'knocks' in row['heldout']
    assert set(a['paired_vs_lqr']['FDTSMC13']['heldout']) == {
        'tight',
        'ratio',
        'largest_knock',
        'recovery',
    }
    # the per-rig recovery score is the search's: in [0, KNOCK_FELL_COST]
    rec = a['per_rig']['FDTSMC13']['heldout']['recovery']
    assert len(rec) == 3 and all(0.0 <= v <= compare.KNOCK_FELL_COST for v in rec)
    history = a['tuned']['FDTSMC13']['history']
    # evaluations after the start, one generation, the ES's re-score of the DE's best and
    # its one round of 4
    assert [h[0] for h in history] == [4, 8, 9, 13]
    assert all(b[1] <= a[1] for a, b in zip(history, history[1:]))  # both keep the best
    assert a['budget']['evaluations_per_law'] == 13
    assert a['tuned']['FDTSMC13']['cost'] == history[-1][1]
    assert (tmp_path / 'a' / 'laws.md').read_text().startswith('<!-- results')
    assert a['budget']['train_knocks'] == [1.0]
    assert 'knock staircase 1 rad/s' in (tmp_path / 'a' / 'laws.md').read_text()


def test_recovery_cost_on_a_hand_case() -> None:
    """Two sets, one rig, a staircase of three knocks (gap 8 s)."""
    inf = float('inf')
    raw = {
        # set 0: back in 2 s, then 4 s, then survived but never tight again
        # set 1: back in 1 s, then fell at the second (the third never happened)
        'survived': np.array([[[True, True, True]], [[True, False, True]]]),
        'recover_s': np.array([[[2.0, 4.0, inf]], [[1.0, inf, inf]]]),
    }
    got = compare.recovery_cost(raw)
    gap, fell = compare.KNOCK_GAP, compare.KNOCK_FELL_COST
    assert got == pytest.approx([(2.0 / gap + 4.0 / gap + 1.0) / 3, (1.0 / gap + 2 * fell) / 3])
    # recovering faster costs less; surviving costs less than any fall
    assert got[0] < got[1]
    # per rig (what the paired comparison reads): the same means, one per set and rig
    assert compare.recovery_cost(raw, per_rig=True) == pytest.approx(got[:, None])


def test_a_scoring_seed_cannot_be_a_training_seed() -> None:
    with pytest.raises(AssertionError, match='held-out'):
        compare.training_seeds(compare.HELDOUT_SEED)
    with pytest.raises(AssertionError, match="package's draw"):
        compare.training_seeds(compare.PACKAGE_SEED)
