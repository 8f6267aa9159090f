<!-- The quadrotor arena: the +-5 m square of the x-z plane seen from the side (-y), its
     border, and the goal marker. Obstacle slots are added when the model is built. -->
<mujoco model="quadrotor2d_scene">
  <include file="quadrotor2d.xml"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.93 0.93 0.93" rgb2="0.88 0.88 0.88" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="16 16" texuniform="false"/>
  </asset>

  <worldbody>
    <geom name="backdrop" type="plane" size="8 8 0.1" pos="0 0.5 0" zaxis="0 -1 0" material="grid" contype="0" conaffinity="0"/>
    <geom name="border_top" type="box" pos="0 0 5.02" size="5.04 0.01 0.02" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="border_bottom" type="box" pos="0 0 -5.02" size="5.04 0.01 0.02" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="border_east" type="box" pos="5.02 0 0" size="0.02 0.01 5.04" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="border_west" type="box" pos="-5.02 0 0" size="0.02 0.01 5.04" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
    <body name="goal" mocap="true">
      <geom name="goal" type="cylinder" size="0.5 0.005" pos="0 0.3 0" zaxis="0 1 0" rgba="0.95 0.75 0.1 0.6" contype="0" conaffinity="0"/>
    </body>
    <camera name="side" mode="fixed" pos="0 -20 0" xyaxes="1 0 0 0 0 1" projection="orthographic" fovy="10.6"/>
  </worldbody>
</mujoco>
