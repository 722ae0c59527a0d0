<!-- fbconstrain point-mass maze (docs/tasks-and-costs.md): a ±0.3 arena split into four rooms by a central
     cross, joined by 0.12-wide gaps. Only the walls collide with the mass; the floor does not. Wall contacts
     use MuJoCo's default contact (condim 3, friction 1), as ExORL's maze does: a mass pushed along a wall
     is slowed by friction. -->
<mujoco model="point_mass_maze">
  <option timestep="0.02"/>

  <default>
    <joint type="slide" limited="true" range="-.29 .29" damping="1"/>
    <motor gear=".1" ctrlrange="-1 1" ctrllimited="true"/>
    <geom contype="1" conaffinity="1"/>
  </default>

  <worldbody>
    <light name="light" pos="0 0 1"/>
    <geom name="ground" type="plane" pos="0 0 0" size=".3 .3 .1" contype="0" conaffinity="0"/>
    <geom name="wall_x" type="plane" pos="-.3 0 .02" zaxis="1 0 0" size=".02 .3 .02"/>
    <geom name="wall_y" type="plane" pos="0 -.3 .02" zaxis="0 1 0" size=".3 .02 .02"/>
    <geom name="wall_neg_x" type="plane" pos=".3 0 .02" zaxis="-1 0 0" size=".02 .3 .02"/>
    <geom name="wall_neg_y" type="plane" pos="0 .3 .02" zaxis="0 -1 0" size=".3 .02 .02"/>
    <!-- The central cross: x in [-0.02, 0.02], y in [-0.18, 0.18], and its transpose; 0.04 high. -->
    <geom name="cross_ns" type="box" pos="0 0 .02" size=".02 .18 .02"/>
    <geom name="cross_ew" type="box" pos="0 0 .02" size=".18 .02 .02"/>

    <body name="pointmass" pos="0 0 .01">
      <joint name="root_x" pos="0 0 0" axis="1 0 0"/>
      <joint name="root_y" pos="0 0 0" axis="0 1 0"/>
      <geom name="pointmass" type="sphere" size=".01" mass=".3"/>
    </body>

    <geom name="target" pos="0 0 .01" type="sphere" size=".015" contype="0" conaffinity="0"/>
  </worldbody>

  <tendon>
    <fixed name="t1">
      <joint joint="root_x" coef="1"/>
      <joint joint="root_y" coef="0"/>
    </fixed>
    <fixed name="t2">
      <joint joint="root_x" coef="0"/>
      <joint joint="root_y" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="t1" tendon="t1"/>
    <motor name="t2" tendon="t2"/>
  </actuator>
</mujoco>
