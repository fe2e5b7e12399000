<!--
  An all-mesh arm on a fixed base, for tests/test_mesh_arms.py: a pedestal (a world body with no
  joint, a cylinder), the arm's base on it (a mesh, with a welded cover body), two mesh links that
  turn, the forearm folding back over the base (a self-collision MJX would check as mesh-mesh),
  and beside it a table (a separate world body: the environment) with a free cube on it.
-->
<mujoco model="mounted">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01"/>
  <asset>
    <mesh name="block" vertex="-0.06 -0.06 0  0.06 -0.06 0  0.06 0.06 0  -0.06 0.06 0
                                -0.06 -0.06 0.1  0.06 -0.06 0.1  0.06 0.06 0.1  -0.06 0.06 0.1"/>
    <mesh name="bar" vertex="0 -0.03 -0.03  0.3 -0.03 -0.03  0.3 0.03 -0.03  0 0.03 -0.03
                              0 -0.03 0.03  0.3 -0.03 0.03  0.3 0.03 0.03  0 0.03 0.03"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <body name="pedestal" pos="0 0 0.2">
      <geom name="pedestal" type="cylinder" size="0.08 0.1"/>
      <body name="base" pos="0 0 0.1">
        <geom name="base" type="mesh" mesh="block"/>
        <body name="cover" pos="0 0 0.1">
          <geom name="cover" type="box" size="0.03 0.03 0.005" contype="0" conaffinity="0"/>
        </body>
        <body name="upper" pos="0 0 0.15">
          <joint name="j1" axis="0 1 0" range="-2.5 2.5"/>
          <geom name="upper" type="mesh" mesh="bar" mass="1"/>
          <body name="fore" pos="0.3 0 0">
            <joint name="j2" axis="0 1 0" range="-3 3"/>
            <geom name="fore" type="mesh" mesh="bar" mass="1"/>
          </body>
        </body>
      </body>
    </body>
    <body name="table" pos="0.6 0 0.15">
      <geom name="table" type="box" size="0.15 0.2 0.15"/>
    </body>
    <body name="cube" pos="0.6 0 0.33">
      <freejoint/>
      <geom name="cube" type="box" size="0.03 0.03 0.03" mass="0.1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-50 50"/>
    <motor joint="j2" ctrlrange="-50 50"/>
  </actuator>
</mujoco>
