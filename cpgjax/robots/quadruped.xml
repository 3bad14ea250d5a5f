<!-- A small quadruped built from primitives for cpgjax's docs/bodies.md: a box torso on a
     free joint, four legs of two capsules each (hip and knee pitch), eight motors. -->
<mujoco model="quadruped">
  <compiler angle="degree"/>
  <option timestep="0.01"/>
  <default>
    <joint type="hinge" axis="0 1 0" limited="true" damping="0.3" armature="0.01"/>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.5 0.5" density="400"
          rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="6"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance=".1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="40 40 0.1" conaffinity="1" material="grid"/>
    <body name="torso" pos="0 0 0.36">
      <camera name="track" mode="trackcom" pos="0 -1.6 0.4" xyaxes="1 0 0 0 0.25 1"/>
      <freejoint name="root"/>
      <geom name="torso" type="box" size="0.22 0.09 0.04"/>
      <body name="fl_thigh" pos="0.18 0.12 0">
        <joint name="fl_hip" range="-50 50"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.022"/>
        <body name="fl_shin" pos="0 0 -0.14">
          <joint name="fl_knee" range="-80 10"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.018"/>
        </body>
      </body>
      <body name="fr_thigh" pos="0.18 -0.12 0">
        <joint name="fr_hip" range="-50 50"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.022"/>
        <body name="fr_shin" pos="0 0 -0.14">
          <joint name="fr_knee" range="-80 10"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.018"/>
        </body>
      </body>
      <body name="bl_thigh" pos="-0.18 0.12 0">
        <joint name="bl_hip" range="-50 50"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.022"/>
        <body name="bl_shin" pos="0 0 -0.14">
          <joint name="bl_knee" range="-80 10"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.018"/>
        </body>
      </body>
      <body name="br_thigh" pos="-0.18 -0.12 0">
        <joint name="br_hip" range="-50 50"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.022"/>
        <body name="br_shin" pos="0 0 -0.14">
          <joint name="br_knee" range="-80 10"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.018"/>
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
