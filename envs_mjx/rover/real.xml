<!-- The real agent (thesis 4.2.1, figs 4.3, 4.4): a rectangular body on two driven wheels that are
     longitudinally offset by 0.02 m (front-left, rear-right), so turning drags them sideways, and a frictionless
     support pad.  Wheels are spheres (MJX-JAX: cylinders do not collide with boxes); they touch only the
     floor, the body only the walls.  Motor gear 0.05 N m, wheel damping 0.003 N m s: full command
     spins a wheel at ~16.7 rad/s, 0.5 m/s at its 0.03 m radius.  Physics step 0.02 s, 5 per control step. -->
<mujoco model="rover_real">
  <option timestep="0.02" gravity="0 0 -9.81" integrator="implicitfast"/>
  <asset>
    <material name="floor" rgba="0.9 0.9 0.9 1"/>
    <material name="wall" rgba="0.55 0.55 0.6 1"/>
    <material name="plus" rgba="0.9 0.1 0.1 1"/>
    <material name="minus" rgba="0.1 0.1 0.9 1"/>
    <material name="rover" rgba="0.2 0.2 0.7 1"/>
    <material name="wheel" rgba="0.1 0.1 0.1 1"/>
  </asset>
  <worldbody>
    <include file="arena.xml"/>
    <body name="rover" pos="0 0 0.03">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="rover" type="box" size="0.10 0.07 0.025" pos="0 0 0.035" mass="0.8" material="rover" group="1"
            contype="1" conaffinity="1"/>
      <geom name="support" type="sphere" size="0.03" pos="-0.075 0.045 0" mass="0.02" group="1" friction="0 0 0"
            condim="1" contype="2" conaffinity="2"/>
      <body name="wheel_left" pos="0.02 0.07 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0.003"/>
        <geom type="sphere" size="0.03" mass="0.05" material="wheel" group="1" friction="0.6 0 0" condim="3"
              contype="2" conaffinity="2"/>
      </body>
      <body name="wheel_right" pos="-0.02 -0.07 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0.003"/>
        <geom type="sphere" size="0.03" mass="0.05" material="wheel" group="1" friction="0.6 0 0" condim="3"
              contype="2" conaffinity="2"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left" joint="wheel_left" gear="0.05" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="right" joint="wheel_right" gear="0.05" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
