# TORA (Section 4.2) in real time, ideal sensing, eps = 0.1, from x0 = [1, 0, pi/6, 0].
/**/cartpole_sim:
  ros__parameters:
    system: tora
    eps: 0.1
    x0: [1.0, 0.0, 0.5235987755982988, 0.0]
    physics_rate_hz: 1000.0
    publish_rate_hz: 1000.0
    quantize: false
    disturbance_bound: 0.0
    hold_until_command: true

/**/fdtsmc_controller:
  ros__parameters:
    system: tora
    law: FDTSMC13
    # Printed TORA FDTSMC13 gains (Section 4.2).
    lambda1: 6.0
    lambda3: 1.0
    lambda4: 1.0
    gamma1: 1.1052631578947367
    gamma3: 1.1052631578947367
    gamma4: 1.4
    K: 1.0
    k1: 0.5
    k2: 0.5
    rho: 0.7142857142857143
    phi1: 1.0
    phi_z: 1.0
    u_max: 40.0
    eps: 0.1
    rate_hz: 500.0
    engage_angle: 3.2
    disengage_angle: 3.2
    track_limit: 100.0

/**/mcap_recorder:
  ros__parameters:
    topics: [joint_states, effort_controller/commands, fdtsmc_controller/status, diagnostics]
