<!--
  Contacts the task can make, for tests/test_own_robot.py (sim.contacts: task): a two-link arm
  over a floor, turning in a base fixed to the world, a box it can reach and one behind it that it
  cannot, a free ball resting on the floor out of its reach (the environment's own contact), and a
  free cup on a table: its cylinder on the table's box is a pair MJX cannot collide, its box foot
  one it can. The forearm has a capsule and a mesh that both collide: the capsule is its collision
  model, the mesh stops colliding.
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
    <geom name="table" type="box" size="0.1 0.1 0.05" pos="0 1 0.05"/>
    <body name="cup" pos="0 1 0.14">
      <freejoint/>
      <geom name="cup" type="cylinder" size="0.03 0.04" mass="0.1"/>
      <geom name="cup_foot" type="box" size="0.03 0.03 0.005" pos="0 0 -0.035" mass="0.05"/>
    </body>
    <body name="base" pos="0 0 0.2">
    <geom name="base" type="cylinder" size="0.05 0.03"/>
    <body name="upper">
      <joint name="j1" axis="0 0 1" range="-3 3"/>
      <geom name="upper" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="j2" axis="0 0 1" range="-3 3"/>
        <geom name="fore" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
        <geom name="fore_mesh" type="mesh" mesh="tetra" pos="0.1 0 0" mass="0.1"/>
      </body>
    </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-20 20"/>
    <motor joint="j2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
