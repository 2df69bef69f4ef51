<!-- The simple agent (thesis 4.2.1, fig. 4.5): a frictionless disc pushed forward/backward along its heading and
     turned, four range finders.  Joint damping makes the speed follow the command within ~0.05 s:
     forward gear 10 N / damping 20 N s/m = 0.5 m/s at full command, turn 0.204 / 0.065 = pi rad/s.
     Physics step 0.02 s; the environment takes 5 per 0.1 s control step. -->
<mujoco model="rover_simple">
  <option timestep="0.02" gravity="0 0 -9.81" integrator="implicitfast"/>
  <asset>
    <material name="floor" rgba="0.9 0.9 0.9 1"/>
    <material name="wall" rgba="0.55 0.55 0.6 1"/>
    <material name="plus" rgba="0.9 0.1 0.1 1"/>
    <material name="minus" rgba="0.1 0.1 0.9 1"/>
    <material name="rover" rgba="0.2 0.6 0.2 1"/>
  </asset>
  <worldbody>
    <include file="arena.xml"/>
    <body name="rover" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="20"/>
      <joint name="y" type="slide" axis="0 1 0" damping="20"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0.065"/>
      <geom name="rover" type="sphere" size="0.09" mass="1" material="rover" group="1" friction="0 0 0"
            contype="1" conaffinity="1"/>
      <site name="drive" pos="0 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="forward" site="drive" gear="10 0 0 0 0 0" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="turn" joint="yaw" gear="0.20420352" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
