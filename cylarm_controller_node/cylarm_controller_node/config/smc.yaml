cylarm_controller:
  ros__parameters:
    variant: smc
    joints: [joint1, joint2, joint3]
    gains:
      kp: [7.41, 8.25, 6.66]
      ki: [43.69, 41.12, 48.69]
      kd: [0.2, 0.5, 0.3]
    smc:
      kr: [1.5, 1.5, 1.5]
    switching:
      function: sign
      phi: [0.05, 0.05, 0.05]
    limits:
      effort: [10.0, 10.0, 10.0]
    fuzzy:
      e_scale: [0.2, 0.2, 0.2]
      de_scale: [1.0, 1.0, 1.0]
      kr_scale: [2.0, 2.0, 2.0]
      e_sets: {c: 0.5, sigma_lower: 0.2, sigma_upper: 0.35}
      de_sets: {c: 0.5, sigma_lower: 0.2, sigma_upper: 0.35}
      kr_sets:
        lower: [0.0, 0.2, 0.45, 0.7, 0.9]
        upper: [0.1, 0.3, 0.55, 0.8, 1.0]
    model:
      m: [0.46, 0.32, 0.32]
      J: [0.04624, 0.02545, 0.03616]
    reference:
      kind: paper
      offset: [0.0, 0.0, 0.0]
      amplitude: [0.0, 0.0, 0.0]
      omega: [0.0, 0.0, 0.0]
      phase: [0.0, 0.0, 0.0]
      initial: [0.0, 0.0, 0.0]
      final: [0.0, 0.0, 0.0]
      step_time: [0.0, 0.0, 0.0]
    state_timeout: 0.5
