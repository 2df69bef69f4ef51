<!-- The arena and the charging station (thesis 4.2.6, 4.2.7); numbers as in geometry.py (tests check it).
     Walls are geom group 0 (what the range finders see); the pads are visual only (group 2).  The floor is
     frictionless with condim 1: MuJoCo takes the larger friction and condim of a pair, so the wheels' own
     friction (0.6) drives them and the support pad, also frictionless, slides. -->
<mujocoinclude>
  <geom name="floor" type="plane" pos="1.5 1.5 0" size="1.6 1.6 0.1" material="floor" group="2"
        contype="2" conaffinity="2" condim="1" friction="0 0 0"/>
  <geom name="wall_south" type="box" pos="1.5 -0.025 0.075" size="1.55 0.025 0.075" material="wall"/>
  <geom name="wall_north" type="box" pos="1.5 3.025 0.075" size="1.55 0.025 0.075" material="wall"/>
  <geom name="wall_west" type="box" pos="-0.025 1.5 0.075" size="0.025 1.55 0.075" material="wall"/>
  <geom name="wall_east" type="box" pos="3.025 1.5 0.075" size="0.025 1.55 0.075" material="wall"/>
  <geom name="station_back" type="box" pos="2.80707 2.80707 0.075" size="0.01 0.17 0.075" euler="0 0 45"
        material="wall"/>
  <geom name="station_left" type="box" pos="2.56312 2.78939 0.075" size="0.175 0.01 0.075" euler="0 0 45"
        material="wall"/>
  <geom name="station_right" type="box" pos="2.78939 2.56312 0.075" size="0.175 0.01 0.075" euler="0 0 45"
        material="wall"/>
  <geom name="pad_plus" type="box" pos="2.57373 2.67272 0.001" size="0.06 0.05 0.001" euler="0 0 45"
        material="plus" group="2" contype="0" conaffinity="0"/>
  <geom name="pad_minus" type="box" pos="2.67272 2.57373 0.001" size="0.06 0.05 0.001" euler="0 0 45"
        material="minus" group="2" contype="0" conaffinity="0"/>
  <site name="led" pos="2.8 2.8 0.05" size="0.01" rgba="1 0 0 1"/>
</mujocoinclude>
