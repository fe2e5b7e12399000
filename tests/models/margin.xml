<!-- Geoms on both sides of sim.contacts: task's margin (contacts.MARGIN = 0.05 m), for
     tests/test_contact_margin.py: the arm's sphere (radius 0.1 at x = 0.5 when j = 0) has an
     environment sphere 0.04 m away (inside) and one 0.12 m away (outside); out of the arm's reach a
     free ball rests 0.04 m above the floor (inside) and another hovers 0.12 m above it (outside).
     'beyond' sits 0.04 m outside the hand's circle at j = 0.5 rad (0.185 m away at j = 0).
     Outside is 0.12, not 0.06: contacts.near raises both geoms' margins to MARGIN and MuJoCo C
     detects a pair within the sum of the two, so today's effective threshold is 2 x MARGIN. -->
<mujoco model="margin">
  <worldbody>
    <geom name="floor" type="box" size="0.5 0.5 0.05" pos="3 0 -0.05"/>
    <geom name="inside" type="sphere" size="0.1" pos="0.5 0.24 0"/>
    <geom name="outside" type="sphere" size="0.1" pos="0.5 -0.32 0"/>
    <geom name="beyond" type="sphere" size="0.1" pos="0.649413 0.354771 0"/>
    <body name="arm">
      <joint name="j" type="hinge" axis="0 0 1"/>
      <geom name="hand" type="sphere" size="0.1" pos="0.5 0 0" mass="1"/>
    </body>
    <body name="low_ball" pos="2.8 0 0.14">
      <freejoint/>
      <geom name="low" type="sphere" size="0.1" mass="0.1"/>
    </body>
    <body name="high_ball" pos="3.2 0 0.22">
      <freejoint/>
      <geom name="high" type="sphere" size="0.1" mass="0.1"/>
    </body>
  </worldbody>
  <actuator><motor joint="j"/></actuator>
</mujoco>
