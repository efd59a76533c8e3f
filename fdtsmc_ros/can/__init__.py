"""The ROS-free CAN layer: ODrive CANSimple 0.5.x, the host's model of the drive, an emulator.

- `protocol`: frames, enums, checked decode (`FrameError`), bus-load arithmetic.
- `axis_monitor`: one axis as the host sees it (heartbeat, state, error, unwrapped counts).
- `arming`: the arm/disarm sequence as a pure state machine with refusal reasons.
- `rig_units`: counts to cart metres and pole radians, cart force to motor torque.
- `emulator`: a two-axis ODrive with the cart-pole behind it (simulated or real time).
- `pty_hub`, `buses`: a cross-process virtual CAN bus (slcan over ptys) and bus opening.
- `loop_bench`: bridge-shaped load over the hub, for measuring what the transport sustains.
- `bridge`, `bridge_config`: the CAN bridge's watchdogs, arming and bus thread, and its
  parameter table (nodes/can_bridge_node.py is the ROS wrapper). See README.md here.

Nothing here imports rclpy, so all of it runs and is tested without ROS.
"""
