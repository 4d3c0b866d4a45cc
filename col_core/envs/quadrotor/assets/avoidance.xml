<!--
  col: quadrotor collision avoidance through a forest corridor (CyberSteer, SPEC §6).

  CHANGED FILE NOTICE (Apache-2.0, section 4b): the quadrotor body below is derived from
  the MuJoCo Menagerie's Skydio X2 model (skydio_x2/x2.xml, Copyright Google DeepMind,
  Apache-2.0; licence in LICENSE.skydio_x2 beside this file), with the same changes as in
  quadrotor.xml (primitive visual geoms, rotor 3/4 reaction-torque signs swapped so that roll
  and yaw are independent), and: the timestep is 1/240 s (12 physics steps per 20 Hz control
  step); the downward camera was removed (the env casts its forward depth rays itself); the
  landing scene was replaced by a corridor: ground, two side walls, and the trees that the env
  adds at load time (``n_trees`` vertical cylinders, placed anew at every reset).

  Units: metres, kilograms, seconds. World frame: z up, +x along the course (the flight
  direction), +y to the left. The course runs from x = 0 to x = 50 between the walls at
  y = +-6 m (the env reads the walls' inner faces and the course length from here).
-->
<mujoco model="col_quadrotor_avoidance">
  <compiler autolimits="true"/>

  <option timestep="0.004166666666666667" density="1.225" viscosity="1.8e-5"/>

  <default>
    <default class="x2">
      <geom mass="0"/>
      <motor ctrlrange="0 13"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0"/>
      </default>
      <default class="collision">
        <geom group="3" type="box" rgba="0.5 0.5 0.5 0"/>
        <default class="rotor">
          <geom type="ellipsoid" size=".13 .13 .01"/>
        </default>
      </default>
      <site group="5"/>
    </default>
  </default>

  <worldbody>
    <geom name="ground" type="plane" size="80 20 0.1" pos="25 0 0" rgba="0.36 0.45 0.32 1"/>
    <!-- Side walls: inner faces at y = +-6 m, from x = -10 to x = 70 (past the course's end). -->
    <geom name="wall_left" type="box" size="40 0.1 4" pos="30 6.1 4" rgba="0.6 0.6 0.62 1"/>
    <geom name="wall_right" type="box" size="40 0.1 4" pos="30 -6.1 4" rgba="0.6 0.6 0.62 1"/>
    <site name="course_start" pos="0 0 0"/>
    <site name="course_end" pos="50 0 0"/>

    <body name="x2" pos="0 0 2" childclass="x2">
      <freejoint name="x2_free"/>
      <site name="imu" pos="0 0 .02"/>
      <!-- Origin of the forward depth rays (the env casts them from here along body +x). -->
      <site name="depth_origin" pos=".2 0 .05"/>
      <geom name="vis_body" class="visual" type="box" size=".11 .05 .035" pos="0 0 .045" rgba="0.15 0.15 0.18 1"/>
      <geom name="vis_arm1" class="visual" type="capsule" fromto="0 0 .05 -.14 -.18 .05" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_arm2" class="visual" type="capsule" fromto="0 0 .05 -.14 .18 .05" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_arm3" class="visual" type="capsule" fromto="0 0 .06 .14 .18 .08" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_arm4" class="visual" type="capsule" fromto="0 0 .06 .14 -.18 .08" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_rotor1" class="visual" type="cylinder" size=".12 .004" pos="-.14 -.18 .055" rgba="0.85 0.2 0.2 0.6"/>
      <geom name="vis_rotor2" class="visual" type="cylinder" size=".12 .004" pos="-.14 .18 .055" rgba="0.85 0.2 0.2 0.6"/>
      <geom name="vis_rotor3" class="visual" type="cylinder" size=".12 .004" pos=".14 .18 .085" rgba="0.2 0.6 0.9 0.6"/>
      <geom name="vis_rotor4" class="visual" type="cylinder" size=".12 .004" pos=".14 -.18 .085" rgba="0.2 0.6 0.9 0.6"/>
      <geom class="collision" size=".06 .027 .02" pos=".04 0 .02"/>
      <geom class="collision" size=".06 .027 .02" pos=".04 0 .06"/>
      <geom class="collision" size=".05 .027 .02" pos="-.07 0 .065"/>
      <geom class="collision" size=".023 .017 .01" pos="-.137 .008 .065" quat="1 0 0 1"/>
      <geom name="rotor1" class="rotor" pos="-.14 -.18 .05" mass=".25"/>
      <geom name="rotor2" class="rotor" pos="-.14 .18 .05" mass=".25"/>
      <geom name="rotor3" class="rotor" pos=".14 .18 .08" mass=".25"/>
      <geom name="rotor4" class="rotor" pos=".14 -.18 .08" mass=".25"/>
      <geom size=".16 .04 .02" pos="0 0 0.02" type="ellipsoid" mass=".325" group="3" contype="0" conaffinity="0" rgba="0 0 0 0"/>
      <site name="thrust1" pos="-.14 -.18 .05"/>
      <site name="thrust2" pos="-.14 .18 .05"/>
      <site name="thrust3" pos=".14 .18 .08"/>
      <site name="thrust4" pos=".14 -.18 .08"/>
    </body>
  </worldbody>

  <actuator>
    <motor class="x2" name="thrust1" site="thrust1" gear="0 0 1 0 0 -.0201"/>
    <motor class="x2" name="thrust2" site="thrust2" gear="0 0 1 0 0  .0201"/>
    <motor class="x2" name="thrust3" site="thrust3" gear="0 0 1 0 0 -.0201"/>
    <motor class="x2" name="thrust4" site="thrust4" gear="0 0 1 0 0  .0201"/>
  </actuator>
</mujoco>
