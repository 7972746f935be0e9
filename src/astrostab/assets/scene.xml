<!--
  Space-station capsule (paper Section 4): closed box, interior exactly 4.0 x 1.5 x 1.8 m
  (L x W x H) centred on the world origin, zero gravity, 1 kHz physics.
  Walls are inward-facing planes: their positions are the interior faces.
  The robot is included from astronaut.xml; the sensors below are everything the MDP reads
  (DESIGN.md: the MDP reads only qpos, qvel and sensordata).
  `astrostab model --export PATH` writes this scene as one self-contained MJCF file.
-->
<mujoco model="astrostab_capsule">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 0" integrator="implicitfast" cone="elliptic"
          solver="Newton" iterations="50" ls_iterations="20" tolerance="1e-8">
    <flag warmstart="enable"/>
  </option>
  <size memory="4M"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="panel" type="2d" builtin="checker" rgb1="0.55 0.58 0.62" rgb2="0.48 0.5 0.55"
             width="256" height="256"/>
    <material name="wall" texture="panel" texrepeat="4 4" reflectance="0.05"/>
  </asset>
  <default>
    <default class="wall">
      <geom type="plane" contype="2" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
            material="wall" group="2"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 0.85" dir="0 0 -1" diffuse="0.6 0.6 0.6"/>
    <geom name="wall_floor" class="wall" pos="0 0 -0.9" zaxis="0 0 1" size="2.0 0.75 0.05"/>
    <geom name="wall_ceiling" class="wall" pos="0 0 0.9" zaxis="0 0 -1" size="2.0 0.75 0.05"/>
    <geom name="wall_left" class="wall" pos="0 0.75 0" zaxis="0 -1 0" size="2.0 0.9 0.05"/>
    <geom name="wall_right" class="wall" pos="0 -0.75 0" zaxis="0 1 0" size="2.0 0.9 0.05"
          group="3"/>
    <geom name="wall_front" class="wall" pos="2.0 0 0" zaxis="-1 0 0" size="0.9 0.75 0.05"/>
    <geom name="wall_back" class="wall" pos="-2.0 0 0" zaxis="1 0 0" size="0.9 0.75 0.05"/>
    <camera name="side" pos="0 -0.74 0.1" xyaxes="1 0 0 0 0.3 1" fovy="100"/>
    <camera name="track" mode="trackcom" pos="-1.6 -0.6 0.5" xyaxes="0.35 -0.94 0 0.3 0.11 0.95" fovy="80"/>
  </worldbody>

  <include file="astronaut.xml"/>

  <sensor>
    <!-- base state: orientation in the world frame, velocities in the base frame -->
    <framequat name="base_quat" objtype="body" objname="torso"/>
    <gyro name="base_ang_vel" site="imu"/>
    <velocimeter name="base_lin_vel" site="imu"/>
    <!-- four contact limbs: found flag + net contact force (any partner), Table 1 / Table 2 -->
    <contact name="left_hand_contact" geom1="left_hand" data="found force" reduce="netforce"/>
    <contact name="right_hand_contact" geom1="right_hand" data="found force" reduce="netforce"/>
    <contact name="left_foot_contact" geom1="left_foot" data="found force" reduce="netforce"/>
    <contact name="right_foot_contact" geom1="right_foot" data="found force" reduce="netforce"/>
    <!-- the same limbs against the capsule walls only: bracing (our optional shaping term) -->
    <contact name="left_hand_wall" geom1="left_hand" body2="world" data="found" reduce="mindist"/>
    <contact name="right_hand_wall" geom1="right_hand" body2="world" data="found" reduce="mindist"/>
    <contact name="left_foot_wall" geom1="left_foot" body2="world" data="found" reduce="mindist"/>
    <contact name="right_foot_wall" geom1="right_foot" body2="world" data="found" reduce="mindist"/>
    <!-- termination 1: head or torso against the capsule (world body) -->
    <contact name="head_wall_contact" geom1="head" body2="world" data="found" reduce="mindist"/>
    <contact name="chest_wall_contact" geom1="chest" body2="world" data="found" reduce="mindist"/>
    <contact name="pelvis_wall_contact" geom1="pelvis" body2="world" data="found" reduce="mindist"/>
    <!-- any robot geom against the capsule: used to reject randomized starts that touch a wall -->
    <contact name="robot_wall_contact" subtree1="torso" body2="world" data="found" reduce="mindist"/>
    <!-- eq. (5) torques actually applied (after force limits), Table 2 "joint torques" -->
    <actuatorfrc name="left_arm_shoulder_pitch_torque" actuator="left_arm_shoulder_pitch"/>
    <actuatorfrc name="left_arm_shoulder_roll_torque" actuator="left_arm_shoulder_roll"/>
    <actuatorfrc name="left_arm_shoulder_yaw_torque" actuator="left_arm_shoulder_yaw"/>
    <actuatorfrc name="left_arm_elbow_pitch_torque" actuator="left_arm_elbow_pitch"/>
    <actuatorfrc name="left_arm_elbow_roll_torque" actuator="left_arm_elbow_roll"/>
    <actuatorfrc name="left_arm_wrist_pitch_torque" actuator="left_arm_wrist_pitch"/>
    <actuatorfrc name="left_arm_wrist_roll_torque" actuator="left_arm_wrist_roll"/>
    <actuatorfrc name="right_arm_shoulder_pitch_torque" actuator="right_arm_shoulder_pitch"/>
    <actuatorfrc name="right_arm_shoulder_roll_torque" actuator="right_arm_shoulder_roll"/>
    <actuatorfrc name="right_arm_shoulder_yaw_torque" actuator="right_arm_shoulder_yaw"/>
    <actuatorfrc name="right_arm_elbow_pitch_torque" actuator="right_arm_elbow_pitch"/>
    <actuatorfrc name="right_arm_elbow_roll_torque" actuator="right_arm_elbow_roll"/>
    <actuatorfrc name="right_arm_wrist_pitch_torque" actuator="right_arm_wrist_pitch"/>
    <actuatorfrc name="right_arm_wrist_roll_torque" actuator="right_arm_wrist_roll"/>
    <actuatorfrc name="left_leg_hip_pitch_torque" actuator="left_leg_hip_pitch"/>
    <actuatorfrc name="left_leg_hip_roll_torque" actuator="left_leg_hip_roll"/>
    <actuatorfrc name="left_leg_hip_yaw_torque" actuator="left_leg_hip_yaw"/>
    <actuatorfrc name="left_leg_knee_torque" actuator="left_leg_knee"/>
    <actuatorfrc name="left_leg_ankle_pitch_torque" actuator="left_leg_ankle_pitch"/>
    <actuatorfrc name="left_leg_ankle_roll_torque" actuator="left_leg_ankle_roll"/>
    <actuatorfrc name="right_leg_hip_pitch_torque" actuator="right_leg_hip_pitch"/>
    <actuatorfrc name="right_leg_hip_roll_torque" actuator="right_leg_hip_roll"/>
    <actuatorfrc name="right_leg_hip_yaw_torque" actuator="right_leg_hip_yaw"/>
    <actuatorfrc name="right_leg_knee_torque" actuator="right_leg_knee"/>
    <actuatorfrc name="right_leg_ankle_pitch_torque" actuator="right_leg_ankle_pitch"/>
    <actuatorfrc name="right_leg_ankle_roll_torque" actuator="right_leg_ankle_roll"/>
  </sensor>
</mujoco>
