<!-- A small planar biped built from primitives for cpgjax's docs/bodies.md: a capsule torso
     that slides in x and z and pitches about y, two legs of thigh, shin and foot (hip, knee
     and ankle pitch, each with a spring that holds it straight), six motors. -->
<mujoco model="biped">
  <compiler angle="degree"/>
  <option timestep="0.005"/>
  <default>
    <joint type="hinge" axis="0 1 0" limited="true" damping="0.5" armature="0.01" stiffness="20"/>
    <geom contype="1" conaffinity="0" condim="3" friction="0.9 0.1 0.1" density="600"
          rgba="0.4 0.6 0.8 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="8"/>
  </default>
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.8 0.8 0.8"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance=".1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="40 40 0.1" conaffinity="1" material="grid"/>
    <body name="torso" pos="0 0 0.52">
      <camera name="track" mode="trackcom" pos="0 -2 0.1" xyaxes="1 0 0 0 0 1"/>
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" damping="0" armature="0" stiffness="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" limited="false" damping="0" armature="0" stiffness="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso" type="capsule" fromto="0 0 0 0 0 0.25" size="0.05"/>
      <body name="left_thigh" pos="0 0.06 0">
        <joint name="left_hip" range="-60 60"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.22" size="0.035"/>
        <body name="left_shin" pos="0 0 -0.22">
          <joint name="left_knee" range="-100 10"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.22" size="0.03"/>
          <body name="left_foot" pos="0 0 -0.22">
            <joint name="left_ankle" range="-40 40"/>
            <geom type="capsule" fromto="-0.06 0 0 0.12 0 0" size="0.025"/>
          </body>
        </body>
      </body>
      <body name="right_thigh" pos="0 -0.06 0">
        <joint name="right_hip" range="-60 60"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.22" size="0.035"/>
        <body name="right_shin" pos="0 0 -0.22">
          <joint name="right_knee" range="-100 10"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.22" size="0.03"/>
          <body name="right_foot" pos="0 0 -0.22">
            <joint name="right_ankle" range="-40 40"/>
            <geom type="capsule" fromto="-0.06 0 0 0.12 0 0" size="0.025"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left_hip" joint="left_hip"/>
    <motor name="left_knee" joint="left_knee"/>
    <motor name="left_ankle" joint="left_ankle"/>
    <motor name="right_hip" joint="right_hip"/>
    <motor name="right_knee" joint="right_knee"/>
    <motor name="right_ankle" joint="right_ankle"/>
  </actuator>
</mujoco>
