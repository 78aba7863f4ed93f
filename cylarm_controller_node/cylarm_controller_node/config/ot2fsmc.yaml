# cylarm_controller parameters for variant ot2fsmc, tuned offline by WOA (cylarm_tuner.tune)
# cost 0.1021783086: paper f (Eq. 28) + 1e-06 x mean chattering TV, mean over scenarios nominal, 20 s episodes, chattering weight 1e-06; the default set scores 0.1134485203
# seed 0, population 30, iterations 200/200, init defaults, evaluations 6000
# scenarios nominal, aggregate mean
# reproduce: tune --variant ot2fsmc --population 30 --iterations 200 --seed 0 --scenarios nominal --aggregate mean --chattering-weight 1e-06 --duration 20 --init defaults --out cylarm_controller_node/cylarm_controller_node/config/ot2fsmc.yaml
# date 2026-12-14T09:44:49+00:00
# load with: --ros-args --params-file cylarm_controller_node/cylarm_controller_node/config/ot2fsmc.yaml
cylarm_controller:
  ros__parameters:
    variant: ot2fsmc
    joints: [joint1, joint2, joint3]
    gains:
      kp: [3.5797715140495696, 7.232059814467558, 1.216954750446354]
      ki: [10.63299494149772, 71.09851465868694, 25.44895671946942]
      kd: [0.10848058457276727, 0.2005839945480296, 0.05]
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
      kr_scale: [1.302504308807933, 0.1, 0.1]
      e_sets: {c: 0.05, sigma_lower: 0.05, sigma_upper: 0.21479765644936094}
      de_sets: {c: 0.05, sigma_lower: 0.05, sigma_upper: 0.33478121980590997}
      kr_sets:
        lower: [0.0, 0.0, 0.011382993688711799, 0.027491201017380076, 0.49771995342578584]
        upper: [0.0, 0.3655984319957224, 0.3758170347588443, 0.3775936534645008, 0.7149179053197976]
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
