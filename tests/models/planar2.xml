<!--
  A planar two-link arm written for tests/test_user_robot.py: shoulder and elbow turn about z (the
  learned joints), a wrist that the model's own motor drives (held by PD when not learned), a
  passive pendulum hanging from the hand (a hinge left out of robot.joints), a ball-jointed bob
  and a free ball that falls. The free ball comes first, so the arm's qpos/qvel addresses are not
  its joint ids: the roll-out must use jnt_qposadr / jnt_dofadr. Nothing collides.
-->
<mujoco model="planar2">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint armature="0.01" damping="0.05"/>
    <geom contype="0" conaffinity="0" rgba="0.3 0.5 0.8 1"/>
  </default>
  <worldbody>
    <body name="ball" pos="0.6 0.6 1">
      <freejoint name="ball_free"/>
      <geom type="sphere" size="0.05" mass="0.2"/>
    </body>
    <body name="upper" pos="0 0 0.1">
      <joint name="shoulder" axis="0 0 1" range="-2.5 2.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" axis="0 0 1" range="-2.5 2.5"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6"/>
        <body name="hand" pos="0.25 0 0">
          <joint name="wrist" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0.08 0 0" size="0.02" mass="0.2"/>
          <site name="tip" pos="0.08 0 0"/>
          <body name="pendulum" pos="0.08 0 0">
            <joint name="swing" axis="0 1 0" damping="0.002"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.01" mass="0.05"/>
            <site name="bob_tip" pos="0 0 -0.1"/>
          </body>
          <body name="bob" pos="0 0 -0.03">
            <joint name="bob_ball" type="ball"/>
            <geom type="sphere" size="0.015" pos="0 0 -0.03" mass="0.02"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="10" ctrlrange="-1 1"/>
    <motor joint="elbow" gear="10" ctrlrange="-1 1"/>
    <motor joint="wrist" gear="1" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
