<!--
  Gripper of the tethered space robot (tsrsim, docs/model/tsr.md-1.2; the chapter, sections 9.1.3 and 9.3).
  Gripper only; tsrsim.systems.tsr_model attaches it to the end of the tether (or frees it) and
  applies the scenario's mass, inertia, d_b and servo gains. Geometry, angle conventions, the
  caging and entry numbers and why the fingers sit where they do: README.md.

  Body frame O_b x_b y_b z_b: origin = the gripper centroid (composite CoM with the fingers at the
  modelled pose below), +y_b forward toward the capture area, z_b parallel to the orbit normal.
  Fingers move in the x_b y_b plane; every finger of this file has the same convention, and its
  joint positions are the chapter's gamma_i (qpos = gamma, via `ref`):
    first joint  (a0: gamma1, b0: gamma3, c0: gamma5): angle of the first link from +x_b,
                 counter-clockwise about +z_b (axis +z). Decreasing gamma1 closes a and b.
    second joint (a1: gamma2, b1: gamma4, c1: gamma6): flexion of the second link from the first
                 link's extension, clockwise (axis -z); second link direction = gamma1 - gamma2.
  Modelled pose = the start of the capture: gamma1 = gamma3 = 120 deg, gamma2 = gamma4 = 120 deg
  (open), thumb gamma5 = 65 deg, gamma6 = 60 deg (held).
  Layout: a (z_b = +0.08) and b (z_b = -0.08) are based at (-0.12, 0.42) and close over the front
  of the capture area and down its +x_b side; the thumb c (z_b = 0) is a fixed hook over the front,
  based at (-0.20, 0.38); the palm (front plane) is behind. The +x_b side is left open for the
  handle, which enters from there while the gripper turns from psi = 90 deg (README).
  Class names are unique across models/tsr/*.xml.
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
      <inertial pos="0.0003996482859 -0.001724222692 0" mass="19.94"
                fullinertia="0.2796508703 0.2982938941 0.2784687644 -0.004503134222 0 0"/>
      <geom name="gripper_body" class="gripper_visual" type="box" pos="0 0.055 0" size="0.15 0.305 0.10"/>
      <!-- Palm: its +y_b face (y_b = 0.38 m, x_b from -0.20 to 0.10 m) is the front plane, 0.02 m
           behind the handle when the handle axis is at the capture centre. The block runs back to
           the gripper body's rear (y_b = -0.25 m): the gripper is solid, so a handle that slides
           round the palm's end meets its side wall instead of passing through the body (both
           contact models: MuJoCo's box, and the analytic face with its edges and walls). -->
      <geom name="front_plane" class="contact" type="box" pos="-0.05 0.065 0" size="0.15 0.315 0.12"/>
      <!-- Knuckle carrying the bases of a and b 0.04 m in front of the palm (visual: the first
           links and the palm shield it from the handle). -->
      <geom name="ab_knuckle" class="gripper_visual" type="box" pos="-0.12 0.40 0" size="0.025 0.02 0.10"/>
      <!-- Tether attachment point A = -d_b, d_b = (0, 0.25) m from A to O_b (the chapter, section 9.3, actual plant). -->
      <site name="attach" pos="0 -0.25 0"/>
      <site name="thrust_site" pos="0 0 0"/>
      <site name="capture_center" pos="0 0.45 0"/>

      <!-- Finger a: base a0 at (-0.12, 0.42, +0.08) m. -->
      <body name="a0a1" pos="-0.12 0.42 0.08" euler="0 0 2.0943951024">
        <joint name="a0" ref="2.0943951024"/>
        <inertial pos="0.125 0 0" mass="0.01" diaginertia="2e-06 5.3083e-05 5.3083e-05"/>
        <geom name="a0a1_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
        <body name="a1a2" pos="0.25 0 0" euler="0 0 -2.0943951024">
          <joint name="a1" axis="0 0 -1" ref="2.0943951024"/>
          <inertial pos="0.1 0 0" mass="0.01" diaginertia="2e-06 3.4333e-05 3.4333e-05"/>
          <geom name="a1a2_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.20 0 0"/>
          <site name="a2" pos="0.20 0 0"/>
        </body>
      </body>

      <!-- Finger b: same as a, at z_b = -0.08 m; moves with a (gamma3 = gamma1, gamma4 = gamma2). -->
      <body name="b0b1" pos="-0.12 0.42 -0.08" euler="0 0 2.0943951024">
        <joint name="b0" ref="2.0943951024"/>
        <inertial pos="0.125 0 0" mass="0.01" diaginertia="2e-06 5.3083e-05 5.3083e-05"/>
        <geom name="b0b1_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
        <body name="b1b2" pos="0.25 0 0" euler="0 0 -2.0943951024">
          <joint name="b1" axis="0 0 -1" ref="2.0943951024"/>
          <inertial pos="0.1 0 0" mass="0.01" diaginertia="2e-06 3.4333e-05 3.4333e-05"/>
          <geom name="b1b2_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.20 0 0"/>
          <site name="b2" pos="0.20 0 0"/>
        </body>
      </body>

      <!-- Thumb c: base c0 at (-0.20, 0.38, 0) m, held (gamma5 = 65 deg, gamma6 = 60 deg): a hook over
           the front of the capture area, between the heights of a and b. -->
      <body name="c0c1" pos="-0.20 0.38 0" euler="0 0 1.1344640138">
        <joint name="c0" ref="1.1344640138"/>
        <inertial pos="0.125 0 0" mass="0.01" diaginertia="2e-06 5.3083e-05 5.3083e-05"/>
        <geom name="c0c1_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
        <body name="c1c2" pos="0.25 0 0" euler="0 0 -1.0471975512">
          <joint name="c1" axis="0 0 -1" ref="1.0471975512"/>
          <inertial pos="0.1 0 0" mass="0.01" diaginertia="2e-06 3.4333e-05 3.4333e-05"/>
          <geom name="c1c2_geom" class="contact" type="capsule" size="0.02" fromto="0 0 0 0.20 0 0"/>
          <site name="c2" pos="0.20 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Finger position servos: ctrl = commanded gamma (rad), ctrlrange = the travel. The lower
         limit of a0 / b0 is the closed limit gamma_c = 52 deg (README: caging geometry). -->
    <position name="servo_a0" class="gripper" joint="a0" ctrlrange="0.907571211 2.3561944902"/>
    <position name="servo_a1" class="gripper" joint="a1" ctrlrange="0 2.617993878"/>
    <position name="servo_b0" class="gripper" joint="b0" ctrlrange="0.907571211 2.3561944902"/>
    <position name="servo_b1" class="gripper" joint="b1" ctrlrange="0 2.617993878"/>
    <position name="servo_c0" class="gripper" joint="c0" ctrlrange="0 2.3561944902"/>
    <position name="servo_c1" class="gripper" joint="c1" ctrlrange="0 2.617993878"/>
    <!-- Thrusters (N, along the body axes x_b, y_b, at the centroid) and the yaw torque about z_b
         (N m, reaction wheel / thruster couple). Unlimited by default (docs/model/tsr.md). The controller's
         allocator rotates orbital-frame forces into body axes. -->
    <motor name="thrust_xb" site="thrust_site" gear="1 0 0 0 0 0"/>
    <motor name="thrust_yb" site="thrust_site" gear="0 1 0 0 0 0"/>
    <motor name="torque_z" site="thrust_site" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
