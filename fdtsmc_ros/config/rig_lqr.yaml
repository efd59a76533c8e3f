# LQR for the rig, tuned by `fdtsmc compare` alike with the paper's laws (seed 19, pop 16,
# 24 generations, then 8 ES rounds; the set as it was scored, rounded to 4 digits): the base
# file (rig_lqr_hand.yaml) with the tuned lqr_q, observer force and friction remedies.
# Held-out draw (seed 190419): 48/48 survive 60 s, 44 tight; package's draw 47 tight. Against
# rig_lqr_hand.yaml (the hand-tuned LQR) on the same 48 rigs: back to tight after a knock sooner on 48,
# a larger largest knock survived on 42: docs/results/laws.md, rows "LQR".
/**/fdtsmc_controller:
  ros__parameters:
    system: cartpole
    law: LQR
    m_c: 0.411
    m_p: 0.078
    L: 0.175
    g: 9.81
    lqr_q: [11.7, 0.1, 2265.0, 0.3113]
    lqr_r: 0.1
    u_max: 10.0
    rate_hz: 200.0
    estimator: observer
    observer_force: 0.1108
    # the observer is fed the force the bridge reports applied (0 while disarmed), so a law
    # that runs before arming does not wind it up with a force that never acted; a hand that
    # holds the pole still is left to answer on arming (docs/design/control.md)
    observer_input: applied
    velocity_tau: 0.0832   # seeds the observer's first rates (and the lowpass estimator)
    friction_coulomb: 1.293
    friction_velocity: 0.02
    cart_integral: 0.0
    friction_adapt: 0.1901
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
