"""The paper reproduced: the CLI end to end, the claims with the shipped sets, determinism."""

from __future__ import annotations

import json
import math

import pytest

from fdtsmc_ros.cli import main as cli
from fdtsmc_ros.control.gains import validate
from fdtsmc_ros.control.presets import PRINTED, TUNED, as_printed, recommended
from fdtsmc_ros.sim.metrics import SETTLE_BAND, metrics
from fdtsmc_ros.studies import figures, reproduce

pytestmark = pytest.mark.slow

ENTRY_KEYS = {
    'param_set',
    'settle_time_s',
    'peak_effort',
    'effort_tv_per_s',
    'final_state',
    'converged',
}
TORA_S = 45.0  # long enough to show settling "to the end" at 30 s


@pytest.fixture(scope='module')
def quick_out(tmp_path_factory):
    out = tmp_path_factory.mktemp('paper')
    assert cli.main(['paper', '--out', str(out), '--quick', '--seed', '1']) == 0
    return out


def _settle_time(t, x, band: float) -> float | None:
    """Written here, not metrics.settle_time: the first time from which |x1|, |x3| <= band."""
    start = None
    for ti, xi in zip(t, x):
        inside = abs(xi[0]) <= band and abs(xi[2]) <= band
        start = (start if start is not None else float(ti)) if inside else None
    return start


def _expected_entry(system: str, law: str, gains, param_set: str) -> dict:
    """The entry recomputed from its own run, the figures from the trajectory directly."""
    r = reproduce.run_case(system, law, gains, reproduce.DURATIONS['quick'][system], seed=1)
    settle = _settle_time(r.t, r.x, SETTLE_BAND)
    return {
        'param_set': param_set,
        'settle_time_s': settle,
        'peak_effort': max(abs(float(u)) for u in r.u),
        'effort_tv_per_s': sum(abs(float(b - a)) for a, b in zip(r.u, r.u[1:]))
        / float(r.t[-1] - r.t[0]),
        'final_state': [float(v) for v in r.x[-1]],
        'converged': settle is not None and all(math.isfinite(float(v)) for v in r.x[-1]),
    }


def _check_entry(e: dict, want: dict) -> None:
    assert set(e) >= ENTRY_KEYS
    assert e['param_set'] == want['param_set'] and e['converged'] is want['converged']
    if want['settle_time_s'] is None:
        assert e['settle_time_s'] is None
    else:  # the same run on this machine: equal to rounding of the sums' order
        assert e['settle_time_s'] == pytest.approx(want['settle_time_s'], abs=1e-9)
    for key in ('peak_effort', 'effort_tv_per_s'):
        assert e[key] == pytest.approx(want[key], rel=1e-9), key
    assert e['final_state'] == pytest.approx(want['final_state'], rel=1e-9, abs=1e-12)


#: The figures' sizes (figures.py: figsize in inches at 90 dpi) and the line colours each
#: must show: the default cycle's first n (one per law plotted), the printed set's grey.
FIGURES = {
    'fig1_surfaces': ((6, 4), 3, False),
    'fig2_cartpole_states': ((10, 7), 5, False),
    'fig3_cartpole_effort_surfaces': ((8, 8), 5, False),
    'fig4_tora_ndtsmc': ((10, 7), 2, False),
    'fig5_tora_fdtsmc12': ((10, 7), 2, True),
    'fig6_tora_fdtsmc13': ((10, 7), 2, True),
}


def _colour_pixels(img, hex_colour: str) -> int:
    """Pixels within 0.05 of a colour in every channel (a 1 px line's core keeps it)."""
    from matplotlib.colors import to_rgb
    import numpy as np

    return int(np.sum(np.all(np.abs(img[:, :, :3] - np.array(to_rgb(hex_colour))) < 0.05, axis=2)))


def test_cli_writes_results_of_the_required_shape(quick_out):
    import matplotlib
    import matplotlib.image

    data = json.loads((quick_out / 'results.json').read_text())
    assert set(data) == {'cartpole', 'tora'}
    assert set(data['cartpole']) == {'NDTSMC', 'FDTSMC12', 'FDTSMC13', 'DSMC', 'LQR'}
    assert {'NDTSMC', 'FDTSMC12', 'FDTSMC13'} <= set(data['tora'])
    for system, laws in data.items():
        for law, e in laws.items():
            label, g = recommended(system, law)
            _check_entry(e, _expected_entry(system, law, g, label))
            if 'as_printed' in e:
                printed = as_printed(system, law)
                _check_entry(e['as_printed'], _expected_entry(system, law, printed, 'printed'))
    # Every tuned FDTSMC set keeps its as-printed result beside it.
    for system, laws in TUNED.items():
        for law in laws:
            assert 'as_printed' in data[system][law]
    assert '| tora | FDTSMC12 |' in (quick_out / 'results.md').read_text()
    cycle = matplotlib.rcParams['axes.prop_cycle'].by_key()['color']
    for name, ((w, h), lines, grey) in FIGURES.items():
        img = matplotlib.image.imread(quick_out / f'{name}.png')
        assert img.shape[:2] == (h * 90, w * 90), (name, img.shape)
        shown = {c: _colour_pixels(img, c) for c in cycle[:lines] + (['0.6'] if grey else [])}
        assert min(shown.values()) >= 100, (name, shown)  # each line drawn, not a blank axes


def test_reruns_give_identical_numbers():
    for system, law, seconds in (('cartpole', 'FDTSMC12', 5.0), ('tora', 'FDTSMC13', 8.0)):
        g = recommended(system, law)[1]
        a = reproduce.run_case(system, law, g, seconds, seed=3)
        b = reproduce.run_case(system, law, g, seconds, seed=3)
        assert (a.x == b.x).all() and (a.u == b.u).all()
        assert reproduce.entry(a, 'tuned') == reproduce.entry(b, 'tuned')


def test_shipped_sets_obey_the_parameter_rules():
    for system, laws in TUNED.items():
        for law, g in laws.items():
            validate(system, law, g)
            # The paper's structure: no z' term; z_max 1 (TORA FDTSMC13: 1.03, README).
            assert g.use_zdot is False and 1.0 <= g.z_max <= 1.03


def _settle(system, law, g, duration, seed=0):
    return metrics(reproduce.run_case(system, law, g, duration, seed))


def test_tora_tuned_fdtsmc_settle_within_30s_and_faster_than_ndtsmc():
    nd = _settle('tora', 'NDTSMC', recommended('tora', 'NDTSMC')[1], TORA_S).settle_time_s
    for law in ('FDTSMC12', 'FDTSMC13'):
        label, g = recommended('tora', law)
        assert label == 'tuned'
        ts = _settle('tora', law, g, TORA_S).settle_time_s
        assert ts is not None and ts < 30.0, (law, ts)
        assert nd is None or ts < nd, (law, ts, nd)


def test_tora_printed_sets_miss_30s():
    """The finding behind the tuned sets: as printed, none settles by 30 s."""
    for law in ('NDTSMC', 'FDTSMC12', 'FDTSMC13'):
        ts = _settle('tora', law, as_printed('tora', law), 40.0).settle_time_s
        assert ts is None or ts > 30.0, (law, ts)


@pytest.mark.parametrize('seed', [0, 1])
def test_cartpole_fdtsmc_faster_than_ndtsmc_within_40N(seed):
    nd = _settle('cartpole', 'NDTSMC', recommended('cartpole', 'NDTSMC')[1], 20.0, seed)
    for law in ('FDTSMC12', 'FDTSMC13'):
        m = _settle('cartpole', law, recommended('cartpole', law)[1], 20.0, seed)
        assert m.peak_effort <= 40.0 + 1e-9
        nd_t = math.inf if nd.settle_time_s is None else nd.settle_time_s
        assert m.settle_time_s is not None and m.settle_time_s < nd_t, (law, seed)


def test_fig1_s1_and_s2_converge_faster_than_s3():
    """Fig. 1's decays against their solutions: closed forms for s2, s3, a quadrature for s1.

    x' = -S(x) from x(0) = 1 (x > 0 throughout), g = 21/19: s3, x' = -x^g, gives
    x^(1-g) = 1 + (g-1) t; s2, x' = -(x + x^g), is Bernoulli: x^(1-g) = 2 e^((g-1) t) - 1;
    s1, x' = -(x^g + 3 x^(7/3)), takes t = int_x^1 dv / (v^g + 3 v^(7/3)) to reach x.
    RK4 at 1 ms on these smooth decays is exact to 1e-9 here.
    """
    from scipy.integrate import quad

    g1, g2, t_end = 21 / 19, 7 / 3, 3.0
    at = {k: figures.surface_decay(k, t_end=t_end)[1][-1] for k in ('s1', 's2', 's3')}
    assert at['s3'] == pytest.approx((1 + (g1 - 1) * t_end) ** (-1 / (g1 - 1)), rel=1e-9)
    assert at['s2'] == pytest.approx(
        (2 * math.exp((g1 - 1) * t_end) - 1) ** (-1 / (g1 - 1)), rel=1e-9
    )
    took, _ = quad(lambda v: 1 / (v**g1 + 3 * v**g2), at['s1'], 1.0, epsabs=1e-12)
    assert took == pytest.approx(t_end, rel=1e-7)
    assert at['s1'] < at['s3'] and at['s2'] < at['s3']


def test_printed_sets_are_the_papers():
    assert PRINTED['tora']['FDTSMC12'].lambda3 == 3 and PRINTED['cartpole']['FDTSMC13'].k1 == 10
