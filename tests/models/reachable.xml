<!--
  Contacts the task can make, for tests/test_own_robot.py (sim.contacts: task): a two-link arm
  over a floor, a box it can reach and one behind it that it cannot, and a free ball resting on the
  floor out of its reach (the environment's own contact). The forearm has a capsule and a mesh
  that both collide: the capsule is its collision model, the mesh stops colliding.
-->
<mujoco model="reachable">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01"/>
  <asset>
    <mesh name="tetra" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <geom name="near_box" type="box" size="0.05 0.05 0.05" pos="0.55 0.25 0.2"/>
    <geom name="far_box" type="box" size="0.05 0.05 0.05" pos="-0.5 0 0.2"/>
    <body name="ball" pos="0 -1 0.05">
      <freejoint/>
      <geom name="ball" type="sphere" size="0.05" mass="0.1"/>
    </body>
    <body name="upper" pos="0 0 0.2">
      <joint name="j1" axis="0 0 1" range="-3 3"/>
      <geom name="upper" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="j2" axis="0 0 1" range="-3 3"/>
        <geom name="fore" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
        <geom name="fore_mesh" type="mesh" mesh="tetra" pos="0.1 0 0" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-20 20"/>
    <motor joint="j2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
