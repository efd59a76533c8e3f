"""The controller's parameter table as properties: in bounds accepted, else refused by name.

How a value reaches the controller (nodes/controller_node.py): a whole number given for a
double is widened first (``widen_whole_number``, the pre-set callback); rclpy then refuses
a change of type and a value outside the descriptor's range, which the node builds from
each Param's [low, high] (rclpy's part, not pure: not here); then ``_validate`` builds the
whole configuration with ``controller_config`` and refuses the set on its ParameterError,
as the params file at start is. This module checks that pure part:

- every number a parameter's rule admits, inside its table range, is accepted;
- every number its rule does not admit (NaN and infinities too) is refused, and so is
  anything that is not a number, with a ParameterError whose message names it;
- the rig remedies (``EXTRA_NAMES``) are range-checked by controller_config itself, so
  for them the table's [low, high] is part of the rule.

The admitted set is read from each rule's text ('> 0', 'in (0, pi)', ...), not from its
predicate, and narrowed by the cross-parameter rules the descriptions state (the catch
window inside the release one, a swing-up track inside track_limit, engage inside
disengage) against the other parameters' defaults.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import re

from hypothesis import assume, given, settings
from hypothesis import strategies as st
import pytest

from fdtsmc_ros.control.config import (
    CONTROLLER_PARAMS,
    DEFAULTS,
    EXTRA_NAMES,
    OBSERVER_INPUTS,
    TIMERS,
    ControllerConfig,
    controller_config,
)
from fdtsmc_ros.control.estimators import ESTIMATORS
from fdtsmc_ros.control.gains import LAWS, SYSTEMS
from fdtsmc_ros.params.rules import ParameterError, widen_whole_number

pytestmark = pytest.mark.pure

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True, database=None)
TABLE = {p.name: p for p in CONTROLLER_PARAMS}
D = DEFAULTS

# The rule each number parameter is checked by: its Param.rule where the table gives one;
# the remedies' '>= 0' with their range; the plant, rate and safety windows, '> 0'.
RULE_TEXT: dict[str, str] = {p.name: p.rule.text for p in CONTROLLER_PARAMS if p.rule}
RULE_TEXT.update(dict.fromkeys(EXTRA_NAMES, '>= 0'))
RULE_TEXT.update(
    dict.fromkeys(
        (
            'rate_hz',
            'm_c',
            'm_p',
            'L',
            'g',
            'pulley_radius',
            'engage_angle',
            'disengage_angle',
            'track_limit',
        ),
        '> 0',
    )
)
RULE_TEXT['velocity_tau'] = '>= 0'
NUMBERS = sorted(RULE_TEXT)

# Cross-parameter rules the descriptions state, against the defaults of the others.
CROSS: dict[str, tuple[Callable[[float], bool], tuple[float, ...]]] = {
    'swing_up_catch_angle': (
        lambda v: D['swing_up_balance_angle'] <= v < D['swing_up_release_angle'],
        (D['swing_up_balance_angle'], D['swing_up_release_angle']),
    ),
    'swing_up_release_angle': (
        lambda v: v > D['swing_up_catch_angle'],
        (D['swing_up_catch_angle'],),
    ),
    'swing_up_balance_angle': (
        lambda v: v <= D['swing_up_catch_angle'],
        (D['swing_up_catch_angle'],),
    ),
    'swing_up_track_limit': (lambda v: v < D['track_limit'], (D['track_limit'],)),
    'swing_up_catch_track': (lambda v: v < D['track_limit'], (D['track_limit'],)),
    'engage_angle': (lambda v: v <= D['disengage_angle'], (D['disengage_angle'],)),
    'disengage_angle': (lambda v: v >= D['engage_angle'], (D['engage_angle'],)),
    'track_limit': (
        lambda v: v > max(D['swing_up_track_limit'], D['swing_up_catch_track']),
        (D['swing_up_track_limit'], D['swing_up_catch_track']),
    ),
}


def _bound(text: str) -> float:
    return math.pi if text == 'pi' else float(text)


def interval(text: str) -> tuple[float, bool, float, bool]:
    """(low, low open, high, high open) of a rule's text: '> 0', '>= 0', 'in (1, 2]'."""
    m = re.fullmatch(r'(>=?) (\S+)', text)
    if m:
        return _bound(m[2]), m[1] == '>', math.inf, True
    m = re.fullmatch(r'in ([\[(])(\S+), (\S+)([\])])', text)
    assert m, f'a rule text this test cannot read: {text!r}'
    return _bound(m[2]), m[1] == '(', _bound(m[3]), m[4] == ')'


def admits(name: str, v: float) -> bool:
    """Whether the rule's text (and, for the remedies, the table range) admits ``v``."""
    lo, lo_open, hi, hi_open = interval(RULE_TEXT[name])
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if name in EXTRA_NAMES:
        ok = ok and TABLE[name].low <= v <= TABLE[name].high
    return ok


def in_table_range(name: str, v: float) -> bool:
    p = TABLE[name]
    return (p.low is None or v >= p.low) and (p.high is None or v <= p.high)


def edges(name: str) -> list[float]:
    """The values either side of every bound that applies to ``name``."""
    lo, _, hi, _ = interval(RULE_TEXT[name])
    bounds = [lo, hi, TABLE[name].low, TABLE[name].high, *CROSS.get(name, (None, ()))[1]]
    out = []
    for b in bounds:
        if b is not None and math.isfinite(b):
            out += [b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf)]
    return out


def underflows(name: str, v: float) -> bool:
    """Whether m_p L^2 is 0.0 in floats with this value (both rules only say '> 0')."""
    m_p, length = (v, D['L']) if name == 'm_p' else (D['m_p'], v) if name == 'L' else (1, 1)
    return m_p * length * length == 0.0


def values_for(name: str) -> st.SearchStrategy[object]:
    return st.one_of(
        st.sampled_from(edges(name)),  # half the draws at a bound
        st.one_of(
            st.floats(),  # NaN and infinities included
            st.floats(-1e3, 1e3),
            st.integers(-(1 << 63), (1 << 63) - 1),  # rclpy's INTEGER, widened for a double
            st.integers(-3, 12),
        ),
    )


def _base(name: str) -> dict[str, object]:
    # friction_adapt > 0 needs the observer estimator (its description): set it for that one
    return {'estimator': 'observer'} if name == 'friction_adapt' else {}


def carried(config: ControllerConfig, name: str) -> float:
    """Where the configuration keeps a parameter's value."""
    if name.startswith('swing_up_'):
        return getattr(config.swing_up, name.removeprefix('swing_up_'))
    if name in ('m_c', 'm_p', 'L', 'g'):
        return getattr(config.plant, name)
    if name in ('engage_angle', 'disengage_angle', 'track_limit'):
        return getattr(config.safety, name)
    if name == 'pulley_radius':
        return config.cart_encoder.scale
    return getattr(config, name)  # rate_hz, velocity_tau and the remedies


def _refused(values: dict[str, object]) -> ParameterError:
    with pytest.raises(ParameterError) as info:
        controller_config(values)
    return info.value


@pytest.mark.parametrize('name', NUMBERS)
@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(data=st.data())
def test_a_number_is_accepted_exactly_when_its_rule_and_range_admit_it(
    name: str, data: st.DataObject
) -> None:
    given_value = data.draw(values_for(name))
    value = widen_whole_number(given_value, D[name])  # what the node's pre-set callback does
    v = float(value)
    cross = CROSS.get(name, (lambda _: True, ()))[0]
    if admits(name, v):
        # Out of the table's range, rclpy refuses before controller_config is asked.
        assume(in_table_range(name, v))
        assume(not underflows(name, v))  # a crash: test_a_pole_..._is_not_a_crash
        values = {**_base(name), name: value}
        if not cross(v):
            assert name in str(_refused(values))  # the relation names both
            return
        assert carried(controller_config(values), name) == v  # as given, not clamped
    else:
        err = _refused({**_base(name), name: value})
        assert err.name == name and str(err).startswith(f'{name} must be '), str(err)


NOT_NUMBERS = st.one_of(
    st.text(max_size=6),
    st.none(),
    st.booleans(),  # a bool is not a number here, though Python's True is an int
    st.lists(st.floats(allow_nan=False), max_size=3),
)


@SETTINGS
@given(st.sampled_from(NUMBERS), NOT_NUMBERS)
def test_anything_but_a_number_is_refused_naming_the_parameter(name: str, value: object) -> None:
    err = _refused({**_base(name), name: widen_whole_number(value, D[name])})
    assert err.name == name and str(err).startswith(f'{name} must be '), str(err)


# The integers controller_config checks itself: 'an integer >= 1' and 'an integer >= 0'.
INTEGERS = {'stale_periods': 1, 'spin_us': 0}


@SETTINGS
@given(
    st.sampled_from(sorted(INTEGERS)),
    st.one_of(st.integers(-5, 12_000), st.floats(), st.booleans(), st.text(max_size=3)),
)
def test_an_integer_parameter_takes_whole_numbers_in_range_only(name: str, value: object) -> None:
    whole = isinstance(value, int) and not isinstance(value, bool)
    if whole and value >= INTEGERS[name]:
        assume(in_table_range(name, value))
        assert controller_config({name: value}) is not None
    else:
        err = _refused({name: value})
        assert err.name == name and 'an integer' in err.rule, str(err)


FLAGS = ('swing_up', 'swing_up_friction_handover')
CHOICES = {
    'system': SYSTEMS,
    'law': LAWS,
    'estimator': ESTIMATORS,
    'timer': TIMERS,
    'observer_input': OBSERVER_INPUTS,
}


@SETTINGS
@given(
    st.sampled_from([*FLAGS, *CHOICES]),
    st.one_of(
        st.sampled_from([*SYSTEMS, *LAWS, *ESTIMATORS, *TIMERS, *OBSERVER_INPUTS]),
        st.text(max_size=12),
        st.integers(-2, 2),
        st.none(),
        st.booleans(),
    ),
)
def test_a_flag_or_a_choice_takes_its_values_only(name: str, value: object) -> None:
    if name in FLAGS:
        if isinstance(value, bool):
            assert controller_config({name: value}) is not None
            return
        err = _refused({name: value})
        assert (err.name, err.rule) == (name, 'true or false'), str(err)
        return
    options = CHOICES[name]
    assume(name != 'law' or value not in options)  # a law's own gain rules: test_gains
    if isinstance(value, str) and value in options:
        assert controller_config({name: value}) is not None
    else:
        err = _refused({name: value})
        assert err.name == name and err.rule == 'one of ' + ', '.join(options), str(err)


@pytest.mark.xfail(
    strict=True,
    raises=ZeroDivisionError,
    reason='a pole mass or half-length so small that m_p L^2 underflows to 0.0 passes its '
    "'> 0' rule and CartPole divides by it: ZeroDivisionError, which the controller's "
    '_validate does not catch (ParameterError, TypeError, ValueError), so a set_parameters '
    'of L 1e-200 (no range in the table) ends the node instead of being refused',
)
@pytest.mark.parametrize('name, value', [('L', 1e-200), ('m_p', 5e-324)])
def test_a_pole_too_small_for_floats_is_refused_not_a_crash(name: str, value: float) -> None:
    try:
        controller_config({name: value})
    except ParameterError as err:
        assert err.name == name
