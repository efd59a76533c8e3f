"""The swing-up's parameters: one table (``SWING_UP_PARAMS``) in the style of CONTROLLER_PARAMS.

Every entry is a ``control.config.Param`` whose name starts with ``swing_up``; core.config
appends the table to CONTROLLER_PARAMS, so each entry is a declared, live-tunable node
parameter. ``swing_up_config(values)`` turns a flat dict (any subset; the rest default)
into a checked ``SwingUpConfig`` and raises ParameterError on the first broken rule, the
same way ``controller_config`` does, so a params file and a live change are refused alike.
``track_limit`` and ``u_max`` are the controller's own (the bridge's track and the law's
effort limit): the swing-up's track must leave room to brake before that track limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from fdtsmc_ros.params.rules import NON_NEGATIVE, POSITIVE, ParameterError, Rule
from fdtsmc_ros.params.table import Param

PI = 3.141592653589793
ANGLE = Rule('in (0, pi)', lambda v: 0.0 < v < PI)

SWING_UP_PARAMS: tuple[Param, ...] = (
    Param(
        'swing_up',
        False,
        'stand the pole up from hanging by energy pumping, then hand over '
        'to the law (false: the law engages inside engage_angle as before)',
    ),
    Param(
        'swing_up_energy_gain',
        0.8,
        'energy pumping gain k_E: cart acceleration k_E g '
        '(E_ref - E)/(m_p g L) in the pumping direction, before its limit (> 0)',
        0.0,
        100.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_energy_target',
        0.4,
        'pole energy to pump to, relative to upright at rest '
        'in units of m_p g L (0: exactly the upright energy; in [-0.5, 0.5])',
        -0.5,
        0.5,
        rule=Rule('in [-0.5, 0.5]', lambda v: -0.5 <= v <= 0.5),
    ),
    Param(
        'swing_up_energy_adapt',
        1.0,
        'target adaptation (>= 0; 0: off): a swing whose apex '
        'falls short of the catch window raises the target by this times the shortfall, a pass '
        'over the top too fast to catch lowers it by this times the excess',
        0.0,
        10.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_energy_boost',
        0.3,
        'most the adaptation may move the target, m_p g L (>= 0)',
        0.0,
        2.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_accel',
        6.0,
        'limit on the pumping acceleration of the cart, m/s^2 (> 0)',
        0.0,
        100.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_sign_band',
        0.3,
        'pumping direction sat(x2 cos x1 / band): band in rad/s '
        '(> 0; smaller is closer to bang-bang)',
        0.0,
        100.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_rate_tau',
        0.02,
        "low-pass time constant of the swing-up's own rates "
        '(first differences of the counts), s (>= 0; the balancing law keeps its estimator)',
        0.0,
        1.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_cart_gain',
        6.0,
        'cart centring stiffness k_x during swing-up, 1/s^2 (>= 0)',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_cart_damping',
        3.0,
        'cart centring damping k_v during swing-up, 1/s (>= 0)',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_friction_coulomb',
        0.75,
        'Coulomb friction the swing-up adds to its force '
        'in the direction the cart moves, N (>= 0; the family spans 0-1.5)',
        0.0,
        20.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_friction_viscous',
        1.5,
        'viscous friction the swing-up adds, N s/m (>= 0)',
        0.0,
        50.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_friction_adapt',
        0.0,
        'on-line friction estimate while the swing-up and the catch law act (>= 0; 0: off, '
        'the fixed swing_up_friction_* above): the rate, 1/s, of a normalised gradient on the '
        "cart row's force residual that starts from swing_up_friction_coulomb and _viscous "
        'and moves both compensations',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_friction_handover',
        True,
        "at the hand-over to BALANCE the on-line Coulomb estimate becomes the balancing law's "
        'Coulomb compensation in place of friction_coulomb (with friction_adapt > 0 it is '
        "that adaptation's start either way)",
    ),
    Param(
        'swing_up_friction_coulomb_max',
        2.0,
        "the on-line estimate's bound on the Coulomb friction, N (> 0; at least "
        'swing_up_friction_coulomb when the estimate is on)',
        0.0,
        20.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_friction_viscous_max',
        4.0,
        "the on-line estimate's bound on the viscous friction, N s/m (> 0; at least "
        'swing_up_friction_viscous when the estimate is on)',
        0.0,
        50.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_track_limit',
        0.25,
        'swing-up track: the cart is braked so that it stops '
        'inside +-this, m (> 0, below track_limit)',
        0.0,
        10.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_brake_accel',
        6.0,
        'deceleration the brake envelope assumes, m/s^2 (> 0; '
        'below what u_max gives on the heaviest cart)',
        0.0,
        1000.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_brake_delay',
        0.012,
        'dead time the brake envelope allows for (control '
        'period, transport delay, estimator), s (>= 0)',
        0.0,
        1.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_catch_angle',
        0.3,
        'hand over to the law when |pole angle| <= this, rad',
        0.0,
        PI,
        rule=ANGLE,
    ),
    Param(
        'swing_up_catch_rate',
        3.0,
        '... and |pole rate| <= this, rad/s (> 0)',
        0.0,
        1000.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_catch_cart',
        0.1,
        '... and the cart not more than this out on the side the '
        'pole leans to, m (> 0): room for the catch law to move under it',
        0.0,
        10.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_catch_cart_rate',
        0.5,
        '... and |cart rate| <= this, m/s (> 0): a pole that '
        'comes up with the cart racing goes round again rather than into a lost catch',
        0.0,
        100.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_catch_predict',
        2.0,
        'catch by prediction: run the catch law on the '
        'nominal model for up to this long from each pass near upright and catch only if it '
        'keeps the pole and the cart inside swing_up_catch_track, s (>= 0; 0: the fixed window '
        'of swing_up_catch_cart and swing_up_catch_cart_rate)',
        0.0,
        10.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_catch_track',
        0.24,
        'catch by prediction: the predicted cart must stay '
        'inside +-this, m (> 0, below track_limit)',
        0.0,
        10.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_catch_q',
        (100.0, 1.0, 50.0, 5.0),
        'the catch law (LQR on the nominal model, '
        "the swing-up's rates) state weights [q1, q2, q3, q4] (>= 0)",
    ),
    Param(
        'swing_up_catch_r',
        0.1,
        "the catch law's effort weight (> 0)",
        0.0,
        1000.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_release_angle',
        0.8,
        'back to swing-up when |pole angle| > this while the '
        'law acts, rad (> catch angle: the hysteresis)',
        0.0,
        PI,
        rule=ANGLE,
    ),
    Param(
        'swing_up_balance_angle',
        0.05,
        'hand-over: |pole angle| <= this (and the three '
        'below) for swing_up_hold seconds turns CATCH into BALANCE, rad',
        0.0,
        PI,
        rule=ANGLE,
    ),
    Param(
        'swing_up_balance_rate',
        1.5,
        '... with |pole rate| <= this, rad/s',
        0.0,
        1000.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_balance_cart',
        0.1,
        '... with |cart position| <= this, m',
        0.0,
        10.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_balance_cart_rate',
        0.2,
        '... and |cart rate| <= this, m/s',
        0.0,
        100.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_hold',
        1.0,
        'time inside swing_up_balance_angle that confirms a catch, s',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_dwell',
        0.5,
        'least time in swing-up after a fall-back before the next '
        'catch, s (>= 0): no chatter between modes',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_rest_angle',
        0.1,
        'arming: the pole must hang within this of straight down, rad',
        0.0,
        PI,
        rule=ANGLE,
    ),
    Param(
        'swing_up_rest_rate',
        1.5,
        'arming: ... with |pole rate| <= this, rad/s',
        0.0,
        1000.0,
        rule=POSITIVE,
    ),
    Param(
        'swing_up_rest_time',
        0.5,
        'arming: ... for this long before the first push, s',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_resume',
        1.0,
        'a sensing gap (stale joint states) shorter than this, s, resumes the swing-up '
        'where it stopped; a longer one, a disarm or the track limit waits for rest again '
        '(0: always)',
        0.0,
        1000.0,
        rule=NON_NEGATIVE,
    ),
    Param(
        'swing_up_start_cart',
        0.05,
        'arming: |cart position| <= this before the first push, m',
        0.0,
        10.0,
        rule=POSITIVE,
    ),
)
SWING_UP_NAMES = tuple(p.name for p in SWING_UP_PARAMS)
SWING_UP_DEFAULTS = {p.name: p.default for p in SWING_UP_PARAMS}


@dataclass(frozen=True)
class SwingUpConfig:
    """Checked swing-up settings; each default and rule is SWING_UP_PARAMS' (one table)."""

    enabled: bool = SWING_UP_DEFAULTS['swing_up']
    energy_gain: float = SWING_UP_DEFAULTS['swing_up_energy_gain']
    energy_target: float = SWING_UP_DEFAULTS['swing_up_energy_target']
    energy_adapt: float = SWING_UP_DEFAULTS['swing_up_energy_adapt']
    energy_boost: float = SWING_UP_DEFAULTS['swing_up_energy_boost']
    accel: float = SWING_UP_DEFAULTS['swing_up_accel']
    sign_band: float = SWING_UP_DEFAULTS['swing_up_sign_band']
    rate_tau: float = SWING_UP_DEFAULTS['swing_up_rate_tau']
    cart_gain: float = SWING_UP_DEFAULTS['swing_up_cart_gain']
    cart_damping: float = SWING_UP_DEFAULTS['swing_up_cart_damping']
    friction_coulomb: float = SWING_UP_DEFAULTS['swing_up_friction_coulomb']
    friction_viscous: float = SWING_UP_DEFAULTS['swing_up_friction_viscous']
    friction_adapt: float = SWING_UP_DEFAULTS['swing_up_friction_adapt']
    friction_handover: bool = SWING_UP_DEFAULTS['swing_up_friction_handover']
    friction_coulomb_max: float = SWING_UP_DEFAULTS['swing_up_friction_coulomb_max']
    friction_viscous_max: float = SWING_UP_DEFAULTS['swing_up_friction_viscous_max']
    track_limit: float = SWING_UP_DEFAULTS['swing_up_track_limit']
    brake_accel: float = SWING_UP_DEFAULTS['swing_up_brake_accel']
    brake_delay: float = SWING_UP_DEFAULTS['swing_up_brake_delay']
    catch_angle: float = SWING_UP_DEFAULTS['swing_up_catch_angle']
    catch_rate: float = SWING_UP_DEFAULTS['swing_up_catch_rate']
    catch_cart: float = SWING_UP_DEFAULTS['swing_up_catch_cart']
    catch_cart_rate: float = SWING_UP_DEFAULTS['swing_up_catch_cart_rate']
    catch_predict: float = SWING_UP_DEFAULTS['swing_up_catch_predict']
    catch_track: float = SWING_UP_DEFAULTS['swing_up_catch_track']
    catch_q: tuple[float, float, float, float] = SWING_UP_DEFAULTS['swing_up_catch_q']
    catch_r: float = SWING_UP_DEFAULTS['swing_up_catch_r']
    release_angle: float = SWING_UP_DEFAULTS['swing_up_release_angle']
    balance_angle: float = SWING_UP_DEFAULTS['swing_up_balance_angle']
    balance_rate: float = SWING_UP_DEFAULTS['swing_up_balance_rate']
    balance_cart: float = SWING_UP_DEFAULTS['swing_up_balance_cart']
    balance_cart_rate: float = SWING_UP_DEFAULTS['swing_up_balance_cart_rate']
    hold: float = SWING_UP_DEFAULTS['swing_up_hold']
    dwell: float = SWING_UP_DEFAULTS['swing_up_dwell']
    rest_angle: float = SWING_UP_DEFAULTS['swing_up_rest_angle']
    rest_rate: float = SWING_UP_DEFAULTS['swing_up_rest_rate']
    rest_time: float = SWING_UP_DEFAULTS['swing_up_rest_time']
    resume: float = SWING_UP_DEFAULTS['swing_up_resume']
    start_cart: float = SWING_UP_DEFAULTS['swing_up_start_cart']


_RULES: dict[str, Rule] = {p.name: p.rule for p in SWING_UP_PARAMS if p.rule is not None}


def swing_up_config(values: dict[str, Any], track_limit: float | None = None) -> SwingUpConfig:
    """Validate swing-up values (unknown ``swing_up*`` names refused; others ignored).

    ``track_limit`` is the controller's (the bridge's) track; the swing-up track must lie
    inside it. ParameterError names the first broken rule.
    """
    unknown = sorted(k for k in values if k.startswith('swing_up') and k not in SWING_UP_NAMES)
    if unknown:
        raise ParameterError(unknown[0], 'a known parameter', values[unknown[0]])
    v = dict(SWING_UP_DEFAULTS)
    v.update({k: values[k] for k in values if k in SWING_UP_NAMES})
    for flag in ('swing_up', 'swing_up_friction_handover'):
        if not isinstance(v[flag], bool):
            raise ParameterError(flag, 'true or false', v[flag])
    checked: dict[str, Any] = {name: rule.check(name, v[name]) for name, rule in _RULES.items()}
    q = v['swing_up_catch_q']
    # rclpy hands a double array over as array('d') (a parameter set, ros2 param load)
    if isinstance(q, (str, bytes)) or not isinstance(q, Sequence) or len(q) != 4:
        raise ParameterError('swing_up_catch_q', 'four numbers >= 0', q)
    q = list(q)
    checked['swing_up_catch_q'] = tuple(NON_NEGATIVE.check('swing_up_catch_q', a) for a in q)
    if checked['swing_up_release_angle'] <= checked['swing_up_catch_angle']:
        raise ParameterError(
            'swing_up_release_angle',
            f'> swing_up_catch_angle ({checked["swing_up_catch_angle"]:g})',
            v['swing_up_release_angle'],
        )
    if checked['swing_up_balance_angle'] > checked['swing_up_catch_angle']:
        raise ParameterError(
            'swing_up_balance_angle',
            f'<= swing_up_catch_angle ({checked["swing_up_catch_angle"]:g})',
            v['swing_up_balance_angle'],
        )
    if checked['swing_up_friction_adapt'] > 0.0:
        # the estimate starts from the fixed compensation: it must lie inside the bound
        for kind in ('coulomb', 'viscous'):
            start, bound = f'swing_up_friction_{kind}', f'swing_up_friction_{kind}_max'
            if checked[start] > checked[bound]:
                raise ParameterError(
                    start,
                    f'at most {bound} ({checked[bound]:g}) while swing_up_friction_adapt > 0',
                    v[start],
                )
    if track_limit is not None and checked['swing_up_track_limit'] >= track_limit:
        raise ParameterError(
            'swing_up_track_limit', f'< track_limit ({track_limit:g})', v['swing_up_track_limit']
        )
    if track_limit is not None and checked['swing_up_catch_track'] >= track_limit:
        raise ParameterError(
            'swing_up_catch_track', f'< track_limit ({track_limit:g})', v['swing_up_catch_track']
        )
    checked['swing_up_friction_handover'] = v['swing_up_friction_handover']
    return SwingUpConfig(
        enabled=v['swing_up'],
        **{n.removeprefix('swing_up_'): checked[n] for n in SWING_UP_NAMES[1:]},
    )
