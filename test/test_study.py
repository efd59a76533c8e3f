"""The rig family study: the CLI end to end, and the batch it runs against the scalar core.

The batch is held to the scalar core exactly while the closed loop is not yet chaotic (1 s)
and in distribution over many plants after (test/agreement.py), never one long trajectory.
"""

from __future__ import annotations

from dataclasses import replace
import json

from agreement import ALPHA, mcnemar_p, rank_sum_greater_p, sign_test_p
import numpy as np
import pytest

from fdtsmc_ros.cli import main as cli
from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.model.family import RigCase, load_family
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.sim.metrics import rig_verdict
from fdtsmc_ros.sim.simulate import simulate_rig
from fdtsmc_ros.studies import study
from fdtsmc_ros.studies.batch import rig_rollout
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.slow


def test_cli_quick_prints_the_one_table(tmp_path, capsys):
    assert cli.main(['study', '--out', str(tmp_path), '--quick', '--workers', '1']) == 0
    data = json.loads((tmp_path / 'study.json').read_text())
    assert data['plants'] == study.QUICK_PLANTS and data['seed'] == 0
    labels = list(data['rows'])
    assert labels[0] == 'printed FDTSMC12' and labels[1] == 'printed FDTSMC13'
    assert labels[2].startswith('rig defaults') and labels[3:] == ['NDTSMC', 'LQR']
    for cols in data['rows'].values():
        assert list(cols) == list(study.ESTIMATOR_COLUMNS)
        for s in cols.values():
            assert 0 <= s['tight'] <= s['survived'] <= s['plants'] == study.QUICK_PLANTS
            assert s['pole_counts']['median'] >= 0
    assert set(data['goal']) >= {'all_survive', 'tight_fraction', 'no_fewer_tight_than_lqr'}
    out = capsys.readouterr().out
    assert '| law | rates | survived | tight |' in out and '| LQR | observer |' in out
    assert (tmp_path / 'study_family.png').stat().st_size > 10_000


def _rig_configs():
    """The shipped rig params with each rate estimator, and an LQR.

    The friction adaptation reads the observer's force, so the other two run the fixed
    compensation.
    """
    rig = read_params(config_file('rig'))
    return (
        [
            controller_config({**rig, 'estimator': est, 'friction_adapt': 0.0})
            for est in ('first_difference', 'lowpass')
        ]
        + [controller_config({**rig, 'estimator': 'observer'})]
        + [
            controller_config(
                {
                    **rig,
                    'law': 'LQR',
                    'lqr_q': [100.0, 1.0, 10.0, 1.0],
                    'lqr_r': 0.1,
                    'estimator': 'observer',
                    'friction_coulomb': 0.5,
                    'cart_integral': 0.5,
                }
            )
        ]
    )


@pytest.mark.parametrize('which', range(4))
def test_batched_rig_rollout_is_the_scalar_core_on_the_same_seed(which):
    """Trajectories and efforts agree to rounding over 1 s on family plants (seed 0).

    (np.sin and math.sin may differ in the last bit; the observer's feedback grows that
    to 1e-9 by 2 s, so the long-run check is on the verdict below.)
    """
    cfg = _rig_configs()[which]
    cases = load_family().sample(3, 0)
    b = rig_rollout(cases, [cfg] * 3, 1.0, record=True)
    for i, case in enumerate(cases):
        r = simulate_rig(case, cfg, 1.0)
        np.testing.assert_allclose(b['x'][:, i], r.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b['u'][:, i], r.u, rtol=0, atol=1e-9)


# Plants for the distribution test: seed 1 (seed 0 is the 1 s trajectory test's).
FAMILY_PLANTS, FAMILY_SEED, SECONDS = 32, 1, 20.0
METRICS = ('pole_counts', 'cart_m', 'tv_per_s')


def _nudged(case: RigCase) -> RigCase:
    """The same rig, its pole started 1e-12 rad further: a rounding-sized difference."""
    x0 = list(case.x0)
    x0[0] += 1e-12
    return replace(case, x0=tuple(x0))


def _p_values(batch: dict, scalar: list[dict], nudged: list[dict]) -> dict[str, float]:
    """Batch against scalar, with scalar against its own nudged run as the yardstick."""
    out = {f'{k} flips': mcnemar_p(batch[k], [v[k] for v in scalar]) for k in ('survived', 'tight')}
    for k in METRICS:
        b, s, r = (
            np.asarray(x, float) for x in (batch[k], [v[k] for v in scalar], [v[k] for v in nudged])
        )
        out[f'{k} centred'] = sign_test_p(b - s)
        out[f'{k} spread'] = rank_sum_greater_p(np.abs(b - s), np.abs(r - s))
    return out


def test_batched_and_scalar_verdicts_agree_in_distribution_over_family_plants() -> None:
    """32 family plants, 20 s on the shipped defaults: the two paths as one distribution.

    Over 20 s the batched rollout and the scalar core part at rounding level and then
    follow different count flips, so no single run is compared (the 1 s test above holds
    them to 1e-9 while they still agree). Instead, on every verdict metric: the paired
    differences batch - scalar are centred on 0 (sign test), no larger than those between
    the scalar core and itself started 1e-12 rad apart (rank-sum test against that
    yardstick), and survived/tight flip as often each way (McNemar); each at p >= ALPHA.
    A batch that leaves out the friction compensation's on-line adaptation fails the same tests.
    """
    cfg = _rig_configs()[2]
    cases = load_family().sample(FAMILY_PLANTS, FAMILY_SEED)
    step = cfg.pole_encoder.step
    scalar = [rig_verdict(simulate_rig(c, cfg, SECONDS), step) for c in cases]
    nudged = [rig_verdict(simulate_rig(_nudged(c), cfg, SECONDS), step) for c in cases]
    batch = rig_rollout(cases, [cfg] * len(cases), SECONDS)
    p = _p_values(batch, scalar, nudged)
    assert min(p.values()) >= ALPHA, p
    assert all(batch['survived']) and int(np.sum(batch['tight'])) >= FAMILY_PLANTS - 6
    # The same tests see a real difference: the batch without the compensation's adaptation
    # (a fixed compensation 20 % weaker is one the adaptation makes up: p 0.006 here).
    rig = read_params(config_file('rig'))
    weaker = controller_config({**rig, 'estimator': 'observer', 'friction_adapt': 0.0})
    off = _p_values(rig_rollout(cases, [weaker] * len(cases), SECONDS), scalar, nudged)
    assert min(off.values()) < ALPHA, off
