"""Joint names and their place in the paper's state vector, shared by sim, controller and bridge."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

CART_JOINT = 'slider_to_cart'  # prismatic, m
POLE_JOINT = 'cart_to_pole'  # revolute, rad
ROTOR_JOINT = 'cart_to_rotor'  # TORA's rotor, rad

# (joint giving x1, joint giving x3) for each system.
STATE_JOINTS = {
    'cartpole': (POLE_JOINT, CART_JOINT),
    'tora': (CART_JOINT, ROTOR_JOINT),
}

# Order of joints in published JointState messages.
PUBLISHED_JOINTS = {
    'cartpole': (CART_JOINT, POLE_JOINT),
    'tora': (CART_JOINT, ROTOR_JOINT),
}

# The joint the effort command drives (one entry in Float64MultiArray, ros2_control order).
ACTUATED_JOINT = {'cartpole': CART_JOINT, 'tora': ROTOR_JOINT}

# The controller's status row. ``engaged``: the supervisor allows effort (with swing-up on,
# sensing fresh and the cart inside the track; the mode logic decides the rest). ``mode``:
# the swing-up's mode (core.swing_up_modes.MODE_CODE: 0 disarmed, 1 wait_rest, 2 swing_up,
# 3 catch, 4 balance; NaN with swing-up off) and ``energy`` the pole's energy in m_p g L,
# zero upright at rest (NaN with swing-up off). New fields go at the end.
STATUS_FIELDS = (
    'stamp',
    'sample_stamp',
    'x1',
    'x2',
    'x3',
    'x4',
    'u',
    'sigma1',
    'sigma2',
    'z',
    'engaged',
    'period_s',
    'compute_s',
    'sample_age_s',
    'mode',
    'energy',
)
# Rows recorded before ``mode`` and ``energy`` existed (bags/cartpole_sim, bags/hil_rig) hold
# only these; readers take them as the leading part of a row.
STATUS_FIELDS_BEFORE_SWING_UP = STATUS_FIELDS[:14]
# A field's column in the status row (read-only): ``row[STATUS_INDEX['u']]``.
STATUS_INDEX: Mapping[str, int] = MappingProxyType(
    {name: i for i, name in enumerate(STATUS_FIELDS)}
)
