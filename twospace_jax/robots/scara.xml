<!--
  4-DOF SCARA arm: revolute (z) - revolute (z) - prismatic (z, 0.2 m stroke) - revolute (z).

  Proportions of a mid-size industrial SCARA (600 mm reach class): links of 0.325 m and 0.275 m,
  a 0.2 m quill stroke (positive q3 moves the tool DOWN, the usual J3 convention), base column
  0.4 m high. Masses and inertias are our estimates for such an arm (a box or cylinder of each
  link's size), not a vendor's data: link 1 4.0 kg (carries the J2 motor), link 2 2.5 kg, quill
  1.0 kg, tool flange 0.5 kg. armature is the reflected inertia of the drives (rotor inertia times
  the square of the reduction, e.g. 1e-4 kg m^2 * 30^2 ~ 0.1 kg m^2 at J1; the ball-screw spline
  of J3 reflects about 0.5 kg): estimates again.

  Simulation choices (why) are those of nao.xml: no contacts, no joint-limit constraints (ranges
  live in twospace_jax/robot.py), gravcomp on every moving body, implicitfast, PD actuators with
  gain 1 and bias (0, -kp, -kd) written by robot.mj_model(); the gains here are placeholders.
  Geoms are visual only (contype = conaffinity = 0).
-->
<mujoco model="scara">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.01" integrator="implicitfast" gravity="0 0 -9.81" iterations="1" ls_iterations="1">
    <flag contact="disable" constraint="disable" warmstart="disable"/>
  </option>

  <default>
    <joint limited="false" damping="0"/>
    <geom contype="0" conaffinity="0" group="1" rgba="0.9 0.55 0.1 1"/>
    <general gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 -100 -10"
             ctrllimited="false" forcelimited="false"/>
  </default>

  <worldbody>
    <light pos="0.5 -0.5 1.5" dir="-0.3 0.3 -1"/>
    <body name="base" pos="0 0 0">
      <geom name="column" type="cylinder" size="0.08 0.2" pos="0 0 0.2" density="0" rgba="0.3 0.3 0.35 1"/>

      <!-- J1 on top of the column. -->
      <body name="link1" gravcomp="1" pos="0 0 0.4">
        <joint name="j1" type="hinge" axis="0 0 1" armature="0.1"/>
        <inertial pos="0.18 0 0" mass="4.0" diaginertia="3.3e-3 3.64e-2 3.73e-2"/>
        <geom type="box" size="0.1625 0.04 0.03" pos="0.1625 0 0.03"/>

        <!-- J2 at the end of link 1 (0.325 m). -->
        <body name="link2" gravcomp="1" pos="0.325 0 0">
          <joint name="j2" type="hinge" axis="0 0 1" armature="0.05"/>
          <inertial pos="0.14 0 0" mass="2.5" diaginertia="1.54e-3 1.63e-2 1.68e-2"/>
          <geom type="box" size="0.1375 0.035 0.025" pos="0.1375 0 0.085"/>

          <!-- J3: quill at the end of link 2 (0.275 m); axis -z so that q3 in [0, 0.2] lowers it. -->
          <body name="quill" gravcomp="1" pos="0.275 0 0">
            <joint name="j3" type="slide" axis="0 0 -1" armature="0.5"/>
            <inertial pos="0 0 0.05" mass="1.0" diaginertia="7.5e-3 7.5e-3 5.0e-5"/>
            <geom type="cylinder" size="0.01 0.15" pos="0 0 0.05" rgba="0.75 0.75 0.8 1"/>

            <!-- J4: tool rotation at the lower end of the quill. -->
            <body name="tool" gravcomp="1" pos="0 0 -0.1">
              <joint name="j4" type="hinge" axis="0 0 1" armature="0.01"/>
              <inertial pos="0 0 -0.02" mass="0.5" diaginertia="1.8e-4 1.8e-4 2.25e-4"/>
              <geom type="cylinder" size="0.03 0.02" pos="0 0 -0.02" rgba="0.3 0.3 0.35 1"/>
              <geom type="box" size="0.005 0.02 0.005" pos="0.02 0 -0.045" rgba="0.3 0.3 0.35 1"/>
              <!-- Tool tip, 5 cm below the flange. -->
              <site name="ee" pos="0 0 -0.05" size="0.008" rgba="1 0.3 0.2 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- One PD actuator per joint, in chain order (robot.py relies on actuator i <-> joint i). -->
    <general name="j1" joint="j1"/>
    <general name="j2" joint="j2"/>
    <general name="j3" joint="j3"/>
    <general name="j4" joint="j4"/>
  </actuator>
</mujoco>
