"""The force the CAN bridge reports as applied, for the simulations that stand in for it.

On the rig each JointState sample carries the cart force the drive is being commanded: the
effort sent last while armed, 0 before the first and while disarmed (``can.bridge``'s
``BridgeCore.sample``). ``observer_input: applied`` feeds that report to the observer and
holds the cart integral while it is exactly 0. The scalar simulation, the batch engine and
the swing-up study each hand ``ControlCore.measure`` this report, and ``sim_node`` (rig and
bridge in one) puts it in its samples' effort, so the rule lives here once and a change to
it reaches all four.
"""

from __future__ import annotations

from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt

#: One rollout's force (float) or a stack's (one per rollout).
F = TypeVar('F', float, npt.NDArray[np.float64])


class AppliedForce(Generic[F]):
    """The last command sent, as the bridge reports it over the next sample's interval.

    ``zero`` is what is reported before the first command (0.0, or ``np.zeros(n)`` for a
    stack of n rollouts); ``sent(u, armed)`` records a command, reported from the next sample
    on as ``u`` if the drive was armed when it went out, as ``zero`` if not (a disarmed
    drive applies nothing).
    """

    def __init__(self, zero: F) -> None:
        self._zero: F = zero
        self.value: F = zero

    def sent(self, u: F, armed: bool = True) -> None:
        """Record the command sent at this tick (``armed``: the drive was armed)."""
        self.value = u if armed else self._zero
