<!-- A free-flying box with one thruster along its x axis (tests/test_third_system.py). No gravity,
     no contact: the only force on the box is the thrust, applied at its centroid. The scenario
     sets the mass, the thrust limit, the time step and the integrator. -->
<mujoco model="box">
  <option timestep="0.01" integrator="RK4" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
    <body name="box" pos="0 0 0">
      <freejoint name="box"/>
      <geom name="box" type="box" size="0.2 0.1 0.1" mass="2.0" rgba="0.8 0.6 0.2 1"/>
      <site name="thruster" pos="0 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="thrust_x" site="thruster" gear="1 0 0 0 0 0" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
