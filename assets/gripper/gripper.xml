<!--
  Parallel two-finger gripper (pneumatic-style industrial gripper, primitive geoms) for the RV-6SL flange.

  Frame: the root body sits on the flange (DH frame 6), z pointing away from the flange.
  Fingers: two slide joints (left along +y, right along -y), coupled by an equality so they move
  symmetrically; one position actuator `fingers` drives the fixed tendon `split` = mean finger
  travel, i.e. ctrl = half the gap between the pads, in metres:
      ctrl = 0.04  -> fully open (80 mm gap)
      ctrl = 0.0   -> closing; on a 45 mm cube the pads stop at 22.5 mm and squeeze with
                      kp * 0.0225 = 45 N on the tendon (about 22 N normal force per pad).
  Site `tcp` is the grasp centre between the pads: a held cube's centre sits there.
  Collision: only the pads and the palm collide, and only with cubes (contype 4 / conaffinity 2); the
  cell (jahir_sim.cell.builder) adds the static scenery and the cubes (conaffinity 1 | 2) for every
  gripper geom.
  All masses are ESTIMATES (see ../rv6sl/README.md).
-->
<mujoco model="gripper">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gripper">
      <geom contype="0" conaffinity="0" group="2" density="0" material="gripper/metal"/>
      <site group="4" rgba="0.2 0.8 0.2 1" size="0.006"/>
      <joint type="slide" range="0 0.04" armature="0.01" damping="2"/>
      <default class="gripper_collision">
        <!-- Cubes have contype 2: pads and palm only ever check pairs with cubes. condim 3: a pad
             touches a cube face at 4 points (box on box), whose spread carries the twist about the
             pad's normal; torsional friction (condim 4) is for single-point contacts. -->
        <geom contype="4" conaffinity="2" group="0" condim="3" friction="1.2 0.02 0.001"
              solref="0.004 1" solimp="0.95 0.99 0.001" priority="1" material="gripper/pad"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="gripper/metal" rgba="0.55 0.57 0.6 1" specular="0.6" shininess="0.6"/>
    <material name="gripper/dark" rgba="0.12 0.12 0.13 1" specular="0.2"/>
    <material name="gripper/pad" rgba="0.1 0.1 0.1 1"/>
    <material name="gripper/accent" rgba="0.1 0.35 0.75 1"/>
  </asset>

  <worldbody>
    <body name="gripper_base" childclass="gripper" gravcomp="1">
      <inertial pos="0 0 0.05" mass="0.6" diaginertia="0.0008 0.0006 0.0005"/>
      <geom name="adapter" type="cylinder" size="0.032 0.01" pos="0 0 0.01" material="gripper/dark"/>
      <geom name="housing" type="box" size="0.032 0.055 0.028" pos="0 0 0.048"/>
      <geom name="housing_stripe" type="box" size="0.0325 0.02 0.01" pos="0 0 0.048" material="gripper/accent"/>
      <geom name="guide" type="box" size="0.018 0.062 0.006" pos="0 0 0.082" material="gripper/dark"/>
      <site name="tcp" pos="0 0 0.135"/>

      <body name="finger_left" pos="0 0 0.088" gravcomp="1">
        <inertial pos="0 0.012 0.03" mass="0.05" diaginertia="2e-5 2e-5 5e-6"/>
        <joint name="finger_left" axis="0 1 0"/>
        <geom name="finger_left_jaw" type="box" size="0.012 0.006 0.036" pos="0 0.012 0.036"/>
        <geom name="finger_left_root" type="box" size="0.014 0.012 0.008" pos="0 0.014 0.004" material="gripper/dark"/>
        <geom name="finger_left_pad" class="gripper_collision" type="box" size="0.011 0.003 0.02" pos="0 0.003 0.047"/>
      </body>
      <body name="finger_right" pos="0 0 0.088" gravcomp="1">
        <inertial pos="0 -0.012 0.03" mass="0.05" diaginertia="2e-5 2e-5 5e-6"/>
        <joint name="finger_right" axis="0 -1 0"/>
        <geom name="finger_right_jaw" type="box" size="0.012 0.006 0.036" pos="0 -0.012 0.036"/>
        <geom name="finger_right_root" type="box" size="0.014 0.012 0.008" pos="0 -0.014 0.004" material="gripper/dark"/>
        <geom name="finger_right_pad" class="gripper_collision" type="box" size="0.011 0.003 0.02" pos="0 -0.003 0.047"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="split">
      <joint joint="finger_left" coef="0.5"/>
      <joint joint="finger_right" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_coupling" joint1="finger_left" joint2="finger_right" solref="0.005 1"/>
  </equality>

  <actuator>
    <position name="fingers" tendon="split" kp="2000" kv="40" ctrlrange="0 0.04" forcerange="-60 60"/>
  </actuator>
</mujoco>
