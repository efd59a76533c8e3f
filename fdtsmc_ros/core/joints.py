"""Joint names and their place in the paper's state vector, shared by sim, controller and bridge."""
from __future__ import annotations

CART_JOINT = 'slider_to_cart'   # prismatic, m
POLE_JOINT = 'cart_to_pole'     # revolute, rad
ROTOR_JOINT = 'cart_to_rotor'   # TORA's rotor, rad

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

STATUS_FIELDS = ('stamp', 'sample_stamp', 'x1', 'x2', 'x3', 'x4', 'u', 'sigma1', 'sigma2', 'z',
                 'engaged', 'period_s', 'compute_s', 'sample_age_s')
