# -V-bar capture of a spinning 500 kg target by a tethered gripper (the chapter, docs/model/tsr.md).
# The platform sits at the origin of its orbital frame; the tether (198.25 m) points along
# +y (alpha = 90 deg, along-track) toward the target 200 m ahead; Hill forcing acts on every
# body but the target (the chapter's target ignores the orbit).
name: vbar_capture
system: tsr
description: tethered gripper captures a spinning 500 kg target by its handle (-V-bar)
seed: 0
duration_s: 60.0
physics:
  timestep_s: 0.005      # RK4: capture metrics within 2e-4 of 1 ms and 2 ms (docs/decisions/0037-capture-step-and-control-period.md)
  integrator: RK4
control:
  period_s: 0.01         # the chapter does not give one; 100 Hz
controller:
  name: artc             # the chapter's adaptive robust controller (--controller tc | none)
  params: {}
orbit:
  enabled: true
  model: hill
  rate_rad_s: 0.001033
tsr:
  tether:
    n_segments: 20
    joint: hinge         # planar chain (ball: 3-D)
    rho_kg_m: 0.01       # not given by the chapter (docs/model/tsr.md): results are sensitive to it
    radius_m: 0.003
  gripper:               # actual plant (Table 9.1)
    mass_kg: 20.0
    I_z_kg_m2: 0.30
    d_b_m: [0.0, 0.25]
  nominal:               # the controller's model (Table 9.1)
    mass_kg: 25.0
    I_z_kg_m2: 0.36
    d_b_m: [0.0, 0.30]
  target:
    mass_kg: 500.0
    inertia_kg_m2: [40.0, 40.0, 40.0]
    position_m: [0.0, 200.0, 0.0]
    velocity_m_s: [0.0, 0.01, 0.0]
    yaw_deg: 0.0
    spin_deg_s: 1.15
    orbital_forcing: false
  initial:
    l_m: 198.25
    alpha_deg: 90.0
    l_dot_m_s: 0.0
    alpha_dot_deg_s: 0.0
    psi_deg: 90.0        # docs/model/parameters.md: a quarter turn from the capture attitude (docs/decisions/0023-psi-convention-and-initial-attitude.md)
    psi_dot_deg_s: 5.0
  fingers:
    gamma1_start_deg: 120.0
    gamma1_rate_deg_s: -2.0
    gamma1_closed_deg: null   # the model's caging angle
    gamma2_deg: 120.0
    start_s: 20.0        # not given by the chapter; the handle enters the open side at ~36-39 s (docs/decisions/0039-finger-closing-start.md)
  contact:
    model: analytic      # analytic | mujoco (--set tsr.contact.model=mujoco)
    k_N_m: 500.0
    c_N_s_m: 0.0
    friction: 0.0
  actuators:
    tension_min_N: 1.0
    tension_max_N: null
    thrust_max_N: null
    torque_max_N_m: null
log:
  frame_rate_hz: 25.0
