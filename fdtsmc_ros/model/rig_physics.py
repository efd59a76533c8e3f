"""The simulated rig's mechanics, stepped in real or simulated time: one model for all.

``sim_node`` and the emulated ODrive behind ``fdtsmc hil`` both step a ``RigPhysics``: the
core plant (``model.plants``, friction included) driven through the core actuator model
(``model.actuator``: transport delay, then a first-order lag), RK4 at a fixed step
(``model.integrate``), between the track's hard stops. Nothing here repeats the plant: a
hard stop's impulse goes through the plant's own input map ``(b1, b2)`` from ``terms()``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
import math
from typing import Any, cast

from fdtsmc_ros.model.actuator import Actuator
from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.model.plants import CartPole, Plant

State = tuple[float, float, float, float]
FRICTION = ('cart_coulomb', 'cart_viscous', 'pole_damping')


def sim_plant(config: Any) -> Plant:
    """A ``control.config.SimConfig``'s plant with its friction (the cart-pole's only).

    ParameterError for friction asked of the TORA.
    """
    from fdtsmc_ros.params.rules import ParameterError

    friction = {n: getattr(config, n) for n in FRICTION}
    plant: Plant = config.plant
    if isinstance(plant, CartPole):
        return replace(plant, **friction)
    for name, value in friction.items():
        if value:
            raise ParameterError(name, '0 for system tora (friction of the cart-pole only)', value)
    return plant


def hard_stop(plant: Plant, x: State, half_length: float) -> State:
    """An inelastic stop at +-half_length: the cart stops dead, the impulse kicks the pole.

    The stop applies an impulse J to the cart; the plant's affine form x2' = f1 + b1 u,
    x4' = f2 + b2 u gives the jumps dx4 = b2 J and dx2 = b1 J, so J = -x4 / b2 stops the
    cart and the pole's rate changes by -b1 x4 / b2. Friction is no impulse: it plays no part.
    """
    x1, x2, x3, x4 = x
    if abs(x3) < half_length:
        return x
    x3 = math.copysign(half_length, x3)
    if x4 * x3 > 0.0:  # moving into the stop
        _, b1, _, b2 = plant.terms(x1, x2, x3, x4)
        x2 -= b1 * x4 / b2
        x4 = 0.0
    return (x1, x2, x3, x4)


def finite(x: State) -> bool:
    return all(math.isfinite(v) for v in x)


class RigPhysics:
    """Plant, actuator and track: ``step(t, u_cmd)`` advances one fixed step ``dt``.

    ``disturbance(t) -> (d1, d2)`` adds the paper's matched disturbances (the sim's); the
    track's stops apply to the cart-pole only (``half_length`` inf: no track). A step whose
    result is not finite (a runaway the actuator limit did not prevent) is not taken: the
    last finite pose is kept at rest, and ``diverged`` counts it for the caller to report.
    ``applied`` is the force acting on the cart over the last step (the actuator's output
    after delay and lag): the plant's truth, not what a bridge reports (``sim.applied``).
    """

    def __init__(
        self,
        plant: Plant,
        dt: float,
        x0: State,
        actuator: Actuator | None = None,
        half_length: float = math.inf,
        disturbance: Callable[[float], tuple[float, float]] | None = None,
    ) -> None:
        self.plant = plant
        self.dt = dt
        self.actuator = actuator or Actuator()
        self.half_length = half_length if isinstance(plant, CartPole) else math.inf
        self.disturbance = disturbance
        self.diverged = 0
        self.applied = 0.0
        self.reset(x0)

    def reset(self, x0: State) -> None:
        """Back to ``x0`` at rest, with no force in the actuator's pipeline."""
        self.x: State = cast(State, tuple(float(v) for v in x0))
        self.actuator.reset(0.0)
        self.applied = 0.0

    def release(self) -> None:
        """Forget the actuator's history (the drive was switched off: no force in flight)."""
        self.actuator.reset(0.0)
        self.applied = 0.0

    def step(self, t: float, u_cmd: float) -> float:
        """Advance over [t, t + dt] with ``u_cmd`` issued at t; the force applied, returned.

        That force is the step's average after the actuator's delay and lag.
        """
        u: float = self.actuator.step(t, u_cmd, self.dt)
        d1, d2 = self.disturbance(t) if self.disturbance is not None else (0.0, 0.0)
        x = rk4_scalar(self.plant.rates, self.x, u, d1, d2, self.dt)
        if self.half_length != math.inf:
            x = hard_stop(self.plant, x, self.half_length)
        if finite(x):
            self.x = x
        else:
            self.diverged += 1
            self.x = (self.x[0], 0.0, self.x[2], 0.0)
        self.applied = u
        return u
