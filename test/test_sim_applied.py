"""sim.applied: the force the bridge reports as applied, the one rule the simulations share."""

from __future__ import annotations

import numpy as np
import pytest

from fdtsmc_ros.sim.applied import AppliedForce

pytestmark = pytest.mark.pure


def test_zero_before_the_first_command_then_the_last_sent() -> None:
    a = AppliedForce(0.0)
    assert a.value == 0.0
    a.sent(1.5)
    assert a.value == 1.5
    a.sent(-0.25)
    assert a.value == -0.25


def test_a_command_sent_while_disarmed_is_reported_as_nothing_applied() -> None:
    a = AppliedForce(0.0)
    a.sent(3.0, armed=False)
    assert a.value == 0.0
    a.sent(2.0, armed=True)
    assert a.value == 2.0
    a.sent(4.0, armed=False)  # disarmed again: the drive applies nothing
    assert a.value == 0.0


def test_a_stack_reports_one_force_per_rollout() -> None:
    a = AppliedForce(np.zeros(3))
    np.testing.assert_array_equal(a.value, [0.0, 0.0, 0.0])
    u = np.array([1.0, -2.0, 0.5])
    a.sent(u)
    np.testing.assert_array_equal(a.value, u)
    a.sent(2 * u, armed=False)
    np.testing.assert_array_equal(a.value, [0.0, 0.0, 0.0])
