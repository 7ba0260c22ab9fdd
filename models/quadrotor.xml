<!--
  A thrust-level quadrotor (quad-X), in the style of MuJoCo Menagerie's Skydio X2 and Crazyflie.

  Frame: body x forward, y left, z up (thrust axis); the body origin is the centre of mass. Four rotors
  at (±a, ±a, 0) on sites of class "rotor"; rotor i is a `general` actuator on its site whose gear
  "0 0 1 0 0 ±c" makes a thrust T_i along the body z axis at the rotor and a yaw moment ±c T_i about
  it (c: yaw moment per newton of thrust [m]; rotors 1 and 2 spin counter-clockwise seen from
  above, so their reaction moment is -c T, rotors 3 and 4 clockwise, +c T):

      rotor 1 front-right (+a, -a)  CCW      rotor 3 front-left (+a, +a)  CW
      rotor 2 rear-left   (-a, +a)  CCW      rotor 4 rear-right (-a, -a)  CW      (PX4's quad-X order)

  Motor lag: each actuator is first-order filter dynamics (dyntype filterexact, dynprm = motor time
  constant tau): the actuator state is the rotor's thrust [N], d(act)/dt = (ctrl - act) / tau, the force
  is act (gain 1, no bias); ctrl and act are limited to [0, max thrust]; actearly makes the force use
  the state after this step's update, so the lag adds no step of delay.

  MuJoCo's fluid drag is off (density = viscosity = 0): the true drag of the transport is the one the
  plant injects (mj_transport/mjcf_model.py), exactly, and nothing else.

  Standalone this file flies on its free joint ("free"); mj_transport/mjcf_model.py attaches the body
  "quadrotor" at each end of the transport's rod, replaces the free joint by a ball joint at the hook
  site and sets the numbers below from the scenario (plant.quadrotor): mass, inertia, arm length,
  max thrust, motor time constant, yaw moment coefficient, hook offset. The numbers here are its
  defaults: a 1 kg drone with J = diag(0.025, 0.025, 0.030) kg m^2 (PX4-SIH quad-X), 8 N per rotor.
-->
<mujoco model="quadrotor">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81" density="0" viscosity="0"/>

  <default>
    <default class="quadrotor">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" material="frame"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" density="0" condim="3" rgba="0.5 0.5 0.9 0.3"/>
      </default>
      <default class="rotor">
        <site type="cylinder" size="0.01 0.002" group="5"/>
      </default>
      <default class="propeller">
        <geom type="cylinder" size="0.0635 0.003" group="2" contype="0" conaffinity="0" density="0"
          material="propeller"/>
      </default>
      <default class="motor">
        <general dyntype="filterexact" dynprm="0.03" gaintype="fixed" gainprm="1" biastype="none"
          ctrlrange="0 8" actlimited="true" actrange="0 8" actearly="true"/>
        <default class="motor_ccw">
          <general gear="0 0 1 0 0 -0.02"/>
        </default>
        <default class="motor_cw">
          <general gear="0 0 1 0 0 0.02"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.15 0.18 1"/>
    <material name="top_mark" rgba="0.9 0.35 0.1 1"/>
    <material name="propeller" rgba="0.6 0.6 0.65 0.6"/>
    <material name="propeller_front" rgba="0.9 0.3 0.2 0.6"/>
  </asset>

  <worldbody>
    <body name="quadrotor" pos="0 0 1" childclass="quadrotor">
      <freejoint name="free"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.025 0.025 0.030"/>
      <geom name="hull" class="visual" type="box" size="0.06 0.05 0.025"/>
      <geom name="top" class="visual" type="box" size="0.03 0.03 0.012" pos="0 0 0.035" material="top_mark"/>
      <geom name="arm_a" class="visual" type="capsule" size="0.01" fromto="-0.17 -0.17 0 0.17 0.17 0"/>
      <geom name="arm_b" class="visual" type="capsule" size="0.01" fromto="-0.17 0.17 0 0.17 -0.17 0"/>
      <geom name="hook_line" class="visual" type="capsule" size="0.004" fromto="0 0 -0.025 0 0 -0.05"/>
      <geom name="propeller1" class="propeller" pos="0.17 -0.17 0.015" material="propeller_front"/>
      <geom name="propeller2" class="propeller" pos="-0.17 0.17 0.015"/>
      <geom name="propeller3" class="propeller" pos="0.17 0.17 0.015" material="propeller_front"/>
      <geom name="propeller4" class="propeller" pos="-0.17 -0.17 0.015"/>
      <geom name="collision" class="collision" type="box" size="0.2335 0.2335 0.03" pos="0 0 0"/>
      <site name="rotor1" class="rotor" pos="0.17 -0.17 0"/>
      <site name="rotor2" class="rotor" pos="-0.17 0.17 0"/>
      <site name="rotor3" class="rotor" pos="0.17 0.17 0"/>
      <site name="rotor4" class="rotor" pos="-0.17 -0.17 0"/>
      <site name="imu" pos="0 0 0" size="0.01" group="5"/>
      <site name="com" pos="0 0 0" size="0.01" group="5"/>
      <site name="hook" pos="0 0 -0.05" size="0.01" group="5"/>
    </body>
  </worldbody>

  <actuator>
    <general name="rotor1" class="motor_ccw" site="rotor1"/>
    <general name="rotor2" class="motor_ccw" site="rotor2"/>
    <general name="rotor3" class="motor_cw" site="rotor3"/>
    <general name="rotor4" class="motor_cw" site="rotor4"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
  </sensor>
</mujoco>
