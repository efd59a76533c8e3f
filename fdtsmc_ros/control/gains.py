"""Controller gains and the rules each law puts on them (paper eqs. 9-11, 17, 22, 25-28, 34-36)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from fdtsmc_ros.params.rules import (
    ABOVE_ONE,
    NON_NEGATIVE,
    ONE_TO_TWO,
    OPEN_UNIT,
    POSITIVE,
    ParameterError,
    Rule,
    check_rules,
)

LAWS = ('FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC', 'LQR')
SYSTEMS = ('cartpole', 'tora')


@dataclass(frozen=True)
class Gains:
    """Every gain any law uses; a law reads the ones its surfaces need (see ``rules_for``).

    ``z_max`` scales the intermediate variable, z = z_max sat(sigma / phi_z); the paper's
    structure is z_max = 1. ``use_zdot`` keeps the z' term of eq. (26) by a backward
    difference; the paper's TORA law (eq. 36) drops it.
    """

    lambda1: float = 5.0
    lambda2: float = 1.0
    lambda3: float = 0.5
    lambda4: float = 0.5
    gamma1: float = 21 / 19
    gamma2: float = 7 / 5
    gamma3: float = 21 / 19
    gamma4: float = 7 / 5
    k1: float = 2.0
    k2: float = 5.0
    K: float = 5.0
    rho: float = 5 / 7
    phi1: float = 5.0
    phi_z: float = 10.0
    z_max: float = 1.0
    u_max: float = 40.0
    use_zdot: bool = False
    lqr_q: tuple[float, float, float, float] = (10.0, 1.0, 10.0, 1.0)
    lqr_r: float = 0.1

    def with_values(self, **values: Any) -> Gains:
        return replace(self, **values)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


_COMMON: dict[str, Rule] = {
    'k1': POSITIVE,
    'k2': POSITIVE,
    'K': POSITIVE,
    'rho': OPEN_UNIT,
    'phi1': POSITIVE,
    'phi_z': POSITIVE,
    'z_max': POSITIVE,
    'u_max': POSITIVE,
}

# NDTSMC: s3 (eq. 11) on both subsystems, of either system.
_NDTSMC: dict[str, Rule] = {
    'lambda1': POSITIVE,
    'lambda3': POSITIVE,
    'gamma1': ONE_TO_TWO,
    'gamma3': ONE_TO_TWO,
}
# DSMC, Lo and Kuo (1998), on either system: linear surfaces, 0 < z_u < 1, switching gain only.
_DSMC: dict[str, Rule] = {
    'lambda1': POSITIVE,
    'lambda3': POSITIVE,
    'K': POSITIVE,
    'phi1': POSITIVE,
    'phi_z': POSITIVE,
    'z_max': OPEN_UNIT,
    'u_max': POSITIVE,
    'k1': NON_NEGATIVE,
    'k2': NON_NEGATIVE,
}

# Which gains each (system, law) reads and the rule the paper states for each.
_RULES: dict[tuple[str, str], dict[str, Rule]] = {
    # sigma1 = s1 (eq. 9, 22): gamma1 > 1, 1 < gamma2 <= 2; sigma2 = x4 + l3 sig^g3(x3) + l4 x3.
    ('cartpole', 'FDTSMC12'): {
        'lambda1': POSITIVE,
        'lambda2': POSITIVE,
        'lambda3': POSITIVE,
        'lambda4': POSITIVE,
        'gamma1': ABOVE_ONE,
        'gamma2': ONE_TO_TWO,
        'gamma3': ABOVE_ONE,
    },
    # sigma2 = s3 (eq. 27): 1 < gamma3 <= 2.
    ('cartpole', 'FDTSMC13'): {
        'lambda1': POSITIVE,
        'lambda2': POSITIVE,
        'lambda3': POSITIVE,
        'gamma1': ABOVE_ONE,
        'gamma2': ONE_TO_TWO,
        'gamma3': ONE_TO_TWO,
    },
    ('cartpole', 'NDTSMC'): _NDTSMC,
    ('cartpole', 'DSMC'): _DSMC,
    # sigma1 = x2 + l1 sig^g1(x1) + l2 x1 (s2 shape); sigma2 = s1 on x3 - z (eq. 34).
    ('tora', 'FDTSMC12'): {
        'lambda1': POSITIVE,
        'lambda2': POSITIVE,
        'lambda3': POSITIVE,
        'lambda4': POSITIVE,
        'gamma1': ABOVE_ONE,
        'gamma3': ABOVE_ONE,
        'gamma4': ONE_TO_TWO,
    },
    # sigma1 = s3 (eq. 35).
    ('tora', 'FDTSMC13'): {
        'lambda1': POSITIVE,
        'lambda3': POSITIVE,
        'lambda4': POSITIVE,
        'gamma1': ONE_TO_TWO,
        'gamma3': ABOVE_ONE,
        'gamma4': ONE_TO_TWO,
    },
    ('tora', 'NDTSMC'): _NDTSMC,
    ('tora', 'DSMC'): _DSMC,
}
_LQR_RULES: dict[str, Rule] = {'lqr_r': POSITIVE, 'u_max': POSITIVE}


def rules_for(system: str, law: str) -> dict[str, Rule]:
    """The rules that bind for this system and law."""
    if system not in SYSTEMS:
        raise ParameterError('system', 'one of ' + ', '.join(SYSTEMS), system)
    if law not in LAWS:
        raise ParameterError('law', 'one of ' + ', '.join(LAWS), law)
    if law == 'LQR':
        return dict(_LQR_RULES)
    rules = dict(_COMMON)
    rules.update(_RULES[(system, law)])
    return rules


def validate(system: str, law: str, gains: Gains) -> Gains:
    """Raise ParameterError naming the first gain that breaks its rule; return gains if all hold."""
    values = gains.as_dict()
    check_rules(values, rules_for(system, law))
    if law == 'LQR':
        q = values['lqr_q']
        if len(q) != 4:
            raise ParameterError('lqr_q', 'four weights', q)
        for i, w in enumerate(q):
            NON_NEGATIVE.check(f'lqr_q[{i}]', w)
    if not isinstance(values['use_zdot'], bool):
        raise ParameterError('use_zdot', 'a boolean', values['use_zdot'])
    return gains
