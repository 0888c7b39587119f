<!--
  Gripper of the tethered space robot (tsrsim, SPEC 1.1-1.2; seed 000, sections 9.1.3 and 9.3).
  Gripper only; tsrsim.systems.tsr_model attaches it to the end of the tether (or frees it) and
  applies the scenario's mass, inertia and d_b. Geometry, angle conventions and numbers: README.md.

  Body frame O_b x_b y_b z_b: origin = the gripper centroid (composite CoM with the fingers at the
  reference pose below), +y_b forward toward the capture area, z_b parallel to the orbit normal.
  Fingers move in the x_b y_b plane. Joint angles are the seed's gamma_i (qpos = gamma, via `ref`):
    a0 / b0 (gamma1 / gamma3): angle of the first link from +x_b, counter-clockwise about +z_b.
    a1 / b1 (gamma2 / gamma4): interior angle a0-a1-a2 (pi = straight); second link direction
                               = gamma1 + gamma2 - pi.
    c0, c1 (gamma5, gamma6): the thumb, the mirror image about the y_b z_b plane: axes -z_b, first
                               link direction pi - gamma5, second link direction pi - gamma5 + pi - gamma6.
  Modelled (reference) pose: gamma1 = gamma3 = gamma2 = gamma4 = 120 deg (open), gamma5 = 90 deg,
  gamma6 = 180 deg (the thumb is a straight post at x_b = 0.10 m).
  Class names are unique across models/tsr/*.xml (the files are attached without name prefix).
-->
<mujoco model="tsr_gripper">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gripper">
      <!-- Finger joints: armature = reflected rotor inertia (kg m^2); damping (N m s/rad) makes the
           servo below critically damped on the joint's inertia, 2 sqrt(kp M_jj) with M_jj = 0.050-0.051
           kg m^2 (the builder recomputes it from GripperParams; as a joint damping it is implicit
           in MuJoCo's Euler integrator). -->
      <joint type="hinge" axis="0 0 1" damping="10.1" armature="0.05" limited="false"/>
      <geom contype="0" conaffinity="0" density="0"/>
      <site size="0.01" group="4" rgba="0.2 0.9 0.2 1"/>
      <!-- Finger servos: stiffness kp in N m/rad on the commanded angle (ctrl, rad). -->
      <position kp="500"/>
      <default class="gripper_visual">
        <geom group="1" rgba="0.8 0.8 0.85 1"/>
      </default>
      <!-- The 7 contact places (6 finger links + front plane). contype/conaffinity are switched
           by the builder (mujoco_contact): 1/2 collide with the target's "handle" class (2/1) only,
           never with each other or with the tether (0/0). Frictionless by default (analytic model). -->
      <default class="contact">
        <geom contype="1" conaffinity="2" condim="1" group="2" rgba="0.3 0.55 0.9 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="gripper" childclass="gripper">
      <!-- Total gripper (body + 6 links) = 20 kg, composite inertia diag(0.30, 0.30, 0.30) kg m^2 about
           O_b with the fingers at the reference pose: these are the body's own values that give it
           (tsr_model.gripper_body_inertial; the builder recomputes them from GripperParams). -->
      <inertial pos="0.0003986960883 -0.001794244801 0" mass="19.94"
                fullinertia="0.2774794368 0.297010497 0.2750139338 -0.004647385469 0 0"/>
      <geom name="gripper_body" class="gripper_visual" type="box" pos="0 0.055 0" size="0.15 0.305 0.10"/>
      <!-- Palm: its +y_b face (y_b = 0.38 m) is the front plane, 0.02 m behind the handle when the
           handle axis is at the capture centre. -->
      <geom name="front_plane" class="contact" type="box" pos="0 0.37 0" size="0.20 0.01 0.12"/>
      <!-- Tether attachment point A = -d_b, d_b = (0, 0.25) m from A to O_b (seed 9.3, actual plant). -->
      <site name="attach" pos="0 -0.25 0"/>
      <site name="thrust_site" pos="0 0 0"/>
      <site name="capture_center" pos="0 0.45 0"/>

      <!-- Finger a: base a0 at (-0.18, 0.38, +0.08) m. -->
      <body name="a0a1" pos="-0.18 0.38 0.08" euler="0 0 2.0943951024">
        <joint name="a0" ref="2.0943951024"/>
        <inertial pos="0.125 0 0" mass="0.01" diaginertia="2e-06 5.3083e-05 5.3083e-05"/>
        <geom name="a0a1_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
        <body name="a1a2" pos="0.25 0 0" euler="0 0 -1.0471975512">
          <joint name="a1" ref="2.0943951024"/>
          <inertial pos="0.1 0 0" mass="0.01" diaginertia="2e-06 3.4333e-05 3.4333e-05"/>
          <geom name="a1a2_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.20 0 0"/>
          <site name="a2" pos="0.20 0 0"/>
        </body>
      </body>

      <!-- Finger b: same as a, at z_b = -0.08 m; moves with a (gamma3 = gamma1, gamma4 = gamma2). -->
      <body name="b0b1" pos="-0.18 0.38 -0.08" euler="0 0 2.0943951024">
        <joint name="b0" ref="2.0943951024"/>
        <inertial pos="0.125 0 0" mass="0.01" diaginertia="2e-06 5.3083e-05 5.3083e-05"/>
        <geom name="b0b1_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
        <body name="b1b2" pos="0.25 0 0" euler="0 0 -1.0471975512">
          <joint name="b1" ref="2.0943951024"/>
          <inertial pos="0.1 0 0" mass="0.01" diaginertia="2e-06 3.4333e-05 3.4333e-05"/>
          <geom name="b1b2_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.20 0 0"/>
          <site name="b2" pos="0.20 0 0"/>
        </body>
      </body>

      <!-- Thumb c: base c0 at (0.10, 0.38, 0) m, held fixed (gamma5 = 90 deg, gamma6 = 180 deg). -->
      <body name="c0c1" pos="0.10 0.38 0" euler="0 0 1.5707963268">
        <joint name="c0" axis="0 0 -1" ref="1.5707963268"/>
        <inertial pos="0.125 0 0" mass="0.01" diaginertia="2e-06 5.3083e-05 5.3083e-05"/>
        <geom name="c0c1_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
        <body name="c1c2" pos="0.25 0 0">
          <joint name="c1" axis="0 0 -1" ref="3.1415926536"/>
          <inertial pos="0.1 0 0" mass="0.01" diaginertia="2e-06 3.4333e-05 3.4333e-05"/>
          <geom name="c1c2_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.20 0 0"/>
          <site name="c2" pos="0.20 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Finger position servos: ctrl = commanded gamma (rad). ctrlrange is the travel; the lower
         limit of a0/b0 is the closed limit gamma_c = 45 deg (README: caging geometry). -->
    <position name="servo_a0" class="gripper" joint="a0" ctrlrange="0.7853981634 2.3561944902"/>
    <position name="servo_a1" class="gripper" joint="a1" ctrlrange="1.5707963268 3.1415926536"/>
    <position name="servo_b0" class="gripper" joint="b0" ctrlrange="0.7853981634 2.3561944902"/>
    <position name="servo_b1" class="gripper" joint="b1" ctrlrange="1.5707963268 3.1415926536"/>
    <position name="servo_c0" class="gripper" joint="c0" ctrlrange="0.7853981634 2.3561944902"/>
    <position name="servo_c1" class="gripper" joint="c1" ctrlrange="1.5707963268 3.1415926536"/>
    <!-- Thrusters (N, along the body axes x_b, y_b, at the centroid) and the yaw torque about z_b
         (N m, reaction wheel / thruster couple). Unlimited by default (SPEC 1.3). The controller's
         allocator rotates orbital-frame forces into body axes. -->
    <motor name="thrust_xb" site="thrust_site" gear="1 0 0 0 0 0"/>
    <motor name="thrust_yb" site="thrust_site" gear="0 1 0 0 0 0"/>
    <motor name="torque_z" site="thrust_site" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
