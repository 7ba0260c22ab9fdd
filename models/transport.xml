<!--
  Two quadrotors carrying a rigid rod (Sec. V of "Multi-UAV Safe Collaborative Transportation Based
  on Adaptive Control Barrier Function").

  Kinematic tree: the rod is the root body on a free joint; each drone is a child body on a ball joint
  at one end of the rod, so the distance between the drone centres is exactly the rod length (no
  equality constraint). Drone 1 sits at the rod's -x end, drone 2 at its +x end: the rod's x axis
  points from drone 1 to drone 2.

  Forces: per drone three actuators act at the drone site along the world axes (site transmission
  with refsite="world_ref"); force = ctrl - theta * v with ctrl in [N], so MuJoCo applies the true
  linear drag of model (24) at every physics step without a Python callback.

  The numbers here are defaults for a 1 m, 1 kg rod and 1 kg drones with theta = 1 N s/m;
  mj_transport/mjcf_model.py sets them from a scenario.
-->
<mujoco model="transport">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81" density="0" viscosity="0"/>

  <default>
    <default class="transport">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" material="drone_body"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" density="0" condim="3" rgba="0.5 0.5 0.9 0.3"/>
      </default>
      <default class="thrust">
        <general gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 -1"
          ctrllimited="false" forcelimited="false"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="drone_body" rgba="0.15 0.15 0.18 1"/>
    <material name="drone1_mark" rgba="0.9 0.35 0.1 1"/>
    <material name="drone2_mark" rgba="0.1 0.5 0.9 1"/>
    <material name="rotor" rgba="0.6 0.6 0.65 0.8"/>
    <material name="rod" rgba="0.85 0.7 0.2 1"/>
  </asset>

  <worldbody>
    <site name="world_ref" pos="0 0 0" size="0.01" group="5"/>
    <camera name="overview" mode="fixed" pos="9 -12 9" xyaxes="0.8 0.6 0 -0.33 0.44 0.83" fovy="45"/>

    <body name="rod" pos="-3.5 -5 -5">
      <freejoint name="rod_free"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.0003 0.0834 0.0834"/>
      <geom name="rod_visual" class="visual" type="capsule" size="0.015" fromto="-0.5 0 0 0.5 0 0"
        material="rod"/>
      <geom name="rod_collision" class="collision" type="capsule" size="0.025" fromto="-0.5 0 0 0.5 0 0"/>
      <site name="rod_center" pos="0 0 0" size="0.01" group="5"/>
      <camera name="follow" mode="trackcom" pos="0 -4 2.2" xyaxes="1 0 0 0 0.482 0.876" fovy="50"/>

      <body name="drone1" pos="-0.5 0 0">
        <joint name="drone1_ball" type="ball"/>
        <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.018"/>
        <geom name="drone1_hull" class="visual" type="box" size="0.06 0.06 0.025"/>
        <geom name="drone1_top" class="visual" type="box" size="0.03 0.03 0.012" pos="0 0 0.035"
          material="drone1_mark"/>
        <geom name="drone1_arm_a" class="visual" type="capsule" size="0.01" fromto="-0.09 -0.09 0 0.09 0.09 0"/>
        <geom name="drone1_arm_b" class="visual" type="capsule" size="0.01" fromto="-0.09 0.09 0 0.09 -0.09 0"/>
        <geom name="drone1_rotor1" class="visual" type="cylinder" size="0.045 0.004" pos="0.09 0.09 0.015"
          material="rotor"/>
        <geom name="drone1_rotor2" class="visual" type="cylinder" size="0.045 0.004" pos="-0.09 0.09 0.015"
          material="rotor"/>
        <geom name="drone1_rotor3" class="visual" type="cylinder" size="0.045 0.004" pos="-0.09 -0.09 0.015"
          material="rotor"/>
        <geom name="drone1_rotor4" class="visual" type="cylinder" size="0.045 0.004" pos="0.09 -0.09 0.015"
          material="rotor"/>
        <geom name="drone1_collision" class="collision" type="sphere" size="0.15"/>
        <site name="drone1_site" pos="0 0 0" size="0.01" group="5"/>
        <site name="drone1_ball_site" pos="0 0 0" size="0.01" group="5"/>
      </body>

      <body name="drone2" pos="0.5 0 0">
        <joint name="drone2_ball" type="ball"/>
        <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.018"/>
        <geom name="drone2_hull" class="visual" type="box" size="0.06 0.06 0.025"/>
        <geom name="drone2_top" class="visual" type="box" size="0.03 0.03 0.012" pos="0 0 0.035"
          material="drone2_mark"/>
        <geom name="drone2_arm_a" class="visual" type="capsule" size="0.01" fromto="-0.09 -0.09 0 0.09 0.09 0"/>
        <geom name="drone2_arm_b" class="visual" type="capsule" size="0.01" fromto="-0.09 0.09 0 0.09 -0.09 0"/>
        <geom name="drone2_rotor1" class="visual" type="cylinder" size="0.045 0.004" pos="0.09 0.09 0.015"
          material="rotor"/>
        <geom name="drone2_rotor2" class="visual" type="cylinder" size="0.045 0.004" pos="-0.09 0.09 0.015"
          material="rotor"/>
        <geom name="drone2_rotor3" class="visual" type="cylinder" size="0.045 0.004" pos="-0.09 -0.09 0.015"
          material="rotor"/>
        <geom name="drone2_rotor4" class="visual" type="cylinder" size="0.045 0.004" pos="0.09 -0.09 0.015"
          material="rotor"/>
        <geom name="drone2_collision" class="collision" type="sphere" size="0.15"/>
        <site name="drone2_site" pos="0 0 0" size="0.01" group="5"/>
        <site name="drone2_ball_site" pos="0 0 0" size="0.01" group="5"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="drone1_fx" class="thrust" site="drone1_site" refsite="world_ref" gear="1 0 0 0 0 0"/>
    <general name="drone1_fy" class="thrust" site="drone1_site" refsite="world_ref" gear="0 1 0 0 0 0"/>
    <general name="drone1_fz" class="thrust" site="drone1_site" refsite="world_ref" gear="0 0 1 0 0 0"/>
    <general name="drone2_fx" class="thrust" site="drone2_site" refsite="world_ref" gear="1 0 0 0 0 0"/>
    <general name="drone2_fy" class="thrust" site="drone2_site" refsite="world_ref" gear="0 1 0 0 0 0"/>
    <general name="drone2_fz" class="thrust" site="drone2_site" refsite="world_ref" gear="0 0 1 0 0 0"/>
  </actuator>

  <sensor>
    <framepos name="drone1_pos" objtype="site" objname="drone1_site"/>
    <framelinvel name="drone1_vel" objtype="site" objname="drone1_site"/>
    <framepos name="drone2_pos" objtype="site" objname="drone2_site"/>
    <framelinvel name="drone2_vel" objtype="site" objname="drone2_site"/>
    <force name="drone1_rod_force" site="drone1_ball_site"/>
    <force name="drone2_rod_force" site="drone2_ball_site"/>
  </sensor>

  <keyframe>
    <key name="rest" qpos="-3.5 -5 -5 1 0 0 0 1 0 0 0 1 0 0 0" ctrl="0 0 14.715 0 0 14.715"/>
  </keyframe>
</mujoco>
