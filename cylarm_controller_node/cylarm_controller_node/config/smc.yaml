# cylarm_controller parameters for variant smc, tuned offline by WOA (cylarm_tuner.tune)
# cost 0.1015089432: paper f (Eq. 28), mean over scenarios nominal, 20 s episodes, chattering weight 0; the default set scores 0.1100130607
# seed 9, population 30, iterations 200/200, init defaults, coordinates centred, evaluations 6000
# scenarios nominal, aggregate mean
# reproduce: tune --variant smc --population 30 --iterations 200 --seed 9 --scenarios nominal --aggregate mean --chattering-weight 0 --duration 20 --init defaults --coordinates centred --out out/campaign/tunes/smc/seed9.yaml
# date 2026-12-15T21:29:20+00:00
# load with: --ros-args --params-file $(ros2 pkg prefix cylarm_controller_node)/share/cylarm_controller_node/config/smc.yaml
# campaign: campaign --variants smc,t1fsmc,t2fsmc,t2fsmc-surface --seeds 0,1,2,3,4,5,6,7,8,9 --population 30 --iterations 200 --duration 20 --scenarios nominal --aggregate mean --chattering-weight 0 --coordinates centred --out out/campaign
# installed as smc: the best of 10 seeds by tuning cost, seed 9 (the tune tunes/smc/seed9.yaml of the campaign folder)
cylarm_controller:
  ros__parameters:
    variant: smc
    joints: [joint1, joint2, joint3]
    gains:
      kp: [1.0194722310886846, 5.832073840555033, 3.6788514149380678]
      ki: [28.999224220936913, 57.50624778067252, 85.06771380639125]
      kd: [0.05, 0.13102139380096223, 0.05]
    smc:
      kr: [1.5269367414569994, 0.05, 0.05]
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
