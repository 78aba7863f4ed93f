# cylarm_controller parameters for variant ot2fsmc, tuned offline by WOA (cylarm_tuner.tune)
# cost 0.1034265909: paper f (Eq. 28), mean over scenarios nominal, 20 s episodes, chattering weight 0; the default set scores 0.1094768461
# seed 0, population 30, iterations 200/200, init defaults, evaluations 6000
# scenarios nominal, aggregate mean
# reproduce: tune --variant ot2fsmc --population 30 --iterations 200 --seed 0 --scenarios nominal --aggregate mean --chattering-weight 0 --duration 20 --init defaults --out cylarm_controller_node/cylarm_controller_node/config/ot2fsmc.yaml
# date 2026-12-14T09:28:53+00:00
# load with: --ros-args --params-file cylarm_controller_node/cylarm_controller_node/config/ot2fsmc.yaml
cylarm_controller:
  ros__parameters:
    variant: ot2fsmc
    joints: [joint1, joint2, joint3]
    gains:
      kp: [16.355270190432613, 10.813560588236967, 30.0]
      ki: [66.6784693274777, 100.0, 76.72310271963144]
      kd: [2.0, 0.5014231209298582, 2.0]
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
      kr_scale: [5.0, 0.1753593598402306, 5.0]
      e_sets: {c: 0.26488239043516376, sigma_lower: 0.2568070227700959, sigma_upper: 0.47752611557104857}
      de_sets: {c: 0.22430109664409154, sigma_lower: 0.28364068846358126, sigma_upper: 0.6}
      kr_sets:
        lower: [0.03680649888501175, 1.0, 1.0, 1.0, 1.0]
        upper: [0.17283113667301045, 1.0, 1.0, 1.0, 1.0]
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
