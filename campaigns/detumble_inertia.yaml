# The paper's robustness claim for the detumble as statistics (its Table 4): the target's mass and
# inertia dispersed by 10 % (1 sigma, truncated at +-30 %) around each of the cases A-E, with
# the joint and base torques limited to 10 N m and joint-sensor noise: the angles with an
# encoder-grade white noise (1e-4 rad, 1 sigma), the rates swept over no noise, 1e-4 and
# 5e-4 rad/s (the TDE law differences the measured rates, so rate noise is what it feels).
# Success: the compound system's angular momentum reduced by at least 99 % in 30 s.
name: detumble_inertia
description: detumble of the cases A-E with the target's mass and inertia dispersed, torques limited
scenario: ../scenarios/detumble.yaml
overrides:
  duration_s: 30.0
  dual_arm.torque_limits.base_N_m: 10.0
  dual_arm.torque_limits.joint_N_m: 10.0
  sensors.q.noise_std: 1.0e-4
samples: 8             # per (case, rate-noise level): 120 runs
seed: 1
sampling: lhs
dispersions:
  scenario:
    dist: grid
    values: [../scenarios/detumble_case_a.yaml, ../scenarios/detumble_case_b.yaml,
             ../scenarios/detumble_case_c.yaml, ../scenarios/detumble_case_d.yaml,
             ../scenarios/detumble_case_e.yaml]
  sensors.qd.noise_std: {dist: grid, values: [0.0, 1.0e-4, 5.0e-4]}
  dual_arm.target.mass_kg: {dist: truncated_normal, mean: 1.0, std: 0.1, low: 0.7, high: 1.3, relative: true}
  dual_arm.target.inertia_kg_m2: {dist: truncated_normal, mean: 1.0, std: 0.1, low: 0.7, high: 1.3, relative: true}
metrics: [momentum_reduction, angular_momentum_norm_final, torque_peak.base_torque, base_attitude_error_max]
success:
  - {metric: momentum_reduction, op: ">=", value: 0.99}
