<!--
  The human's right hand: a mocap body (palm + four fingers + thumb + wrist and a 12 cm forearm stub:
  the rest of the arm, which would bend at the elbow, is not modelled, so a rigid forearm cannot
  pass through the seated figure), moved by the human agent through data.mocap_pos / data.mocap_quat.

  Frame: origin at the palm centre; x points from the wrist to the finger tips, z out of the back of
  the hand (palm faces -z, i.e. down when the hand is level). Site `grasp` is where a grasped cube's
  centre sits.

  Visual geoms (group 1, the group no other geom of the cell uses) never collide. The light barrier
  sees these geoms themselves (palm, fingers); group 1 lets it tell the hand from anything else in
  its beam. `grasp` is where the centre of a held cube sits: under the finger tips, which rest on
  the cube's top face (the middle finger 1 mm above it). Grasping is done by a weld equality per cube
  (switched with eq_active), see jahir_sim.cell.
-->
<mujoco model="hand">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="hand">
      <geom contype="0" conaffinity="0" group="1" density="0" material="hand/skin"/>
      <site group="4" rgba="0.9 0.2 0.9 1" size="0.006"/>
      <default class="hand_finger">
        <geom type="capsule" size="0.0085"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="hand/skin" rgba="0.87 0.69 0.56 1" specular="0.1"/>
    <material name="hand/sleeve" rgba="0.2 0.3 0.5 1"/>
  </asset>

  <worldbody>
    <body name="hand" mocap="true" childclass="hand">
      <geom name="palm" type="box" size="0.045 0.042 0.013" pos="0 0 0.006"/>
      <geom name="wrist" type="capsule" size="0.03" fromto="-0.05 0 0.008 -0.09 0 0.012"/>
      <geom name="forearm" type="capsule" size="0.036" fromto="-0.09 0 0.012 -0.21 0 0.04" material="hand/sleeve"/>
      <geom name="index_1" class="hand_finger" fromto="0.045 0.03 0.004 0.078 0.032 -0.006"/>
      <geom name="index_2" class="hand_finger" fromto="0.078 0.032 -0.006 0.095 0.033 -0.03"/>
      <geom name="middle_1" class="hand_finger" fromto="0.045 0.01 0.004 0.083 0.01 -0.006"/>
      <geom name="middle_2" class="hand_finger" fromto="0.083 0.01 -0.006 0.1 0.01 -0.032"/>
      <geom name="ring_1" class="hand_finger" fromto="0.045 -0.01 0.004 0.08 -0.011 -0.006"/>
      <geom name="ring_2" class="hand_finger" fromto="0.08 -0.011 -0.006 0.096 -0.012 -0.03"/>
      <geom name="little_1" class="hand_finger" size="0.0075" fromto="0.043 -0.03 0.004 0.07 -0.033 -0.006"/>
      <geom name="little_2" class="hand_finger" size="0.0075" fromto="0.07 -0.033 -0.006 0.083 -0.035 -0.026"/>
      <geom name="thumb_1" class="hand_finger" size="0.01" fromto="-0.015 0.04 0.0 0.01 0.06 -0.015"/>
      <geom name="thumb_2" class="hand_finger" size="0.0095" fromto="0.01 0.06 -0.015 0.03 0.065 -0.035"/>
      <site name="grasp" pos="0.085 0.0 -0.064"/>
    </body>
  </worldbody>
</mujoco>
