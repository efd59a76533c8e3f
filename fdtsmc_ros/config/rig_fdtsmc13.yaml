# FDTSMC13 for the rig: the base file (rig.yaml) with the set `fdtsmc compare` tuned (seed 19, pop 12, 8 generations).
# Held-out draw (seed 190419): 48/48 survive 60 s, 32 tight (tuned LQR 43); package's draw 28 tight. Goals not met: docs/results/laws.md.
fdtsmc_controller:
  ros__parameters:
    system: cartpole
    law: FDTSMC13
    m_c: 0.411
    m_p: 0.078
    L: 0.175
    g: 9.81
    lqr_q: [100.0, 1.0, 300.0, 1.0]
    lqr_r: 0.1
    u_max: 10.0
    rate_hz: 200.0
    estimator: observer
    observer_force: 0.5532
    observer_input: applied
    velocity_tau: 0.0832
    friction_coulomb: 0.6272
    friction_velocity: 0.02
    cart_integral: 0.3052
    pole_cpr: 500
    cart_cpr: 500
    pulley_radius: 0.0125
    engage_angle: 0.1
    disengage_angle: 0.5
    track_limit: 0.35
    stale_periods: 5
    timer: sample
    rt_priority: 10
    k1: 60.31
    k2: 3.205e-09
    K: 7.284
    phi1: 12.79
    phi_z: 2.437
    z_max: 1.0
    lambda1: 6.832
    lambda2: 1.357
    gamma1: 1.061
    gamma2: 1.026
    lambda3: 1.569
    gamma3: 1.018
    rho: 0.5651
mcap_recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /fdtsmc_controller/status, /diagnostics]
can_bridge:
  ros__parameters: {interface: socketcan, channel: can0, bitrate: 1000000, motor_node: 0, pole_node: 1,
    rate_hz: 500.0, cart_cpr: 500, pole_cpr: 500, pulley_radius: 0.0125, gear_ratio: 1.0, torque_sign: 1,
    pole_sign: 1, pole_zero_angle: 3.141592653589793, torque_limit: 0.3, kt: 0.03062962962962963, current_limit: 10.0,
    vel_limit: 50.0, effort_stale_periods: 25, encoder_timeout: 0.05, heartbeat_timeout: 0.25, confirm_timeout: 0.5,
    track_limit: 0.38, reconnect_period: 0.5, can_log: '', diagnostics_period: 0.5}
