# Sensitivity of the capture to the contact parameters: a full-factorial sweep of stiffness and
# damping, the analytic and the MuJoCo contact side by side (ARTC, the nominal initial state).
name: capture_contact_sweep
description: capture over contact stiffness x damping, analytic and MuJoCo contact
scenario: ../scenarios/vbar_capture.yaml
samples: 1
seed: 3
dispersions:
  tsr.contact.model: {dist: grid, values: [analytic, mujoco]}
  tsr.contact.k_N_m: {dist: grid, values: [250.0, 500.0, 1000.0, 2000.0]}
  tsr.contact.c_N_s_m: {dist: grid, values: [0.0, 5.0, 20.0]}
metrics: [impact_force_peak_N, impulse_total_Ns, force_rms_N]
success:
  - {metric: captured, op: "==", value: true}
