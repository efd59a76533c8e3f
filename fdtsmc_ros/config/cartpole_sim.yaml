# The paper's cart-pole case (Section 4.1) in real time, seen through 500 count/rev encoders.
# ros2 run fdtsmc_ros sim_node --ros-args --params-file config/cartpole_sim.yaml (same for
# controller_node, recorder_node); each node reads its own section.
/**/cartpole_sim:
  ros__parameters:
    system: cartpole
    m_c: 1.0
    m_p: 0.05
    L: 0.5
    g: 9.81
    x0: [-0.5235987755982988, 0.0, 0.0, 0.0]
    physics_rate_hz: 1000.0
    publish_rate_hz: 1000.0
    quantize: true
    pole_cpr: 500
    cart_cpr: 500
    pulley_radius: 0.0125
    centred: false
    disturbance_bound: 0.0873
    disturbance_seed: 1
    command_timeout: 0.05
    hold_until_command: true
    # The paper's plant is ideal: no friction, a perfect actuator (docs/guides/simulation.md; the
    # demo's default rig case sets these from core.family.realistic_rig()).
    cart_coulomb: 0.0
    cart_viscous: 0.0
    pole_damping: 0.0
    actuation_delay: 0.0
    actuation_lag: 0.0
    force_limit: 200.0

/**/fdtsmc_controller:
  ros__parameters:
    system: cartpole
    law: FDTSMC12
    # Printed FDTSMC12 gains (Section 4.1).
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
    u_max: 40.0
    rate_hz: 500.0
    estimator: first_difference
    m_c: 1.0
    m_p: 0.05
    L: 0.5
    pole_cpr: 500
    cart_cpr: 500
    pulley_radius: 0.0125
    engage_angle: 0.6
    disengage_angle: 1.2
    track_limit: 5.0
    stale_periods: 10

/**/mcap_recorder:
  ros__parameters:
    topics: [joint_states, effort_controller/commands, fdtsmc_controller/status, diagnostics,
             cartpole_sim/ground_truth]
