<!-- Point-mass mobile robot: a 1 kg sphere on two slide joints in the x-y plane, driven by
     two motors whose control is the commanded acceleration in m/s^2 (paper Table I).
     No gravity, friction or damping acts along the joints: the dynamics are the double
     integrator of the paper. RK4 integrates a constant acceleration exactly, so the
     zero-order-hold discretisation holds to rounding error at any substep count. -->
<mujoco model="point_mass">
  <compiler angle="radian"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 0"/>

  <worldbody>
    <body name="robot">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="robot" type="sphere" size="0.05" rgba="0.85 0.2 0.15 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="ax" joint="x" gear="1" ctrlrange="-5 5"/>
    <motor name="ay" joint="y" gear="1" ctrlrange="-5 5"/>
  </actuator>
</mujoco>
