<!--
  Contacts for tests/test_own_robot.py: a three-link arm whose first and last links can touch
  (a self-collision; the adjacent ones are filtered by MuJoCo itself), over a floor, and a free
  box lying on the floor (the environment's own contact).
-->
<mujoco model="selfcollide">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <body name="box" pos="0.8 0 0.05">
      <freejoint/>
      <geom type="box" size="0.05 0.05 0.05" mass="0.1"/>
    </body>
    <body name="l1" pos="0 0 0.3">
      <joint name="j1" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="l2" pos="0.3 0 0">
        <joint name="j2" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-50 50"/>
    <motor joint="j2" ctrlrange="-50 50"/>
    <motor joint="j3" ctrlrange="-50 50"/>
  </actuator>
</mujoco>
