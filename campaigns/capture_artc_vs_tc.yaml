# The capture (the chapter) under dispersed initial conditions, for ARTC and TC with the analytic
# and the MuJoCo contact: target spin rate, the handle's offset across the approach (the
# scenario has no key for the handle's place on the target, so the target itself, and its
# handle with it, is offset along the orbital x axis: tsr.target.position_m[0]), initial
# tether length and gripper attitude and rate errors; every measurement the laws use noisy,
# the tether state and the handle's position and velocity one control period (10 ms) late.
# (Ten times these noise levels left 3 of 24 samples captured, both laws: the capture's
# final-rate test is sensitive to the rate noise.) Success: captured. The per-controller
# success rates and their Wilson intervals say with what probability our model agrees that
# ARTC does better than TC.
name: capture_artc_vs_tc
description: capture with dispersed spin, handle offset, tether length and gripper attitude, noisy and delayed measurements; ARTC vs TC, both contacts
scenario: ../scenarios/vbar_capture.yaml
samples: 25            # per (controller, contact model): 100 runs of 60 s
seed: 2
sampling: random
overrides:             # measurement noise (1 sigma) and delay (docs/model/sensors-and-actuators.md)
  sensors.xi.noise_std: [0.002, 2.0e-5, 5.0e-4]    # l m, alpha rad, psi rad
  sensors.xi.delay_steps: 1
  sensors.xid.noise_std: [0.001, 2.0e-6, 5.0e-4]   # m/s, rad/s, rad/s
  sensors.xid.delay_steps: 1
  sensors.r_handle_O.noise_std: 0.002              # m
  sensors.r_handle_O.delay_steps: 1
  sensors.v_handle_O.noise_std: 5.0e-4             # m/s
  sensors.v_handle_O.delay_steps: 1
  sensors.psi_t.noise_std: 5.0e-4                  # rad
  sensors.psid_t.noise_std: 1.0e-4                 # rad/s
dispersions:
  controller.name: {dist: grid, values: [artc, tc]}
  tsr.contact.model: {dist: grid, values: [analytic, mujoco]}
  tsr.target.spin_deg_s: {dist: normal, mean: 1.15, std: 0.1}
  tsr.target.position_m[0]: {dist: normal, mean: 0.0, std: 0.05}
  tsr.initial.l_m: {dist: uniform, low: 198.0, high: 198.5}
  tsr.initial.psi_deg: {dist: normal, mean: 90.0, std: 2.0}
  tsr.initial.psi_dot_deg_s: {dist: truncated_normal, mean: 5.0, std: 0.5, low: 3.5, high: 6.5}
metrics: [impact_force_peak_N, impulse_total_Ns, psi_error_final_deg, alpha_error_final_deg]
success:
  - {metric: captured, op: "==", value: true}
