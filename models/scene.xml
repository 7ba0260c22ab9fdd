<!-- The transport in a lit world with a floor and a sky; obstacles and goals are added in code. -->
<mujoco model="transport_scene">
  <include file="transport.xml"/>

  <statistic center="0 0 0" extent="8"/>

  <visual>
    <global offwidth="1920" offheight="1080" azimuth="-50" elevation="-25"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.45 0.6 0.8" rgb2="0.05 0.08 0.15"
      width="512" height="512"/>
    <texture name="floor_checker" type="2d" builtin="checker" mark="edge" rgb1="0.25 0.3 0.35"
      rgb2="0.15 0.18 0.22" markrgb="0.7 0.7 0.7" width="300" height="300"/>
    <material name="floor" texture="floor_checker" texuniform="true" texrepeat="1 1" reflectance="0.1"/>
    <material name="obstacle" rgba="0.85 0.25 0.2 0.45"/>
    <material name="goal" rgba="0.2 0.85 0.3 0.6"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 12" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6"/>
    <light name="fill" pos="6 -6 8" dir="-0.5 0.5 -0.7" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" pos="0 0 -6.5" size="0 0 0.05" material="floor" group="0"/>
  </worldbody>
</mujoco>
