<!--
  tirl_agv: a small differential-drive AGV for cell-by-cell multi-robot motion.
  Every parameter, its unit and where it comes from: README.md beside this file.
  Frame: x forward, y left, z up; the body origin is on the floor under the wheel axle's midpoint,
  so an in-place turn pivots about the body origin (the cell centre).
  Visual geoms: group 2, no contacts.  Collision geoms: group 3.
  Contact bits: 1 = floor contacts (wheels, casters), 2 = bodies (chassis vs chassis and obstacles).
-->
<mujoco model="tirl_agv">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="agv">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" rgba="0.85 0.85 0.85 1"/>
      </default>
      <default class="chassis_collision">
        <geom group="3" type="box" contype="2" conaffinity="2" condim="3" density="0" rgba="0.5 0.5 0.9 0.4"/>
      </default>
      <default class="wheel_collision">
        <!-- a sphere touches the floor in one point; a cylinder would scrub at its two rims in turns -->
        <geom group="3" type="sphere" contype="1" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"
              density="0" rgba="0.2 0.2 0.2 0.4"/>
      </default>
      <default class="caster_collision">
        <!-- priority 1 makes the caster's own condim 1 (frictionless) and solref win over the floor's;
             the softer solref (0.05 s) models spring-loaded casters: the drive wheels carry ~77% of the weight -->
        <geom group="3" type="sphere" contype="1" conaffinity="0" condim="1" priority="1" friction="0 0 0"
              solref="0.05 1" density="0" rgba="0.2 0.2 0.2 0.4"/>
      </default>
      <default class="wheel">
        <!-- armature: motor/gearbox inertia reflected to the wheel; keeps implicitfast from letting a light wheel slip -->
        <joint type="hinge" axis="0 1 0" armature="0.005" damping="0.001"/>
      </default>
      <default class="wheel_drive">
        <velocity kv="2" forcerange="-0.5 0.5" ctrlrange="-25 25"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="agv">
      <freejoint name="root"/>
      <!-- chassis + battery + electronics as one rigid body: 4 kg box 0.24 x 0.20 x 0.115 m centred at z 0.0725 -->
      <inertial pos="0 0 0.0725" mass="4.0" diaginertia="0.01774 0.02361 0.03253"/>
      <!-- footprint: everything (wheels included) lies inside this 0.24 x 0.20 m box -->
      <geom name="collision_body" class="chassis_collision" size="0.12 0.10 0.0575" pos="0 0 0.0725"/>
      <geom name="caster_front" class="caster_collision" size="0.015" pos="0.095 0 0.015"/>
      <geom name="caster_rear" class="caster_collision" size="0.015" pos="-0.095 0 0.015"/>

      <geom name="deck" class="visual" type="box" size="0.12 0.10 0.02" pos="0 0 0.11" rgba="0.9 0.2 0.2 1"/>
      <geom name="frame" class="visual" type="box" size="0.12 0.06 0.0375" pos="0 0 0.0525" rgba="0.25 0.25 0.28 1"/>
      <geom name="nose" class="visual" type="box" size="0.012 0.07 0.012" pos="0.108 0 0.142" rgba="1 1 1 1"/>
      <geom name="lidar" class="visual" type="cylinder" size="0.03 0.012" pos="0.04 0 0.142" rgba="0.1 0.1 0.1 1"/>
      <geom name="caster_front_visual" class="visual" type="sphere" size="0.015" pos="0.095 0 0.015"
            rgba="0.6 0.6 0.6 1"/>
      <geom name="caster_rear_visual" class="visual" type="sphere" size="0.015" pos="-0.095 0 0.015"
            rgba="0.6 0.6 0.6 1"/>

      <body name="left_wheel" pos="0 0.08 0.04">
        <joint name="left_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.2" diaginertia="0.0000904 0.00016 0.0000904"/>
        <geom name="left_wheel_collision" class="wheel_collision" size="0.04"/>
        <geom name="left_wheel_visual" class="visual" type="cylinder" size="0.04 0.0125" zaxis="0 1 0"
              rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.08 0.04">
        <joint name="right_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.2" diaginertia="0.0000904 0.00016 0.0000904"/>
        <geom name="right_wheel_collision" class="wheel_collision" size="0.04"/>
        <geom name="right_wheel_visual" class="visual" type="cylinder" size="0.04 0.0125" zaxis="0 1 0"
              rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="left_wheel" class="wheel_drive" joint="left_wheel"/>
    <velocity name="right_wheel" class="wheel_drive" joint="right_wheel"/>
  </actuator>
</mujoco>
