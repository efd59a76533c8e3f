# The portable rig of Section 4.3: Table 1 values, 500 count/rev encoders on both axes.
# The pole hangs at power-on; it is raised by hand and the law engages near upright.
fdtsmc_controller:
  ros__parameters:
    system: cartpole
    law: FDTSMC12
    m_c: 0.411
    m_p: 0.078
    L: 0.175
    g: 9.81
    lambda1: 5.0
    lambda2: 1.0
    lambda3: 0.5
    lambda4: 0.5
    gamma1: 1.1052631578947367
    gamma2: 1.4
    gamma3: 1.1052631578947367
    k1: 2.0
    k2: 5.0
    K: 5.0
    rho: 0.7142857142857143
    phi1: 5.0
    phi_z: 10.0
    u_max: 10.0
    rate_hz: 500.0
    estimator: first_difference
    pole_cpr: 500
    cart_cpr: 500
    pulley_radius: 0.0125
    engage_angle: 0.1
    disengage_angle: 0.5
    track_limit: 0.35
    stale_periods: 5

mcap_recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /fdtsmc_controller/status, /diagnostics]

# The CAN bridge to the rig's two-axis ODrive v3.6 (firmware 0.5.x CANSimple); see
# fdtsmc_ros/can/README.md. `fdtsmc hil` overrides interface and channel (slcan-fast on a pty).
can_bridge:
  ros__parameters:
    interface: socketcan
    channel: can0
    bitrate: 1000000
    motor_node: 0
    pole_node: 1
    rate_hz: 500.0
    cart_cpr: 500
    pole_cpr: 500
    pulley_radius: 0.0125
    gear_ratio: 1.0
    torque_sign: 1
    pole_sign: 1
    pole_zero_angle: 3.141592653589793
    torque_limit: 0.3
    kt: 0.03062962962962963
    current_limit: 10.0
    vel_limit: 50.0
    effort_stale_periods: 25
    encoder_timeout: 0.05
    heartbeat_timeout: 0.25
    confirm_timeout: 0.5
    track_limit: 0.38
    reconnect_period: 0.5
    can_log: ''
    diagnostics_period: 0.5
