<!-- The unicycle's arena, as the point mass's: the +-5 m square seen from above, its border,
     the goal marker and a top camera. safediff adds the obstacle slots when it builds the model. -->
<mujoco model="unicycle_scene">
  <include file="unicycle.xml"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.93 0.93 0.93" rgb2="0.88 0.88 0.88" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="16 16" texuniform="false"/>
  </asset>

  <worldbody>
    <geom name="floor" type="plane" size="8 8 0.1" pos="0 0 -0.2" material="grid" contype="0" conaffinity="0"/>
    <geom name="border_north" type="box" pos="0 5.02 0" size="5.04 0.02 0.01" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="border_south" type="box" pos="0 -5.02 0" size="5.04 0.02 0.01" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="border_east" type="box" pos="5.02 0 0" size="0.02 5.04 0.01" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="border_west" type="box" pos="-5.02 0 0" size="0.02 5.04 0.01" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <body name="goal" mocap="true">
      <geom name="goal" type="cylinder" size="0.5 0.005" pos="0 0 -0.1" rgba="0.95 0.75 0.1 0.6" contype="0" conaffinity="0"/>
    </body>
    <camera name="top" mode="fixed" pos="0 0 20" xyaxes="1 0 0 0 1 0" projection="orthographic" fovy="10.6"/>
  </worldbody>
</mujoco>
