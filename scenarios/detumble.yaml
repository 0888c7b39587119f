# Large-inertia detumble (the paper, docs/model/dual-arm.md): the planar dual-arm robot has just grasped a
# 200 kg / 220 kg m^2 target spinning at -0.175234 rad/s and removes the compound system's
# angular momentum. Orbital forces are off, as in the paper (orbit.enabled=true turns them on).
name: detumble
system: dual_arm
description: dual-arm robot detumbles a grasped large-inertia target (nominal case)
seed: 0
duration_s: 30.0
physics:
  timestep_s: 0.005      # the paper's step size
  integrator: RK4
control:
  period_s: 0.005        # L, the TDE delay
controller:
  name: tde_asmc         # the paper's TDE + adaptive sliding mode (--controller tde | none)
  params:
    gain_set: tuned      # "paper": the printed gains (they diverge in our model, docs/decisions/0017-tde-inertia-estimate.md)
    T_d: 15.0            # detumble time of the desired motion, s
orbit:
  enabled: false
  model: hill
  rate_rad_s: 0.001033
dual_arm:
  target:
    mass_kg: 200.0
    inertia_kg_m2: 220.0
    b_t_m: 0.3
  initial:               # Table 3, the state just after the rigid grasp
    base_theta_rad: 0.1752
    base_rate_rad_s: 0.000566
    arm_a_deg: [144.0, -102.0, -34.0]
    arm_a_rate_rad_s: [-0.19894, 0.40194, -0.3788]
    arm_b_deg: [-137.0, 92.0, 43.0]
    arm_b_rate_rad_s: [0.00934, -0.0108, 0.0107]
    zero_linear_momentum: true
  torque_limits:
    base_N_m: null       # the paper applies no limits
    joint_N_m: null
log:
  frame_rate_hz: 25.0   # foxglove.FrameTransforms rate (state is logged every control step)
