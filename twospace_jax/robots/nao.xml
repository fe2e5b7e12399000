<!--
  NAO H25 right arm (body version V3.3 / V4 kinematics), fixed torso.

  Sources (Aldebaran / SoftBank NAO documentation):
  * Links, "H25 - Links - V3.3" (doc.aldebaran.com, family/nao_h25/links_h25_v33): the torso frame
    has X towards NAO's front, Y from right to left, Z up. Left arm: Torso -> LShoulderPitch
    (0, 98, 100) mm, LShoulderRoll -> LElbowYaw (105, 15, 0) mm, LElbowRoll -> LWristYaw
    (55.95, 0, 0) mm; ShoulderOffsetY 98, ShoulderOffsetZ 100, UpperArmLength 105,
    ElbowOffsetY 15, LowerArmLength 55.95, HandOffsetX 57.75, HandOffsetZ 12.31 mm.
    The right arm is the mirror image (y -> -y): ShoulderOffsetY and ElbowOffsetY are NEGATIVE.
  * Joints, "Joints V4.0" / "H25 - Joints": RShoulderPitch about Y, RShoulderRoll about Z,
    RElbowYaw about X, RElbowRoll about Z, RWristYaw about X. In the zero posture the arm points
    forwards (+X) and all joint frames share the torso orientation, so every axis below is a
    torso axis. Sign check for the right arm: RShoulderRoll < 0 swings the arm outwards (-Y),
    RElbowRoll > 0 bends the forearm inwards (+Y), matching the V3.3/V4 ranges
    RShoulderRoll -1.3265..0.3142 and RElbowRoll 0.0349..1.5446 rad.
  * Masses: about 0.09 kg (shoulder), 0.16 (bicep), 0.065 (elbow), 0.078 (forearm), 0.185 (hand),
    the DESIGN.md values (close to the published V4 masses). The bicep's centre of mass
    (20.67, -3.88, 3.62) mm is the published V3.2 right-bicep value; the other centres of mass and
    all inertias are our approximations (a sphere or solid cylinder of the link's size), not the
    published matrices.
  * armature: reflected rotor inertia of the geared servos. NAO's arm joints use small DC motors
    (rotor ~1e-7 kg m^2) behind reductions of roughly 150:1, so about 150^2 * 1e-7 = 2e-3 kg m^2
    per joint: an estimate, not a datasheet value. It dominates the tiny link inertias (the hand
    about its own axis is ~6e-5 kg m^2) and is what lets one PD gain serve all five joints at a
    10 ms physics step.

  Simulation choices (why): contacts off and no joint-limit constraints (limited="false"), so the
  model has no constraint rows and MJX skips the solver entirely; the joint ranges live in
  twospace_jax/robot.py and references are clipped to them. gravcomp="1" cancels gravity on every
  link (MJX implements body gravcomp, the tests compare it with MuJoCo C), so the PD loop only has
  to fight inertia. implicitfast integrates the actuators' velocity gain (kd) implicitly.
  Actuators: force = gain*ctrl + bias0 + bias1*q + bias2*qd with gain 1 and bias (0, -kp, -kd),
  ctrl = kp*q_ref + kd*qd_ref; robot.mj_model() writes kp and kd, the values here are placeholders.
  Geoms are visual only (contype = conaffinity = 0).
-->
<mujoco model="nao_right_arm">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.01" integrator="implicitfast" gravity="0 0 -9.81" iterations="1" ls_iterations="1">
    <flag contact="disable" constraint="disable" warmstart="disable"/>
  </option>

  <default>
    <joint limited="false" armature="0.002" damping="0"/>
    <geom contype="0" conaffinity="0" group="1" rgba="0.85 0.85 0.9 1"/>
    <general gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 -5 -0.3"
             ctrllimited="false" forcelimited="false"/>
  </default>

  <worldbody>
    <light pos="0.3 -0.3 0.8" dir="-0.3 0.3 -1"/>
    <!-- Torso: the "Torso" reference point of the Aldebaran link tables, fixed to the world. -->
    <body name="torso" pos="0 0 0">
      <geom name="torso" type="box" size="0.035 0.06 0.08" pos="-0.01 0 0.04" density="0" rgba="0.9 0.9 0.95 1"/>

      <!-- Torso -> RShoulderPitch: (0, -ShoulderOffsetY, ShoulderOffsetZ) = (0, -98, 100) mm. -->
      <body name="RShoulder" gravcomp="1" pos="0 -0.098 0.100">
        <joint name="RShoulderPitch" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="0.09" diaginertia="2.3e-5 2.3e-5 2.3e-5"/>
        <geom type="sphere" size="0.022" rgba="0.3 0.3 0.35 1"/>

        <!-- RShoulderPitch -> RShoulderRoll: (0, 0, 0). -->
        <body name="RBicep" gravcomp="1" pos="0 0 0">
          <joint name="RShoulderRoll" type="hinge" axis="0 0 1"/>
          <inertial pos="0.02067 -0.00388 0.00362" mass="0.16" diaginertia="5.0e-5 1.7e-4 1.7e-4"/>
          <geom type="capsule" fromto="0 0 0 0.105 -0.015 0" size="0.022"/>

          <!-- RShoulderRoll -> RElbowYaw: (UpperArmLength, -ElbowOffsetY, 0) = (105, -15, 0) mm. -->
          <body name="RElbow" gravcomp="1" pos="0.105 -0.015 0">
            <joint name="RElbowYaw" type="hinge" axis="1 0 0"/>
            <inertial pos="-0.02 0 0" mass="0.065" diaginertia="1.0e-5 2.0e-5 2.0e-5"/>
            <geom type="sphere" size="0.02" rgba="0.3 0.3 0.35 1"/>

            <!-- RElbowYaw -> RElbowRoll: (0, 0, 0). -->
            <body name="RForeArm" gravcomp="1" pos="0 0 0">
              <joint name="RElbowRoll" type="hinge" axis="0 0 1"/>
              <inertial pos="0.025 0 0" mass="0.078" diaginertia="1.6e-5 2.8e-5 2.8e-5"/>
              <geom type="capsule" fromto="0 0 0 0.05595 0 0" size="0.019"/>

              <!-- RElbowRoll -> RWristYaw: (LowerArmLength, 0, 0) = (55.95, 0, 0) mm. -->
              <body name="RHand" gravcomp="1" pos="0.05595 0 0">
                <joint name="RWristYaw" type="hinge" axis="1 0 0"/>
                <inertial pos="0.035 0 0" mass="0.185" diaginertia="5.8e-5 1.0e-4 1.0e-4"/>
                <geom type="box" size="0.03 0.012 0.022" pos="0.03 0 -0.005" rgba="0.3 0.3 0.35 1"/>
                <!-- End effector: HandOffsetX = 57.75 mm along the forearm axis. (NAOqi's "RArm"
                     effector adds -HandOffsetZ = -12.31 mm in z; we keep the hand axis point.) -->
                <site name="ee" pos="0.05775 0 0" size="0.008" rgba="1 0.3 0.2 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- One PD actuator per joint, in chain order (robot.py relies on actuator i <-> joint i). -->
    <general name="RShoulderPitch" joint="RShoulderPitch"/>
    <general name="RShoulderRoll" joint="RShoulderRoll"/>
    <general name="RElbowYaw" joint="RElbowYaw"/>
    <general name="RElbowRoll" joint="RElbowRoll"/>
    <general name="RWristYaw" joint="RWristYaw"/>
  </actuator>
</mujoco>
