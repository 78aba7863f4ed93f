# cylarm_controller parameters for variant t1fsmc, tuned offline by WOA (cylarm_tuner.tune)
# cost 0.1015857891: paper f (Eq. 28), mean over scenarios nominal, 20 s episodes, chattering weight 0; the default set scores 0.1094906598
# seed 3, population 30, iterations 200/200, init defaults, coordinates centred, evaluations 6000
# scenarios nominal, aggregate mean
# reproduce: tune --variant t1fsmc --population 30 --iterations 200 --seed 3 --scenarios nominal --aggregate mean --chattering-weight 0 --duration 20 --init defaults --coordinates centred --out out/campaign/tunes/t1fsmc/seed3.yaml
# date 2026-12-15T21:29:20+00:00
# load with: --ros-args --params-file $(ros2 pkg prefix cylarm_controller_node)/share/cylarm_controller_node/config/t1fsmc.yaml
# campaign: campaign --variants smc,t1fsmc,t2fsmc,t2fsmc-surface --seeds 0,1,2,3,4,5,6,7,8,9 --population 30 --iterations 200 --duration 20 --scenarios nominal --aggregate mean --chattering-weight 0 --coordinates centred --out out/campaign
# installed as t1fsmc: the best of 10 seeds by tuning cost, seed 3 (the tune tunes/t1fsmc/seed3.yaml of the campaign folder)
cylarm_controller:
  ros__parameters:
    variant: t1fsmc
    joints: [joint1, joint2, joint3]
    gains:
      kp: [3.6343262930550697, 3.116014148551251, 1.7116203251828495]
      ki: [23.44003728661862, 30.814316461813153, 39.586190579821604]
      kd: [0.05, 0.05492633819519044, 0.05]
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
      kr_scale: [0.7575021704744678, 1.3327724444347053, 0.7767792321788713]
      e_sets: {c: 0.3679270146623378, sigma_lower: 0.13185600364804692, sigma_upper: 0.20079464738797656}
      de_sets: {c: 0.3857832606135733, sigma_lower: 0.07185443437892525, sigma_upper: 0.31030763935119837}
      kr_sets:
        lower: [0.0, 0.0, 0.25392154108917675, 0.2581828350475429, 0.31686259640581055]
        upper: [0.02824113468150502, 0.1690752902361975, 0.28801172281465615, 0.3092060628825948, 0.7199089405930226]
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
