<!-- World for the planar dual-arm robot: no gravity (orbital forces, when on, come from tsrsim). -->
<mujoco model="dual_arm_scene">
  <include file="dual_arm.xml"/>
  <option timestep="0.005" integrator="RK4" gravity="0 0 0">
    <flag contact="disable" energy="enable"/>
  </option>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
  </worldbody>
</mujoco>
