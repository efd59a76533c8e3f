# FDTSMC13 for the rig: the base file (rig.yaml) with the set `fdtsmc compare` tuned (seed 19, pop 16, 24 generations, then 8 ES rounds).
# Held-out draw (seed 190419): 48/48 survive 60 s, 48 tight (tuned LQR 44); package's draw 48 tight. Precision goals met; recovery against the tuned LQR (time back to tight after the knocks, wins/losses/ties) 3/45/0, goal not met; with `fdtsmc identify --apply`: 48 tight (tuned LQR 44), precision goals met: docs/results/laws.md.
/**/fdtsmc_controller:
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
    observer_force: 0.06778
    observer_input: applied
    velocity_tau: 0.0832
    friction_coulomb: 1.159
    friction_velocity: 0.02
    cart_integral: 0.06293
    pole_cpr: 500
    cart_cpr: 500
    pulley_radius: 0.0125
    engage_angle: 0.1
    disengage_angle: 0.5
    track_limit: 0.35
    stale_periods: 5
    timer: sample
    rt_priority: 10
    friction_adapt: 0.2491
    k1: 26.46
    k2: 9.811e-10
    K: 9.891
    phi1: 20.0
    phi_z: 3.11
    z_max: 1.0
    lambda1: 8.359
    lambda2: 4.359
    gamma1: 1.012
    gamma2: 1.074
    lambda3: 3.633
    gamma3: 1.08
    rho: 0.7567
/**/mcap_recorder:
  ros__parameters:
    topics: [joint_states, effort_controller/commands, fdtsmc_controller/status, diagnostics]
/**/can_bridge:
  ros__parameters: {interface: socketcan, channel: can0, bitrate: 1000000, motor_node: 0, pole_node: 1,
    rate_hz: 500.0, cart_cpr: 500, pole_cpr: 500, pulley_radius: 0.0125, gear_ratio: 1.0, torque_sign: 1,
    pole_sign: 1, pole_zero_angle: 3.141592653589793, torque_limit: 0.3, kt: 0.03062962962962963, current_limit: 10.0,
    vel_limit: 50.0, effort_stale_periods: 25, encoder_timeout: 0.05, heartbeat_timeout: 0.25, confirm_timeout: 0.5,
    track_limit: 0.38, reconnect_period: 0.5, can_log: '', diagnostics_period: 0.5}
