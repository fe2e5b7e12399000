<!--
  A 7-DoF arm in front of a table, the example robot of README "Your own robot" and of
  tests/test_user_robot.py / benchmarks/user_robot.py. The layout is that of a common
  collaborative arm (yaw - pitch - roll - pitch - roll - pitch - roll, a 0.33 m column, 0.4 m upper
  arm and forearm, a 0.1 m flange) with joint limits of that class; masses (4, 3, 2.5, 2, 1.5, 1,
  0.5 kg) and the reflected drive inertia (armature 0.1 / 0.05 kg m^2) are our estimates, not a
  vendor's data.

  Written as a user would: the model keeps its own motors (tsjax replaces them by PD actuators),
  joint limits are constraints (limited="true") and the links can touch the table: capsules
  (contype 1, conaffinity 0) against a box (contype 0, conaffinity 1), so the links never collide
  with each other and MJX only meets capsule-box pairs. No gravity compensation: the PD holds the
  arm against gravity, as a robot's joint controller would without a model.
-->
<mujoco model="arm7">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint type="hinge" armature="0.1" damping="0.5" limited="true"/>
    <geom type="capsule" contype="1" conaffinity="0" rgba="0.85 0.85 0.9 1"/>
    <motor ctrlrange="-1 1" gear="80"/>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" contype="0" conaffinity="0" rgba="0.5 0.5 0.5 1"/>
    <geom name="table" type="box" pos="0.6 0 0.2" size="0.3 0.5 0.2" contype="0" conaffinity="1" rgba="0.6 0.4 0.2 1"/>
    <geom name="column" fromto="0 0 0 0 0 0.25" size="0.06" contype="0"/>
    <body name="link1" pos="0 0 0.33">
      <joint name="j1" axis="0 0 1" range="-2.9 2.9"/>
      <inertial pos="0 0 -0.04" mass="4" diaginertia="0.02 0.02 0.01"/>
      <geom fromto="0 0 -0.08 0 0 0" size="0.06" contype="0"/>
      <body name="link2">
        <joint name="j2" axis="0 1 0" range="-1.8 1.8"/>
        <inertial pos="0 0 0.15" mass="3" diaginertia="0.05 0.05 0.006"/>
        <geom fromto="0 0 0 0 0 0.3" size="0.05"/>
        <body name="link3" pos="0 0 0.3">
          <joint name="j3" axis="0 0 1" range="-2.9 2.9"/>
          <inertial pos="0 0 0.05" mass="2.5" diaginertia="0.01 0.01 0.004"/>
          <geom fromto="0 0 0 0 0 0.1" size="0.045"/>
          <body name="link4" pos="0 0 0.1">
            <joint name="j4" axis="0 1 0" range="-3.0 0.1"/>
            <inertial pos="0 0 0.15" mass="2" diaginertia="0.03 0.03 0.003"/>
            <geom fromto="0 0 0 0 0 0.3" size="0.04"/>
            <body name="link5" pos="0 0 0.3">
              <joint name="j5" axis="0 0 1" range="-2.9 2.9" armature="0.05"/>
              <inertial pos="0 0 0.05" mass="1.5" diaginertia="0.005 0.005 0.002"/>
              <geom fromto="0 0 0 0 0 0.1" size="0.035"/>
              <body name="link6" pos="0 0 0.1">
                <joint name="j6" axis="0 1 0" range="-0.1 3.7" armature="0.05"/>
                <inertial pos="0 0 0.04" mass="1" diaginertia="0.002 0.002 0.001"/>
                <geom fromto="0 0 0 0 0 0.06" size="0.03"/>
                <body name="link7" pos="0 0 0.06">
                  <joint name="j7" axis="0 0 1" range="-2.9 2.9" armature="0.05"/>
                  <inertial pos="0 0 0.02" mass="0.5" diaginertia="0.0005 0.0005 0.0003"/>
                  <geom fromto="0 0 0 0 0 0.04" size="0.03"/>
                  <site name="ee" pos="0 0 0.06" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1"/>
    <motor joint="j2"/>
    <motor joint="j3"/>
    <motor joint="j4"/>
    <motor joint="j5"/>
    <motor joint="j6"/>
    <motor joint="j7"/>
  </actuator>
</mujoco>
