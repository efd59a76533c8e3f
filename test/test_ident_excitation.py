"""The excitation's bounds: effort within u_max, the cart inside the track, by design and guard."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fdtsmc_ros.ident.excitation import (
    CUTOFF,
    GUARD_END,
    Excitation,
    ExcitationDesign,
)
from fdtsmc_ros.ident.rehearse import rehearse
from fdtsmc_ros.model.family import load_family, realistic_rig

pytestmark = pytest.mark.pure


def test_design_bounds_and_description():
    d = ExcitationDesign(duration=60.0, u_max=5.0, track_limit=0.35)
    f, amp, _ = d.tones()
    assert f.min() >= 0.7 and f.max() <= 12.0 and len(f) >= 20
    desc = d.describe('simulation')
    assert desc['multisine']['peak_n'] <= 0.7 * d.u_max + 1e-9
    assert d.cart_bound() <= 0.5 * d.track_limit + 1e-9
    names = [s['name'] for s in desc['segments']]
    assert names == ['multisine', 'pump', 'free_swing']
    assert desc['segments'][-1]['end_s'] == pytest.approx(60.0)
    json.dumps(desc)  # serialisable as recorded
    with pytest.raises(ValueError, match='u_max'):
        ExcitationDesign(u_max=0.0)


def test_guard_ramps_the_excitation_out_and_cuts_off():
    d = ExcitationDesign(duration=20.0, u_max=5.0, track_limit=0.3)
    exc = Excitation(d)
    # Cart at rest past the guard's end: only the centring PD acts (pulls back inwards).
    u, seg = exc.command(0.37, math.pi, GUARD_END * 0.3 + 0.001)
    kp, _ = d.pd(d.centre_hz)
    assert seg == 'multisine'
    assert u == pytest.approx(-kp * (GUARD_END * 0.3 + 0.001), rel=1e-6)
    u, seg = exc.command(0.38, math.pi, CUTOFF * 0.3 + 0.001)
    assert (u, seg) == (0.0, 'cutoff')
    assert exc.command(0.39, math.nan, 0.0) == (0.0, 'fault')
    assert exc.command(25.0, math.pi, 0.0) == (0.0, 'done')


@pytest.mark.parametrize('which', ['light_frictionless', 'heavy_sticky', 'realistic'])
def test_bounds_hold_over_the_family(which):
    fam = load_family()
    if which == 'realistic':
        case = realistic_rig()
    else:
        heavy = which == 'heavy_sticky'
        high = {
            'm_c': heavy,
            'm_p': not heavy,
            'L': not heavy,
            'cart_coulomb': heavy,
            'cart_viscous': heavy,
            'pole_damping': heavy,
            'delay': True,
            'lag': True,
        }
        case = fam.corner(high, which)
    d = ExcitationDesign(duration=40.0, u_max=5.0, track_limit=0.35)
    rec = rehearse(case, d)
    assert np.max(np.abs(rec.u_cmd)) <= d.u_max + 1e-12
    # Inside the guard's ramp by design: never near the cut-off, let alone the track end.
    assert np.max(np.abs(rec.cart)) < GUARD_END * d.track_limit
    assert np.max(np.abs(rec.pole - math.pi)) < 1.5  # the pole never goes over the top
    # It excites: the cart moves, the pole swings (the pump reaches its target).
    assert np.ptp(rec.cart) > 0.02
    assert np.max(np.abs(rec.pole - math.pi)) > 0.45


def test_after_a_pause_the_excitation_fades_back_in():
    """A re-armed drive gets the centring PD at once and the excitation over RESUME_FADE."""
    from fdtsmc_ros.ident.excitation import RESUME_FADE

    design = ExcitationDesign(duration=60.0)
    exc = Excitation(design)
    full = exc.multisine(5.0)
    assert abs(exc.command(5.0, math.pi, 0.0)[0] - full) < 1e-9
    exc.resume(5.0)
    kp = design.pd(design.centre_hz)[0]
    u, seg = exc.command(5.0, math.pi, 0.05)  # displaced: only the PD pulls back
    assert seg == 'multisine' and u == pytest.approx(-kp * 0.05)
    half = 5.0 + RESUME_FADE / 2  # the cart still there: no rate
    u, _ = exc.command(half, math.pi, 0.05)
    assert u == pytest.approx(0.5 * exc.multisine(half) - kp * 0.05, abs=1e-9)
    later = 5.0 + RESUME_FADE + 0.5
    u, _ = exc.command(later, math.pi, 0.05)
    assert u == pytest.approx(exc.multisine(later) - kp * 0.05, abs=1e-9)


def test_a_family_draw_behind_the_emulator_is_that_draw():
    """ident.emulated's flags, read by the emulator's own parser, give the draw's rig."""
    from fdtsmc_ros.emulator.emulator import build_parser, config_from_args
    from fdtsmc_ros.emulator.emulator_config import RIG_FIELDS, for_case
    from fdtsmc_ros.ident.emulated import case_flags

    case = load_family().sample(1, seed=3)[0]
    cfg = config_from_args(
        build_parser().parse_args(['--interface', 'virtual', '--channel', 'x', *case_flags(case)])
    )
    want = for_case(case, 'draw')
    for name in RIG_FIELDS:  # every field of the rig but its name
        if name != 'case':
            assert getattr(cfg, name) == getattr(want, name), name
