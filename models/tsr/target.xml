<!--
  Capture target of the tethered-space-robot scenario (tsrsim, docs/model/tsr.md-1.2; the chapter, section 9.3).
  Target only; tsrsim.systems.tsr_model attaches it to the world, with the scenario's mass, inertia,
  position and yaw. Body frame = the target's centroid; the handle t1t2 is parallel to the target
  z axis through the target-frame point (0.08, -1) m.
  Class names are unique across models/tsr/*.xml (the files are attached without name prefix).
-->
<mujoco model="tsr_target">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="target">
      <geom contype="0" conaffinity="0" density="0"/>
      <site size="0.01" group="4" rgba="0.9 0.2 0.2 1"/>
      <default class="target_visual">
        <geom group="1" rgba="0.55 0.6 0.7 1"/>
      </default>
      <!-- Contact surface t1t2. contype/conaffinity are switched by the builder
           (mujoco_contact): 2/1 collide with the gripper's "contact" class (1/2) only. -->
      <default class="handle">
        <geom type="cylinder" contype="2" conaffinity="1" condim="1" group="2" rgba="0.95 0.65 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="target" childclass="target">
      <freejoint name="target_free"/>
      <!-- The chapter: 500 kg, I_z = 40 kg m^2; I_x = I_y = 40 (docs/model/tsr.md). -->
      <inertial pos="0 0 0" mass="500" diaginertia="40 40 40"/>
      <!-- A uniform cube of 500 kg with I = 40 kg m^2 has side sqrt(6 I / m) = 0.693 m. -->
      <geom name="target_body" class="target_visual" type="box" size="0.3464 0.3464 0.3464"/>
      <!-- Two brackets from the cube face to the handle ends, beyond the finger heights (|z| <= 0.10). -->
      <geom name="handle_mount_t1" class="target_visual" type="box" pos="0.08 -0.673 -0.16" size="0.03 0.327 0.01"/>
      <geom name="handle_mount_t2" class="target_visual" type="box" pos="0.08 -0.673 0.16" size="0.03 0.327 0.01"/>
      <!-- Handle: radius r_t = 0.05 m, length 0.3 m, axis along z_t through (0.08, -1). -->
      <geom name="handle" class="handle" pos="0.08 -1 0" size="0.05 0.15"/>
      <site name="handle_center" pos="0.08 -1 0"/>
      <site name="handle_t1" pos="0.08 -1 -0.15"/>
      <site name="handle_t2" pos="0.08 -1 0.15"/>
      <site name="target_centroid" pos="0 0 0"/>
    </body>
  </worldbody>
</mujoco>
