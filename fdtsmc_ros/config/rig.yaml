# The portable rig of Section 4.3: Table 1 values, 500 count/rev encoders on both axes.
# The pole hangs at power-on; it is raised by hand and the law engages near upright.
/**/fdtsmc_controller:
  ros__parameters:
    system: cartpole
    law: FDTSMC13
    m_c: 0.411
    m_p: 0.078
    L: 0.175
    g: 9.81
    # The paper's FDTSMC13 (eqs. 20-24) with the set `fdtsmc compare` tuned on the rig family
    # (config/rig_family.yaml; docs/results/laws.md): the same values as rig_fdtsmc13.yaml,
    # which the command writes (test_shipped_params holds the two equal). Rates from the state
    # observer fed by counts and the applied effort, Coulomb friction compensation adapted on
    # line, a weak cart integral. Why this law and not LQR: docs/design/decisions.md.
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
    lqr_q: [100.0, 1.0, 300.0, 1.0]   # unused by FDTSMC13; kept equal to rig_fdtsmc13.yaml
    lqr_r: 0.1
    u_max: 10.0
    rate_hz: 200.0
    estimator: observer
    observer_force: 0.06778
    # the observer is fed the force the bridge reports applied (0 while disarmed), so a law
    # that runs before arming does not wind it up with a force that never acted; a hand that
    # holds the pole still is left to answer on arming (docs/design/control.md)
    observer_input: applied
    velocity_tau: 0.0832   # seeds the observer's first rates (and the lowpass estimator)
    friction_coulomb: 1.159
    friction_adapt: 0.2491
    friction_velocity: 0.02
    cart_integral: 0.06293
    pole_cpr: 500
    cart_cpr: 500
    pulley_radius: 0.0125
    engage_angle: 0.1
    disengage_angle: 0.5
    track_limit: 0.35
    stale_periods: 5
    # Each tick on the first bridge sample after a 5 ms instant (docs/design/control.md): the
    # command follows the encoder reply by two DDS hops and a step, not by up to a period.
    timer: sample
    rt_priority: 10     # SCHED_FIFO where permitted (CAP_SYS_NICE); a warning otherwise

/**/mcap_recorder:
  ros__parameters:
    topics: [joint_states, effort_controller/commands, fdtsmc_controller/status, diagnostics]

# The CAN bridge to the rig's two-axis ODrive v3.6 (firmware 0.5.x CANSimple); see README,
# "The CAN bridge and the real rig". `fdtsmc hil` overrides interface and channel (slcan-fast
# on a pty).
/**/can_bridge:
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
