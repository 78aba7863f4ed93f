# cylarm_controller parameters for variant t2fsmc, tuned offline by WOA (cylarm_tuner.tune)
# cost 0.1015160848: paper f (Eq. 28), mean over scenarios nominal, 20 s episodes, chattering weight 0; the default set scores 0.1094768461
# seed 6, population 30, iterations 200/200, init defaults, coordinates centred, evaluations 6000
# scenarios nominal, aggregate mean
# reproduce: tune --variant t2fsmc --population 30 --iterations 200 --seed 6 --scenarios nominal --aggregate mean --chattering-weight 0 --duration 20 --init defaults --coordinates centred --out out/campaign/tunes/t2fsmc/seed6.yaml
# date 2026-12-15T21:29:20+00:00
# load with: --ros-args --params-file $(ros2 pkg prefix cylarm_controller_node)/share/cylarm_controller_node/config/ot2fsmc.yaml
# campaign: campaign --variants smc,t1fsmc,t2fsmc,t2fsmc-surface --seeds 0,1,2,3,4,5,6,7,8,9 --population 30 --iterations 200 --duration 20 --scenarios nominal --aggregate mean --chattering-weight 0 --coordinates centred --out out/campaign
# installed as ot2fsmc: the best of 10 seeds by tuning cost, seed 6 (the tune tunes/t2fsmc/seed6.yaml of the campaign folder)
cylarm_controller:
  ros__parameters:
    variant: ot2fsmc
    joints: [joint1, joint2, joint3]
    gains:
      kp: [2.2814196874387545, 5.449877720112207, 3.7283433377824196]
      ki: [39.326457767116736, 54.2855379276972, 86.6857713243295]
      kd: [0.05, 0.05, 0.05]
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
      kr_scale: [0.5856963192973328, 4.418751741028323, 0.1]
      e_sets: {c: 0.35348672735070674, sigma_lower: 0.050000000000000044, sigma_upper: 0.060000000000000046}
      de_sets: {c: 0.050000000000000044, sigma_lower: 0.07071850909132621, sigma_upper: 0.3370706414071302}
      kr_sets:
        lower: [0.0, 0.0, 0.08874216185867567, 0.4836876782028432, 0.5517347774198825]
        upper: [0.0, 0.04099420610230847, 0.4690372273051972, 0.5911756042157104, 0.6085344825122772]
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
