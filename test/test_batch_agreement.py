"""The batch engine (studies.batch.rig_rollout): knocks, and agreement with the scalar core.

Knock scores are checked against the recorded trajectory by an independent computation;
the batch's ticks are held to ``ControlCore`` run one rig at a time while the closed loop
is not yet chaotic (the first second).
"""

from __future__ import annotations

import numpy as np
import pytest

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.model.family import load_family
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.sim.metrics import RIG_GOAL
from fdtsmc_ros.studies.batch import rig_rollout
from fdtsmc_ros.studies.tune_family import read_params

pytestmark = pytest.mark.pure

RATE_CASES = 4


def _rig():
    return controller_config(read_params(config_file('rig')))


def _recover_from_record(x: np.ndarray, k0: int, k1: int, pole_step: float, period: float):
    """Time from step k0 to the first step after which the tight bounds hold up to k1."""
    seg = x[k0:k1]
    loose = (np.abs(seg[:, 0]) > RIG_GOAL['pole_counts'] * pole_step) | (
        np.abs(seg[:, 2]) > RIG_GOAL['cart_m']
    )
    if loose[-1]:
        return np.inf
    idx = np.nonzero(loose)[0]
    return 0.0 if idx.size == 0 else (idx[-1] + 1) * period


def test_knocks_add_the_impulse_to_the_pole_rate_and_score_recovery_from_the_record():
    cfg = _rig()
    cases = load_family().sample(RATE_CASES, 3)
    period = 1.0 / cfg.rate_hz
    imps = np.array([0.5, 1.0, 1.5, 2.0])
    knocks = [(1.0, 0.8), (2.5, imps)]
    plain = rig_rollout(cases, [cfg] * RATE_CASES, 4.0, record=True)
    hit = rig_rollout(cases, [cfg] * RATE_CASES, 4.0, record=True, knocks=knocks)
    k0, k1 = round(1.0 * cfg.rate_hz), round(2.5 * cfg.rate_hz)
    # Identical before the first knock; the knock itself is the impulse on x2 only.
    np.testing.assert_array_equal(hit['x'][:k0], plain['x'][:k0])
    np.testing.assert_array_equal(hit['u'][:k0], plain['u'][:k0])
    d = hit['x'][k0] - plain['x'][k0]
    np.testing.assert_allclose(d, np.tile([0.0, 0.8, 0.0, 0.0], (RATE_CASES, 1)), atol=1e-12)
    assert hit['knock_recover_s'].shape == (RATE_CASES, 2)
    steps = hit['x'].shape[0]
    for i in range(RATE_CASES):
        for j, (a, b) in enumerate(((k0, k1), (k1, steps))):
            alive = bool(hit['knock_survived'][i, j])
            want = _recover_from_record(hit['x'][:, i], a, b, cfg.pole_encoder.step, period)
            got = hit['knock_recover_s'][i, j]
            assert got == (want if alive else np.inf), (i, j, got, want)
            peak = np.max(np.abs(hit['x'][a:b, i, 0]))
            if alive:
                assert hit['knock_peak_pole'][i, j] == peak
    # The small first knock is survived everywhere on the shipped rig params.
    assert np.all(hit['knock_survived'][:, 0])


def test_a_zero_knock_changes_nothing_and_bad_knocks_are_refused():
    cfg = _rig()
    cases = load_family().sample(2, 4)
    a = rig_rollout(cases, [cfg] * 2, 1.0)
    b = rig_rollout(cases, [cfg] * 2, 1.0, knocks=[(0.5, 0.0)])
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(ValueError, match='after the run ends'):
        rig_rollout(cases, [cfg] * 2, 1.0, knocks=[(5.0, 1.0)])
    with pytest.raises(ValueError, match='finite'):
        rig_rollout(cases, [cfg] * 2, 1.0, knocks=[(0.5, np.nan)])


def _agreement_configs():
    """The shipped rig params (FDTSMC13) and the hand-tuned LQR's, per estimator and remedy.

    Each with every rate estimator (the friction adaptation reads the observer's force: off
    with the other two), and remedies that vary per run.
    """
    rig = read_params(config_file('rig'))
    hand = read_params(config_file('rig_lqr_hand'))
    out = [
        controller_config({**base, 'estimator': est, 'friction_adapt': 0.0})
        for base in (rig, hand)
        for est in ('first_difference', 'lowpass')
    ]
    out += [controller_config({**rig, 'estimator': 'observer'}), controller_config(hand)]
    out.append(
        controller_config(
            {**rig, 'observer_disturbance': 5.0, 'friction_coulomb': 0.5, 'cart_integral': 0.5}
        )
    )
    sets = ('FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC')
    for law in sets:
        from fdtsmc_ros.control.presets import recommended

        g = recommended('cartpole', law)[1]
        gains = {k: v for k, v in vars(g).items() if k != 'lqr_q'}
        out.append(controller_config({**rig, 'law': law, **gains, 'u_max': 20.0}))
    zdot = controller_config({**rig, 'law': 'FDTSMC12', 'use_zdot': True})
    out.append(zdot)
    # the observer fed the force the bridge reports applied (the command sent last; 0 first)
    out.append(controller_config({**rig, 'observer_input': 'applied'}))
    return out


AGREEMENT = _agreement_configs()
#: Batch against scalar over 1 s: ulp-level differences only (rad, m, rad/s, m/s; x u_max N).
AGREE = 1e-12


@pytest.mark.parametrize('which', range(len(AGREEMENT)))
def test_the_batch_ticks_the_scalar_core_bit_for_bit_over_the_first_second(which):
    """rig_rollout (ControlCore.stacked) against simulate_rig (ControlCore), seed 0 rigs.

    The two run one code; what may differ is the last bit of an elementwise function (libm's
    sin on a float, numpy's SIMD loop on an array: they differ on some CPUs). A balanced
    loop does not grow such a difference over 1 s, so the bound is AGREE, about 1e4 ulp of
    the state's scale; a logic difference (a reset, a parameter of the wrong run, an
    encoder count taken differently: one count is 3e-3 rad) is millions of times larger.
    """
    from fdtsmc_ros.sim.simulate import simulate_rig

    cfg = AGREEMENT[which]
    cases = load_family().sample(3, 0)
    b = rig_rollout(cases, [cfg] * 3, 1.0, record=True)
    for i, case in enumerate(cases):
        r = simulate_rig(case, cfg, 1.0)
        np.testing.assert_allclose(b['x'][:, i], r.x, rtol=0.0, atol=AGREE)
        np.testing.assert_allclose(b['u'][:, i], r.u, rtol=0.0, atol=AGREE * cfg.gains.u_max)


def test_per_run_parameters_are_each_runs_own():
    """Different velocity_tau, friction and integral per run: each run as if alone."""
    rig = read_params(config_file('rig'))
    cfgs = [
        controller_config(
            {
                **rig,
                'velocity_tau': 0.05 + 0.01 * i,
                'friction_coulomb': 0.3 * i,
                'cart_integral': 0.2 * i,
                'observer_force': 1.0 + i,
            }
        )
        for i in range(3)
    ]
    cases = load_family().sample(3, 2)
    both = rig_rollout(cases, cfgs, 0.5, record=True)
    for i in range(3):  # a SIMD loop over 3 and over 1 may differ in the last bit
        alone = rig_rollout([cases[i]], [cfgs[i]], 0.5, record=True)
        np.testing.assert_allclose(both['x'][:, i], alone['x'][:, 0], rtol=0.0, atol=AGREE)
        np.testing.assert_allclose(
            both['u'][:, i], alone['u'][:, 0], rtol=0.0, atol=AGREE * cfgs[i].gains.u_max
        )


def test_a_batch_shares_its_observer_input():
    from fdtsmc_ros.control.control_core import ControlCore

    rig = read_params(config_file('rig'))
    mixed = [controller_config({**rig, 'observer_input': v}) for v in ('commanded', 'applied')]
    with pytest.raises(ValueError, match='observer input'):
        ControlCore.stacked(mixed)


def test_applied_input_holds_the_integral_while_nothing_is_applied():
    """A stack fed 0 applied on one run holds that run's integral; the other integrates."""
    from fdtsmc_ros.control.control_core import ControlCore

    rig = read_params(config_file('rig'))
    cfg = controller_config({**rig, 'observer_input': 'applied'})
    core = ControlCore.stacked([cfg, cfg])
    engaged = np.ones(2, dtype=bool)
    for k in range(20):
        x = core.measure((k + 1) * 0.005, np.zeros(2), np.full(2, 0.05), np.array([0.0, 1.0]))
        core.act(x, engaged)
    held, integrated = core._integral
    assert held == 0.0
    assert integrated == pytest.approx(20 * 0.05 / cfg.rate_hz, rel=0.2)
