# The capture (seed 000) under dispersed initial conditions, for ARTC and TC with the analytic
# and the MuJoCo contact: target spin rate, initial tether length and gripper attitude and
# rate errors. Success: captured. The per-controller success rates and their Wilson intervals
# say with what probability our model agrees that ARTC does better than TC.
# (Measurement noise and delay join when the sensor models land.)
name: capture_artc_vs_tc
description: capture with dispersed spin, tether length and gripper attitude; ARTC vs TC, both contacts
scenario: ../scenarios/vbar_capture.yaml
samples: 10            # per (controller, contact model)
seed: 2
sampling: random
dispersions:
  controller.name: {dist: grid, values: [artc, tc]}
  tsr.contact.model: {dist: grid, values: [analytic, mujoco]}
  tsr.target.spin_deg_s: {dist: normal, mean: 1.15, std: 0.1}
  tsr.initial.l_m: {dist: uniform, low: 198.0, high: 198.5}
  tsr.initial.psi_deg: {dist: normal, mean: 90.0, std: 2.0}
  tsr.initial.psi_dot_deg_s: {dist: truncated_normal, mean: 5.0, std: 0.5, low: 3.5, high: 6.5}
metrics: [impact_force_peak_N, impulse_total_Ns, psi_error_final_deg, alpha_error_final_deg]
success:
  - {metric: captured, op: "==", value: true}
