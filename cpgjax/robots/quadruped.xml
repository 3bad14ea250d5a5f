<!-- A small quadruped built from primitives for cpgjax's docs/bodies.md: a box torso on a
     free joint, four sprawled legs at its corners (a hip that swings the leg forward and
     back about z, a knee that lifts it), eight motors. -->
<mujoco model="quadruped">
  <compiler angle="degree"/>
  <option timestep="0.01"/>
  <default>
    <joint type="hinge" limited="true" damping="0.5" armature="0.02"/>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.5 0.5" density="400"
          rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="10"/>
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
    <body name="torso" pos="0 0 0.25">
      <camera name="track" mode="trackcom" pos="0 -1.4 0.5" xyaxes="1 0 0 0 0.35 1"/>
      <freejoint name="root"/>
      <geom name="torso" type="box" size="0.2 0.1 0.04"/>
      <body name="fl_thigh" pos="0.16 0.09 0">
        <joint name="fl_hip" axis="0 0 1" range="-35 35"/>
        <geom type="capsule" fromto="0 0 0 0.0990 0.0990 0" size="0.025"/>
        <body name="fl_shin" pos="0.0990 0.0990 0">
          <joint name="fl_knee" axis="-0.7071 0.7071 0" range="-30 30" stiffness="5"/>
          <geom type="capsule" fromto="0 0 0 0.0707 0.0707 -0.18" size="0.02"/>
        </body>
      </body>
      <body name="fr_thigh" pos="0.16 -0.09 0">
        <joint name="fr_hip" axis="0 0 1" range="-35 35"/>
        <geom type="capsule" fromto="0 0 0 0.0990 -0.0990 0" size="0.025"/>
        <body name="fr_shin" pos="0.0990 -0.0990 0">
          <joint name="fr_knee" axis="0.7071 0.7071 0" range="-30 30" stiffness="5"/>
          <geom type="capsule" fromto="0 0 0 0.0707 -0.0707 -0.18" size="0.02"/>
        </body>
      </body>
      <body name="bl_thigh" pos="-0.16 0.09 0">
        <joint name="bl_hip" axis="0 0 1" range="-35 35"/>
        <geom type="capsule" fromto="0 0 0 -0.0990 0.0990 0" size="0.025"/>
        <body name="bl_shin" pos="-0.0990 0.0990 0">
          <joint name="bl_knee" axis="-0.7071 -0.7071 0" range="-30 30" stiffness="5"/>
          <geom type="capsule" fromto="0 0 0 -0.0707 0.0707 -0.18" size="0.02"/>
        </body>
      </body>
      <body name="br_thigh" pos="-0.16 -0.09 0">
        <joint name="br_hip" axis="0 0 1" range="-35 35"/>
        <geom type="capsule" fromto="0 0 0 -0.0990 -0.0990 0" size="0.025"/>
        <body name="br_shin" pos="-0.0990 -0.0990 0">
          <joint name="br_knee" axis="0.7071 -0.7071 0" range="-30 30" stiffness="5"/>
          <geom type="capsule" fromto="0 0 0 -0.0707 -0.0707 -0.18" size="0.02"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="fl_hip" joint="fl_hip"/>
    <motor name="fl_knee" joint="fl_knee"/>
    <motor name="fr_hip" joint="fr_hip"/>
    <motor name="fr_knee" joint="fr_knee"/>
    <motor name="bl_hip" joint="bl_hip"/>
    <motor name="bl_knee" joint="bl_knee"/>
    <motor name="br_hip" joint="br_hip"/>
    <motor name="br_knee" joint="br_knee"/>
  </actuator>
</mujoco>
