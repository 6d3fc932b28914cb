<!-- fRI body: a PA-10-like 7-DOF arm, a Barrett-like three-finger hand with fingertip pads,
     a wrist force/torque sensor, an eye-in-hand verging stereo pair, a dark table and one light
     object (its geometry is replaced per trial by robot_sim.scene).  World frame: z up, metres,
     origin at the arm's base on the table top (z = 0), objects in front along +x.
     Hand frame (site "palm"): origin at the palm face centre, z = approach (out of the palm),
     y = from the thumb towards fingers 2 and 3, x = y × z.
     Camera-head frame (body "head"): the cyclopean eye; x = image right, y = image up,
     z = backwards (MuJoCo camera convention; the view direction is -z). -->
<mujoco model="fri_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <size memory="8M"/>
  <visual>
    <global offwidth="1280" offheight="960" fovy="45"/>
    <quality shadowsize="0"/>
    <rgba haze="0 0 0 1" fog="0 0 0 1"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <joint damping="2" armature="0.1"/>
    <geom contype="0" conaffinity="0" rgba="0.16 0.16 0.17 1" solref="0.004 1"/>
    <site group="4"/>
    <position kp="3000" dampratio="1"/>
    <default class="link">
      <geom type="capsule" mass="2"/>
    </default>
    <default class="finger">
      <joint damping="0.05" armature="0.002"/>
      <geom type="capsule" size="0.009" mass="0.05" contype="1" conaffinity="1" condim="4"
            friction="1 0.02 0.0001" rgba="0.22 0.22 0.24 1"/>
      <position kp="12" dampratio="1" forcerange="-3 3"/>
    </default>
    <default class="pad">
      <geom type="box" size="0.011 0.003 0.022" mass="0.01" contype="1" conaffinity="1"
            condim="4" friction="1.2 0.02 0.0001" rgba="0.3 0.22 0.2 1"/>
    </default>
    <default class="eye">
      <joint damping="0.02" armature="0.005" range="-0.6 0.6"/>
      <geom type="cylinder" size="0.012 0.015" mass="0.02" rgba="0.1 0.1 0.1 1"/>
      <position kp="4" dampratio="1"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0.6 0 2.0" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6"
           specular="0 0 0" castshadow="false"/>
    <!-- a black floor under the table, so that an object pushed off it comes to rest -->
    <geom name="floor" type="plane" pos="0.6 0 -0.75" size="4 4 0.1" rgba="0 0 0 1"
          contype="1" conaffinity="1" condim="3"/>
    <geom name="table" type="box" pos="0.6 0 -0.02" size="1.0 1.0 0.02" rgba="0.06 0.06 0.07 1"
          contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001"/>

    <body name="base" pos="0 0 0">
      <geom name="base_geom" type="cylinder" pos="0 0 0.025" size="0.09 0.025" mass="10"/>
      <body name="link1" pos="0 0 0.05" gravcomp="1">
        <joint name="j1" axis="0 0 1" range="-3.09 3.09"/>
        <geom name="link1_geom" type="cylinder" pos="0 0 0.15" size="0.07 0.15" mass="6"/>
        <body name="link2" pos="0 0 0.30" gravcomp="1">
          <joint name="j2" axis="0 1 0" range="-1.64 1.64"/>
          <geom name="shoulder_geom" type="sphere" size="0.07" mass="3"/>
          <body name="link3" pos="0 0 0" gravcomp="1">
            <joint name="j3" axis="0 0 1" range="-3.04 3.04"/>
            <geom name="upperarm_geom" class="link" fromto="0 0 0.05 0 0 0.45" size="0.05" mass="4"/>
            <body name="link4" pos="0 0 0.50" gravcomp="1">
              <joint name="j4" axis="0 1 0" range="-2.39 2.39"/>
              <geom name="elbow_geom" type="sphere" size="0.055" mass="2"/>
              <body name="link5" pos="0 0 0" gravcomp="1">
                <joint name="j5" axis="0 0 1" range="-4.45 4.45"/>
                <geom name="forearm_geom" class="link" fromto="0 0 0.05 0 0 0.45" size="0.04" mass="2.5"/>
                <body name="link6" pos="0 0 0.50" gravcomp="1">
                  <joint name="j6" axis="0 1 0" range="-2.88 2.88" armature="0.05"/>
                  <geom name="wrist_geom" type="sphere" size="0.045" mass="1"/>
                  <body name="link7" pos="0 0 0" gravcomp="1">
                    <joint name="j7" axis="0 0 1" range="-4.45 4.45" armature="0.05"/>
                    <geom name="flange_geom" type="cylinder" pos="0 0 0.03" size="0.045 0.03" mass="0.5"/>
                    <!-- wrist F/T sensor between arm and hand -->
                    <body name="hand" pos="0 0 0.06" gravcomp="1">
                      <site name="ft_site" pos="0 0 0" size="0.005"/>
                      <geom name="palm_geom" type="box" pos="0 0 0.0225" size="0.045 0.05 0.0225" mass="0.8"
                            contype="1" conaffinity="1" condim="4" friction="1 0.02 0.0001"
                            rgba="0.2 0.2 0.22 1"/>
                      <site name="palm" pos="0 0 0.045" size="0.005"/>
                      <!-- the palm's cushion (the fleshy pad of a palm): it stands 20 mm proud of the
                           palm face between the finger roots, so an object wider than the gap between
                           them can still press the palm; the palm's tactile array lies on its face.
                           Soft tissue the fingers fold over: it touches the object (contype 2 meets
                           the object's conaffinity bit 2) but not the fingers or the table. -->
                      <geom name="palm_cushion" type="box" pos="0 0 0.055" size="0.03 0.02 0.01" mass="0.02"
                            contype="2" conaffinity="0" condim="4" friction="1.2 0.02 0.0001"
                            rgba="0.3 0.22 0.2 1"/>
                      <!-- camera head on a bracket on the thumb side (hand -y); image up = hand +y, so when
                           looking down at an object the hand is above the eyes -->
                      <geom name="bracket_geom" type="box" pos="0 -0.09 0.0" size="0.02 0.04 0.01" mass="0.05"/>
                      <body name="head" pos="0 -0.13 0" quat="0 0 1 0">
                        <site name="cyclops" pos="0 0 0" size="0.004"/>
                        <geom name="head_geom" type="box" size="0.05 0.015 0.012" pos="0 0 0.02" mass="0.1"/>
                        <body name="eye_left" pos="-0.0325 0 0">
                          <joint name="pan_left" class="eye" axis="0 1 0"/>
                          <geom name="eye_left_geom" class="eye" pos="0 0 0.0"/>
                          <camera name="cam_left" pos="0 0 0" fovy="45"/>
                        </body>
                        <body name="eye_right" pos="0.0325 0 0">
                          <joint name="pan_right" class="eye" axis="0 1 0"/>
                          <geom name="eye_right_geom" class="eye" pos="0 0 0.0"/>
                          <camera name="cam_right" pos="0 0 0" fovy="45"/>
                        </body>
                      </body>
                      <!-- finger 1: the thumb, fixed on the -y side, closes towards +y -->
                      <body name="f1_prox" pos="0 -0.032 0.045">
                        <joint name="f1_j1" class="finger" axis="-1 0 0" range="-0.8 2.2"/>
                        <geom name="f1_prox_geom" class="finger" fromto="0 0 0.005 0 0 0.07"/>
                        <body name="f1_dist" pos="0 0 0.075">
                          <joint name="f1_j2" class="finger" axis="-1 0 0" range="-0.8 2.2"/>
                          <geom name="f1_dist_geom" class="finger" size="0.008" fromto="0 0 0.004 0 0 0.05"/>
                          <geom name="f1_pad" class="pad" pos="0 0.007 0.03"/>
                          <site name="f1_tip" pos="0 0.010 0.03" size="0.003"/>
                          <site name="f1_end" pos="0 0 0.058" size="0.003"/>
                        </body>
                      </body>
                      <!-- fingers 2 and 3 on the +y side; spread rotates them about the palm normal -->
                      <body name="f2_base" pos="0.026 0.032 0.045">
                        <joint name="f2_spread" class="finger" axis="0 0 -1" range="-0.05 3.2"/>
                        <geom name="f2_knuckle_geom" type="cylinder" size="0.011 0.006" mass="0.03"/>
                        <body name="f2_prox" pos="0 0 0">
                          <joint name="f2_j1" class="finger" axis="1 0 0" range="-0.8 2.2"/>
                          <geom name="f2_prox_geom" class="finger" fromto="0 0 0.005 0 0 0.07"/>
                          <body name="f2_dist" pos="0 0 0.075">
                            <joint name="f2_j2" class="finger" axis="1 0 0" range="-0.8 2.2"/>
                            <geom name="f2_dist_geom" class="finger" size="0.008" fromto="0 0 0.004 0 0 0.05"/>
                            <geom name="f2_pad" class="pad" pos="0 -0.007 0.03"/>
                            <site name="f2_tip" pos="0 -0.010 0.03" size="0.003"/>
                          <site name="f2_end" pos="0 0 0.058" size="0.003"/>
                          </body>
                        </body>
                      </body>
                      <body name="f3_base" pos="-0.026 0.032 0.045">
                        <joint name="f3_spread" class="finger" axis="0 0 1" range="-0.05 3.2"/>
                        <geom name="f3_knuckle_geom" type="cylinder" size="0.011 0.006" mass="0.03"/>
                        <body name="f3_prox" pos="0 0 0">
                          <joint name="f3_j1" class="finger" axis="1 0 0" range="-0.8 2.2"/>
                          <geom name="f3_prox_geom" class="finger" fromto="0 0 0.005 0 0 0.07"/>
                          <body name="f3_dist" pos="0 0 0.075">
                            <joint name="f3_j2" class="finger" axis="1 0 0" range="-0.8 2.2"/>
                            <geom name="f3_dist_geom" class="finger" size="0.008" fromto="0 0 0.004 0 0 0.05"/>
                            <geom name="f3_pad" class="pad" pos="0 -0.007 0.03"/>
                            <site name="f3_tip" pos="0 -0.010 0.03" size="0.003"/>
                          <site name="f3_end" pos="0 0 0.058" size="0.003"/>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- the object: geometry, mass and friction are set per trial -->
    <body name="object" pos="0.7 0 0.06">
      <freejoint name="object_free"/>
      <geom name="object_geom" type="box" size="0.03 0.03 0.06" mass="0.15" rgba="0.92 0.92 0.9 1"
            contype="1" conaffinity="3" condim="4" friction="1 0.02 0.0001"/>
    </body>
  </worldbody>

  <contact>
    <exclude body1="hand" body2="f1_prox"/>
    <exclude body1="hand" body2="f2_prox"/>
    <exclude body1="hand" body2="f3_prox"/>
    <exclude body1="f1_prox" body2="f1_dist"/>
    <exclude body1="f2_prox" body2="f2_dist"/>
    <exclude body1="f3_prox" body2="f3_dist"/>
  </contact>

  <equality>
    <!-- one motor per finger: the distal joint follows the proximal one -->
    <joint name="f1_couple" joint1="f1_j2" joint2="f1_j1" polycoef="0 0.5 0 0 0" solref="0.004 1"/>
    <joint name="f2_couple" joint1="f2_j2" joint2="f2_j1" polycoef="0 0.5 0 0 0" solref="0.004 1"/>
    <joint name="f3_couple" joint1="f3_j2" joint2="f3_j1" polycoef="0 0.5 0 0 0" solref="0.004 1"/>
    <!-- one spread angle for fingers 2 and 3, symmetric about the thumb's plane -->
    <joint name="spread_couple" joint1="f3_spread" joint2="f2_spread" polycoef="0 1 0 0 0" solref="0.004 1"/>
  </equality>

  <actuator>
    <position name="a1" joint="j1"/>
    <position name="a2" joint="j2"/>
    <position name="a3" joint="j3"/>
    <position name="a4" joint="j4"/>
    <position name="a5" joint="j5" kp="1500"/>
    <position name="a6" joint="j6" kp="1000"/>
    <position name="a7" joint="j7" kp="600"/>
    <position name="a_f1" class="finger" joint="f1_j1"/>
    <position name="a_f2" class="finger" joint="f2_j1"/>
    <position name="a_f3" class="finger" joint="f3_j1"/>
    <position name="a_spread" class="finger" joint="f2_spread" kp="20" forcerange="-5 5"/>
    <!-- the breakaway (Barrett's TorqueSwitch): when a finger's proximal link is stopped by the
         object, its coupling lets go and the distal link goes on closing with this torque (N·m),
         wrapping the object; idle (0) otherwise -->
    <motor name="a_f1_wrap" joint="f1_j2" ctrlrange="-0.5 0.5"/>
    <motor name="a_f2_wrap" joint="f2_j2" ctrlrange="-0.5 0.5"/>
    <motor name="a_f3_wrap" joint="f3_j2" ctrlrange="-0.5 0.5"/>
    <position name="a_pan_left" class="eye" joint="pan_left"/>
    <position name="a_pan_right" class="eye" joint="pan_right"/>
  </actuator>

  <sensor>
    <force name="wrist_force" site="ft_site"/>
    <torque name="wrist_torque" site="ft_site"/>
  </sensor>
</mujoco>
