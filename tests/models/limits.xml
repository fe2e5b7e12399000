<!--
  Force limits for tests/test_own_robot.py: a cart on a slide driven through a gear (its force is
  ctrlrange x gear = +-30 N, and forcerange caps the actuator at +-20 before the gear: +-40 N,
  so +-30 N reaches the joint), a hinge whose own actuatorfrcrange (+-2 N m) is tighter than its
  motor (+-5 N m), and a passive pendulum. Its own time step is 0.02 s.
-->
<mujoco model="limits">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <body name="cart">
      <joint name="cart" type="slide" axis="1 0 0" range="-1 1" damping="1"/>
      <geom type="box" size="0.1 0.05 0.05" mass="2"/>
      <body name="arm" pos="0 0 0.05">
        <joint name="arm" axis="0 1 0" actuatorfrcrange="-2 2" armature="0.01"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.3"/>
        <site name="ee" pos="0.2 0 0"/>
        <body name="pole" pos="0.2 0 0">
          <joint name="pole" axis="0 1 0" damping="0.001"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.15" size="0.01" mass="0.05"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="cart" gear="2" ctrlrange="-15 15" forcerange="-20 20"/>
    <motor joint="arm" ctrlrange="-5 5"/>
  </actuator>
</mujoco>
