<mujoco model="space_robot_scene">
  <include file="space_robot.xml"/>

  <statistic center="1.3 0 0" extent="3.5"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="-140" elevation="-25"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.02 0.02 0.06" rgb2="0 0 0" width="512" height="512"/>
  </asset>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
  </worldbody>
</mujoco>
