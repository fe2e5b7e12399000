<!-- A 2-DOF point mass (the 2010 PI² reference's robot): a 1 kg body on two slide joints, x and y,
     in a plane, no gravity, no contacts. Its motors on x and y become tsjax's PD actuators. -->
<mujoco model="point_mass">
  <option gravity="0 0 0" timestep="0.01"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0"/>
      <geom type="sphere" size="0.02" mass="1" contype="0" conaffinity="0"/>
      <site name="ee"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x"/>
    <motor name="fy" joint="y"/>
  </actuator>
</mujoco>
