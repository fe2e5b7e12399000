<!-- A one-joint arm whose cylinder can touch a box table: a geom pair MJX has no collision
     function for (tests/test_user_robot.py expects it refused, naming both geoms). -->
<mujoco model="cylinder_table">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <geom name="table" type="box" pos="0.3 0 0" size="0.2 0.2 0.05"/>
    <body name="arm" pos="0 0 0.2">
      <joint name="pitch" axis="0 1 0" range="-1 1"/>
      <geom name="rod" type="cylinder" fromto="0 0 0 0.4 0 0" size="0.03"/>
      <site name="ee" pos="0.4 0 0"/>
    </body>
  </worldbody>
</mujoco>
