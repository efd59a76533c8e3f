"""``fdtsmc engage``: the first 100 ms after arming, with the observer fed the applied force or not.

On the rig the controller runs while the drive is still disarmed (an operator holds the pole
up, then calls ``~/arm``). Fed the force it commands, the observer believes a force acts that
does not, its rates drift, and the cart integral winds: on arming the law answers that with
a kick. Fed the force the bridge reports as applied (0 while disarmed, ``observer_input:
applied``) it sees the rig as it is. This runs both on rigs drawn from the family with
``sim.simulate_rig(armed_at=...)`` (held by hand until armed, as the emulator holds it) and
reports, per setting, peak |u| and the cart's excursion over the first 100 ms after arming.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any

import numpy as np

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.model.family import RigCase, load_family

WINDOW_S = 0.1  # after arming
HOLD_S = 2.0  # disarmed, held, with the law running
HELD_ANGLE = 0.01  # rad off upright where the hand holds the pole (about half a degree)
HELD_CART = 0.05  # m off the track's centre where the cart is held
SEED = 0  # the family draw (the package's, ``fdtsmc study``'s)


def engage_transient(
    case: RigCase,
    params: dict[str, Any],
    hold_s: float = HOLD_S,
    window_s: float = WINDOW_S,
    held_angle: float = HELD_ANGLE,
    held_cart: float = HELD_CART,
) -> dict[str, float]:
    """Peak |u| (N), cart excursion and pole angle (m, rad) over ``window_s`` after arming.

    The rig is held at rest with the pole ``held_angle`` off upright, the cart at
    ``held_cart``, until ``hold_s``.
    """
    from dataclasses import replace

    from fdtsmc_ros.sim.simulate import simulate_rig

    cfg = controller_config(params)
    held = replace(case, x0=(held_angle, 0.0, held_cart, 0.0))
    run = simulate_rig(held, cfg, hold_s + window_s + 0.5, armed_at=hold_s)
    after = (run.t >= hold_s - 1e-9) & (run.t <= hold_s + window_s + 1e-9)
    x3 = run.x[after, 2]
    return {
        'peak_u': float(np.max(np.abs(run.u[after]))),
        'cart_excursion_m': float(np.max(np.abs(x3 - x3[0]))),
        'pole_max_rad': float(np.max(np.abs(run.x[after, 0]))),
        'held_u': float(run.u[run.t < hold_s][-1]),  # what the law asked for while held
        'survived': bool(run.meta['survived']),
    }


def study(params: dict[str, Any], plants: int, seed: int = SEED) -> dict[str, Any]:
    """Both observer inputs on ``plants`` rigs: per-rig figures and their distribution."""
    cases = load_family().sample(plants, seed)
    out: dict[str, Any] = {'plants': plants, 'seed': seed, 'hold_s': HOLD_S, 'window_s': WINDOW_S}
    for mode in ('commanded', 'applied'):
        rows = [engage_transient(c, {**params, 'observer_input': mode}) for c in cases]
        out[mode] = {
            'per_rig': rows,
            **{
                f'{k}_{stat}': float(fn([r[k] for r in rows]))
                for k in ('peak_u', 'cart_excursion_m')
                for stat, fn in (('median', np.median), ('worst', np.max))
            },
            'survived': sum(r['survived'] for r in rows),
        }
    a = np.array([r['peak_u'] for r in out['applied']['per_rig']])
    c = np.array([r['peak_u'] for r in out['commanded']['per_rig']])
    out['rigs_lower_peak_applied'] = int(np.sum(a < c))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--params', type=Path, default=None, help='params file (config/rig.yaml)')
    parser.add_argument('--plants', type=int, default=48, help='rigs drawn from the family (48)')
    parser.add_argument('--seed', type=int, default=SEED, help=f'family draw seed ({SEED})')
    parser.add_argument('--json', type=Path, default=None, help='write the figures here')


def run(args: argparse.Namespace) -> int:
    from fdtsmc_ros.params.resources import config_file
    from fdtsmc_ros.studies.tune_family import read_params

    params = read_params(args.params or config_file('rig'))
    res = study(params, args.plants, args.seed)
    for mode in ('commanded', 'applied'):
        r = res[mode]
        print(
            f'observer fed {mode:9s}: peak |u| median {r["peak_u_median"]:.2f} N, worst '
            f'{r["peak_u_worst"]:.2f} N; cart excursion median '
            f'{1e3 * r["cart_excursion_m_median"]:.2f} mm, worst '
            f'{1e3 * r["cart_excursion_m_worst"]:.2f} mm; survived {r["survived"]}/{res["plants"]}'
        )
    print(f'lower peak with the applied force on {res["rigs_lower_peak_applied"]}/{args.plants}')
    if args.json:
        args.json.write_text(json.dumps(res, indent=1) + '\n')
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
