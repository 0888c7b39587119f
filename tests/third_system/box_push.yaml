# The box pushed to x = 1 m by its PD law; the thrust saturates at the start (tests/test_third_system.py).
name: box_push
system: box
description: free-flying box moved 1 m along x by one thruster
duration_s: 4.5
physics:
  timestep_s: 0.01
  integrator: RK4
control:
  period_s: 0.03          # 3 physics steps per control period: the thrust is held between them
controller:
  name: box_pd
  params: {kp: 4.0, kd: 5.0, x_ref: 1.0}
box:
  mass_kg: 2.0
  thrust_limit_N: 1.5
  x0_m: 0.0
  v0_m_s: 0.1
