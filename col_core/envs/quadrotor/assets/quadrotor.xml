<!--
  col: quadrotor landing on a ground vehicle.

  CHANGED FILE NOTICE (Apache-2.0, section 4b): the quadrotor body below is derived from
  the MuJoCo Menagerie's Skydio X2 model (skydio_x2/x2.xml, Copyright Google DeepMind,
  Apache-2.0; licence in LICENSE.skydio_x2 beside this file). Changes made by the col
  authors: the textured mesh visual was replaced by primitive visual geoms; the timestep was
  shortened to 1/252 s (24 physics steps per 10.5 Hz control step); a downward camera site
  was added; the hover keyframe, light and tracking camera were removed; a ground plane and a
  static ground vehicle with a landing pad on its roof were added. Masses, collision geoms,
  rotor sites and motor force gears are the X2's; the sign of the reaction-torque gear of rotors
  3 and 4 was swapped so that diagonally opposite rotors spin the same way (with the X2's signs,
  both rotors on each side share a direction, which makes the roll and yaw torques linearly
  dependent: no mixer can then command roll and yaw independently).

  Units: metres, kilograms, seconds. World frame: z up; the pad centre is above the world origin.
-->
<mujoco model="col_quadrotor_landing">
  <compiler autolimits="true"/>

  <option timestep="0.003968253968253968" density="1.225" viscosity="1.8e-5"/>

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
    <geom name="ground" type="plane" size="60 60 0.1" rgba="0.36 0.45 0.32 1"/>

    <!-- Static ground vehicle (a van), its roof at z = 1.5 m, pad on the roof. -->
    <body name="vehicle" pos="0 0 0">
      <geom name="vehicle_body" type="box" size="2.0 0.95 0.55" pos="0 0 0.95" rgba="0.75 0.75 0.78 1"/>
      <geom name="vehicle_cab" type="box" size="0.4 0.9 0.3" pos="2.3 0 0.7" rgba="0.70 0.72 0.76 1"/>
      <geom name="wheel_fl" type="cylinder" size="0.4 0.15" pos="1.4 0.95 0.4" euler="90 0 0" rgba="0.1 0.1 0.1 1"/>
      <geom name="wheel_fr" type="cylinder" size="0.4 0.15" pos="1.4 -0.95 0.4" euler="90 0 0" rgba="0.1 0.1 0.1 1"/>
      <geom name="wheel_rl" type="cylinder" size="0.4 0.15" pos="-1.4 0.95 0.4" euler="90 0 0" rgba="0.1 0.1 0.1 1"/>
      <geom name="wheel_rr" type="cylinder" size="0.4 0.15" pos="-1.4 -0.95 0.4" euler="90 0 0" rgba="0.1 0.1 0.1 1"/>
      <!-- Landing pad: radius 0.5 m (the seed's success radius), 2 cm thick, top at z = 1.52 m. -->
      <geom name="pad" type="cylinder" size="0.5 0.01" pos="0 0 1.51" rgba="0.95 0.55 0.1 1"/>
      <site name="pad_centre" pos="0 0 1.52"/>
    </body>

    <body name="x2" pos="0 0 9.52" childclass="x2">
      <freejoint name="x2_free"/>
      <site name="imu" pos="0 0 .02"/>
      <!-- Downward camera: looks along body -z; image right = body -y, image up = body +x.
           fovy gives a 90 degree horizontal field of view at 320x240 (f = 160 px). -->
      <camera name="down" pos="0 0 0" xyaxes="0 -1 0 1 0 0" fovy="73.73979529168804"/>
      <!-- Primitive visual geoms standing in for the X2 mesh. -->
      <geom name="vis_body" class="visual" type="box" size=".11 .05 .035" pos="0 0 .045" rgba="0.15 0.15 0.18 1"/>
      <geom name="vis_arm1" class="visual" type="capsule" fromto="0 0 .05 -.14 -.18 .05" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_arm2" class="visual" type="capsule" fromto="0 0 .05 -.14 .18 .05" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_arm3" class="visual" type="capsule" fromto="0 0 .06 .14 .18 .08" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_arm4" class="visual" type="capsule" fromto="0 0 .06 .14 -.18 .08" size=".012" rgba="0.2 0.2 0.22 1"/>
      <geom name="vis_rotor1" class="visual" type="cylinder" size=".12 .004" pos="-.14 -.18 .055" rgba="0.85 0.2 0.2 0.6"/>
      <geom name="vis_rotor2" class="visual" type="cylinder" size=".12 .004" pos="-.14 .18 .055" rgba="0.85 0.2 0.2 0.6"/>
      <geom name="vis_rotor3" class="visual" type="cylinder" size=".12 .004" pos=".14 .18 .085" rgba="0.2 0.6 0.9 0.6"/>
      <geom name="vis_rotor4" class="visual" type="cylinder" size=".12 .004" pos=".14 -.18 .085" rgba="0.2 0.6 0.9 0.6"/>
      <!-- Collision and mass geoms: the X2's. -->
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
