"""Parameter rules, written once: core constructors and ROS parameter callbacks both call them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math


class ParameterError(ValueError):
    """A value broke a rule; the message names the parameter, the rule and the value."""

    def __init__(self, name: str, rule: str, value: object) -> None:
        super().__init__(f'{name} must be {rule} (got {value!r})')
        self.name = name
        self.rule = rule
        self.value = value

    def __reduce__(self) -> tuple[type[ParameterError], tuple[str, str, object]]:
        # rebuilt from its three parts: raised in a worker process, it reaches the parent
        # as itself (the default pickling passes only the message, and the pool breaks)
        return (type(self), (self.name, self.rule, self.value))


@dataclass(frozen=True)
class Rule:
    """A named predicate on one finite float."""

    text: str
    ok: Callable[[float], bool]

    def check(self, name: str, value: object) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(name, 'a number', value)
        v = float(value)
        if not math.isfinite(v):
            raise ParameterError(name, 'finite', value)
        if not self.ok(v):
            raise ParameterError(name, self.text, value)
        return v


POSITIVE = Rule('> 0', lambda v: v > 0.0)
NON_NEGATIVE = Rule('>= 0', lambda v: v >= 0.0)
ABOVE_ONE = Rule('> 1', lambda v: v > 1.0)
ONE_TO_TWO = Rule('in (1, 2]', lambda v: 1.0 < v <= 2.0)
OPEN_UNIT = Rule('in (0, 1)', lambda v: 0.0 < v < 1.0)
FINITE = Rule('finite', lambda v: True)


def check_positive(name: str, value: object) -> float:
    return POSITIVE.check(name, value)


def check_rules(values: dict[str, object], rules: dict[str, Rule]) -> None:
    """Check every ruled entry of ``values``; the first violation raises ParameterError."""
    for name, rule in rules.items():
        if name in values:
            rule.check(name, values[name])


def widen_whole_number(value: object, declared: object) -> object:
    """A whole number given for a double parameter, as that double; anything else unchanged.

    ``ros2 param set /fdtsmc_controller lambda1 4`` sends an INTEGER; users type that every
    day (ros2_control takes it), so it is the double 4.0, then range-checked and ruled as
    any other value. A bool is not a number here (``True`` is an int in Python).
    """
    if isinstance(declared, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value
