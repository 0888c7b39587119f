<!--
  Planar dual-arm free-floating space robot with a rigidly grasped target (tsrsim, docs/model/dual-arm.md-2.2).
  Robot only; scene.xml adds the world. All motion is in the orbital x-y plane (z = orbit normal).
  The target's mass and inertia here are the paper's nominal values; scenarios override them
  when the model is built (tsrsim.systems.dual_arm), never by copying this file.
-->
<mujoco model="dual_arm">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="dual_arm">
      <joint type="hinge" axis="0 0 1" damping="0" armature="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="1" density="0"/>
      <default class="link_visual">
        <geom type="capsule" size="0.03" rgba="0.75 0.75 0.8 1"/>
      </default>
      <default class="joint_torque">
        <motor ctrllimited="false" gear="1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="dual_arm">
      <!-- Planar free base: two slides and a hinge about the orbit normal. -->
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <joint name="base_theta" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="40" diaginertia="44 44 44"/>
      <geom name="base_box" type="box" size="0.3 0.3 0.1" rgba="0.8 0.7 0.3 1"/>
      <site name="base_centroid" pos="0 0 0" size="0.01"/>
      <!-- Video camera (tsrsim render): straight down the orbit normal, following the compound
           system's centre of mass (trackcom keeps its offset from this subtree's CoM at qpos0,
           (1.21, 0.24) m with the nominal target), framing a 1.9 m radius about it. -->
      <camera name="detumble" mode="trackcom" pos="1.21 0.24 4.6" xyaxes="1 0 0 0 1 0" fovy="45"/>

      <!-- Arm a (mission arm): joint 1 at base-frame (0, +0.3) m. -->
      <body name="a_link1" pos="0 0.3 0">
        <joint name="a1"/>
        <inertial pos="0.2 0 0" mass="2.49" diaginertia="0.21 0.21 0.21"/>
        <geom name="a_link1_geom" class="link_visual" fromto="0 0 0 0.4 0 0"/>
        <body name="a_link2" pos="0.4 0 0">
          <joint name="a2"/>
          <inertial pos="0.2 0 0" mass="2.49" diaginertia="0.21 0.21 0.21"/>
          <geom name="a_link2_geom" class="link_visual" fromto="0 0 0 0.4 0 0"/>
          <body name="a_link3" pos="0.4 0 0">
            <joint name="a3"/>
            <inertial pos="0.2 0 0" mass="2.49" diaginertia="0.21 0.21 0.21"/>
            <geom name="a_link3_geom" class="link_visual" fromto="0 0 0 0.4 0 0"/>
            <site name="a_tip" pos="0.4 0 0" size="0.01"/>
            <!-- Target rigidly grasped: centroid b_t = 0.3 m beyond the tip along link 3,
                 body axes aligned with link 3. -->
            <body name="target" pos="0.7 0 0">
              <inertial pos="0 0 0" mass="200" diaginertia="220 220 220"/>
              <geom name="target_box" type="box" size="0.25 0.25 0.25" rgba="0.4 0.5 0.8 0.6"/>
            </body>
          </body>
        </body>
      </body>

      <!-- Arm b (auxiliary arm): joint 1 at base-frame (0, -0.3) m. -->
      <body name="b_link1" pos="0 -0.3 0">
        <joint name="b1"/>
        <inertial pos="0.2 0 0" mass="2.49" diaginertia="0.21 0.21 0.21"/>
        <geom name="b_link1_geom" class="link_visual" fromto="0 0 0 0.4 0 0"/>
        <body name="b_link2" pos="0.4 0 0">
          <joint name="b2"/>
          <inertial pos="0.2 0 0" mass="2.49" diaginertia="0.21 0.21 0.21"/>
          <geom name="b_link2_geom" class="link_visual" fromto="0 0 0 0.4 0 0"/>
          <body name="b_link3" pos="0.4 0 0">
            <joint name="b3"/>
            <inertial pos="0.2 0 0" mass="2.49" diaginertia="0.21 0.21 0.21"/>
            <geom name="b_link3_geom" class="link_visual" fromto="0 0 0 0.4 0 0"/>
            <site name="b_tip" pos="0.4 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- External torque on the base about z (thrusters / CMG), N m. -->
    <motor name="base_torque" class="joint_torque" joint="base_theta"/>
    <!-- Joint torques, N m. -->
    <motor name="tau_a1" class="joint_torque" joint="a1"/>
    <motor name="tau_a2" class="joint_torque" joint="a2"/>
    <motor name="tau_a3" class="joint_torque" joint="a3"/>
    <motor name="tau_b1" class="joint_torque" joint="b1"/>
    <motor name="tau_b2" class="joint_torque" joint="b2"/>
    <motor name="tau_b3" class="joint_torque" joint="b3"/>
  </actuator>
</mujoco>
