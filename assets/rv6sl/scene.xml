<!-- The RV-6SL alone on a floor, for inspection: python -m mujoco.viewer --mjcf assets/rv6sl/scene.xml -->
<mujoco model="rv6sl scene">
  <include file="rv6sl.xml"/>

  <statistic center="0 0 0.6" extent="1.2"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.78 0.84 0.9" rgb2="0.35 0.4 0.48" width="256" height="1536"/>
    <texture name="groundplane" type="2d" builtin="checker" mark="edge" rgb1="0.46 0.47 0.49" rgb2="0.44 0.45 0.47"
             markrgb="0.4 0.41 0.43" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
  </worldbody>
</mujoco>
