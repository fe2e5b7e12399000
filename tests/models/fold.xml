<!--
  A two-link arm whose coupled inertia changes with its pose, for tests/test_own_robot.py: a light
  upper arm and a heavy ball at the end of the forearm, no gravity, explicit Euler. Folded (elbow
  2.8 rad), the shoulder sees little inertia; stretched, much more, and the same gains that are
  stable folded diverge stretched at the same physics step.
-->
<mujoco model="fold">
  <compiler angle="radian"/>
  <option timestep="0.01" integrator="Euler" gravity="0 0 0"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" mass="0.1" contype="0" conaffinity="0"/>
      <body name="fore" pos="0.5 0 0">
        <joint name="elbow" axis="0 0 1" range="-3 3"/>
        <geom type="sphere" pos="0.5 0 0" size="0.05" mass="2" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder"/>
    <motor joint="elbow"/>
  </actuator>
</mujoco>
