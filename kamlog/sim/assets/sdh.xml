<!--
  Schunk Dexterous Hand (SDH), built from the URDF numbers of ipa320/schunk_modular_robotics
  (schunk_description/urdf/sdh/sdh.urdf.xacro) (ipa320/schunk_modular_robotics; docs/sources.md). No public MJCF of the
  SDH exists; the collision geometry below is a fast primitive approximation of the URDF meshes.

  Frames and names follow the URDF without its "sdh_" prefix:
    palm            hand root, a mocap body (see below); z is the palm axis = approach direction
    finger_11/12/13 knuckle, proximal, distal link of finger 1 (SDHLibrary finger 2, axes 0, 5, 6)
    finger_21/22/23 knuckle, proximal, distal link of finger 2 (SDHLibrary finger 0, axes 0, 1, 2)
    thumb_1/2/3     fixed knuckle, proximal, distal link of the thumb (SDHLibrary finger 1, axes 3, 4)
    grasp_frame     site at 0 0 0.15 from the palm base (URDF grasp_link): the pose g of docs/method.md
    tip_frame       site at 0 0 0.22 (URDF tip_link)
  Joints: knuckle (axis 0 of the SDH) rotates finger_11 about +z; finger_21 rotates about -z and is
  coupled to it one-to-one (URDF mimic, multiplier 1) by a joint equality, so 8 hinges carry 7 DOF.
  Positive proximal/distal angles close toward the palm axis. knuckle = 0: the coupled fingers are
  parallel and oppose the thumb; pi/3: all three point at the centre; pi/2: the two face each other.

  The palm is a mocap body with jointed children (not a free body welded to a mocap): the arm holds
  the palm rigidly in the paper's setting, a weld would add 6 DOF of compliance that must settle
  before every grasp, and the pose of the grasp frame is then exact. Hand-hand collisions are off
  (hand geoms contype 1, conaffinity 0; objects use conaffinity 1).

  Contact parameters follow DexGraspBench's hand values (JYChen18/DexGraspBench, src/util/hand_util.py): condim 4
  (torsional friction), friction 1.0 (rubber fingers, GraspIt!'s table), solref 0.005 1,
  solimp 0.5 0.99 1e-4. Scene options (timestep, integrator, cone) are set in kamlog/sim/scene.py.

  Actuators: position servos, force-limited so that fingers stall on contact at 2.1 N m (proximal)
  and 1.4 N m (distal), the SDH's joint torques as commonly quoted from its data sheet (not verified
  against an offline copy). The servos are stiff (kp 40 N m/rad) with a reflected rotor inertia
  (armature 0.002 kg m^2) because the SDH's geared joints do not yield under load below their force
  limit; a compliant servo (kp 10) let a 1 kg pan pivot 8-14 degrees in a pinch that the stiff one
  holds within 5. Joint damping 0.3 N m s/rad keeps the servo near critical damping at dt = 0.004 s.

  Masses and COMs are the URDF inertials (schunk_description/urdf/sdh/sdh.urdf.xacro). The URDF gives no finger inertia tensors
  (and copies the proximal COM into the distal link): finger inertias are those of solid boxes of the
  links' measured mesh extents, and the distal COM is the centre of its mesh extent.
-->
<mujoco model="schunk_sdh">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.004" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="sdh">
      <joint type="hinge" axis="0 1 0" range="-1.5707963 1.5707963" damping="0.3" armature="0.002"/>
      <position kp="40" forcerange="-2.1 2.1" ctrlrange="-1.5707963 1.5707963"/>
      <geom contype="1" conaffinity="0" condim="4" friction="1 0.005 0.0001" solref="0.005 1"
        solimp="0.5 0.99 0.0001" rgba="0.75 0.75 0.78 1"/>
      <site group="4" size="0.004" rgba="1 0.3 0.3 1"/>
      <default class="knuckle">
        <joint axis="0 0 1" range="0 1.5707963" damping="0.5" armature="0.001"/>
        <position kp="50" forcerange="-5 5" ctrlrange="0 1.5707963"/>
        <geom type="cylinder" size="0.0225 0.00825" pos="0 0 0.00825" rgba="0.35 0.35 0.38 1"/>
      </default>
      <default class="palm">
        <geom type="box" size="0.057 0.0615 0.037" pos="-0.010 0 0.037" rgba="0.35 0.35 0.38 1"/>
      </default>
      <default class="proximal">
        <geom type="capsule" size="0.014" fromto="0 0 0 0 0 0.0865"/>
      </default>
      <default class="distal">
        <position forcerange="-1.4 1.4"/>
        <!-- Back and tip of the distal link (mesh: x +-0.014, y -0.014..0.017, z -0.014..0.0685). -->
        <geom type="capsule" size="0.013" fromto="0 0.0015 0 0 0.0015 0.0555"/>
      </default>
      <default class="pad">
        <!-- Rubber pad on the inner (+x) face, proud of the capsule so that it takes the contacts. -->
        <geom type="box" size="0.0025 0.0125 0.024" pos="0.0125 0.0015 0.032" rgba="0.15 0.15 0.15 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="palm" mocap="true" childclass="sdh">
      <inertial pos="0 0 0.0386" mass="1.0288" diaginertia="1.1896e-3 1.1889e-3 1.5636e-3"/>
      <geom name="palm" class="palm"/>
      <site name="grasp_frame" pos="0 0 0.15"/>
      <site name="tip_frame" pos="0 0 0.22"/>

      <body name="finger_11" pos="0.01905 0.033 0.0745" quat="0 0 0 1">
        <inertial pos="0 0.0022 0.0122" mass="0.047" diaginertia="9.5e-6 9.5e-6 1.19e-5"/>
        <joint name="knuckle" class="knuckle"/>
        <geom name="finger_1_knuckle" class="knuckle"/>
        <body name="finger_12" pos="0 0 0.0165">
          <inertial pos="0.00075 0 0.0430" mass="0.167" diaginertia="1.50e-4 1.50e-4 2.18e-5"/>
          <joint name="finger_12"/>
          <geom name="finger_1_proximal" class="proximal"/>
          <body name="finger_13" pos="0 0 0.0865">
            <inertial pos="0 0.0015 0.02725" mass="0.0929" diaginertia="6.0e-5 5.87e-5 1.35e-5"/>
            <joint name="finger_13"/>
            <geom name="finger_1_distal" class="distal"/>
            <geom name="finger_1_pad" class="pad"/>
            <site name="finger_1_tip" pos="0 0 0.0685"/>
          </body>
        </body>
      </body>

      <body name="finger_21" pos="0.01905 -0.033 0.0745" quat="0 0 0 1">
        <inertial pos="0 0.0022 0.0122" mass="0.047" diaginertia="9.5e-6 9.5e-6 1.19e-5"/>
        <joint name="finger_21" class="knuckle" axis="0 0 -1"/>
        <geom name="finger_2_knuckle" class="knuckle"/>
        <body name="finger_22" pos="0 0 0.0165">
          <inertial pos="0.00075 0 0.0430" mass="0.167" diaginertia="1.50e-4 1.50e-4 2.18e-5"/>
          <joint name="finger_22"/>
          <geom name="finger_2_proximal" class="proximal"/>
          <body name="finger_23" pos="0 0 0.0865">
            <inertial pos="0 0.0015 0.02725" mass="0.0929" diaginertia="6.0e-5 5.87e-5 1.35e-5"/>
            <joint name="finger_23"/>
            <geom name="finger_2_distal" class="distal"/>
            <geom name="finger_2_pad" class="pad"/>
            <site name="finger_2_tip" pos="0 0 0.0685"/>
          </body>
        </body>
      </body>

      <body name="thumb_1" pos="-0.03811 0 0.0745">
        <inertial pos="0 0.0022 0.0122" mass="0.047" diaginertia="9.5e-6 9.5e-6 1.19e-5"/>
        <geom name="thumb_knuckle" class="knuckle"/>
        <body name="thumb_2" pos="0 0 0.0165">
          <inertial pos="0.00075 0 0.0430" mass="0.167" diaginertia="1.50e-4 1.50e-4 2.18e-5"/>
          <joint name="thumb_2"/>
          <geom name="thumb_proximal" class="proximal"/>
          <body name="thumb_3" pos="0 0 0.0865">
            <inertial pos="0 0.0015 0.02725" mass="0.0929" diaginertia="6.0e-5 5.87e-5 1.35e-5"/>
            <joint name="thumb_3"/>
            <geom name="thumb_distal" class="distal"/>
            <geom name="thumb_pad" class="pad"/>
            <site name="thumb_tip" pos="0 0 0.0685"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- URDF mimic: finger_21 = knuckle (both axes as in the URDF, so y = x). -->
    <joint name="knuckle_coupling" joint1="finger_21" joint2="knuckle" polycoef="0 1 0 0 0"
      solref="0.005 1"/>
  </equality>

  <actuator>
    <position name="knuckle" class="knuckle" joint="knuckle"/>
    <position name="finger_12" class="sdh" joint="finger_12"/>
    <position name="finger_13" class="distal" joint="finger_13"/>
    <position name="finger_22" class="sdh" joint="finger_22"/>
    <position name="finger_23" class="distal" joint="finger_23"/>
    <position name="thumb_2" class="sdh" joint="thumb_2"/>
    <position name="thumb_3" class="distal" joint="thumb_3"/>
  </actuator>
</mujoco>
