<?xml version="1.0"?>
<!-- A UR5-like 6-DoF arm (Universal Robots UR5 kinematics: d1 0.089159, shoulder offset
     0.13585, a2 0.425, elbow offset 0.1197, a3 0.39225, d4 0.093, d5 0.09465, d6 0.0823, as in
     ur_description) with the parallel two-finger gripper of franka.urdf on its flange.
     Masses are the UR5's; collision shapes are simple primitives. Frames: z up, base on the
     world origin. -->
<robot name="ur5">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.04"/><mass value="4.0"/>
      <inertia ixx="0.0044" ixy="0" ixz="0" iyy="0.0044" iyz="0" izz="0.0072"/></inertial>
    <collision><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0"/><mass value="3.7"/>
      <inertia ixx="0.0103" ixy="0" ixz="0" iyy="0.0103" iyz="0" izz="0.0067"/></inertial>
    <collision><origin xyz="0 0.06 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.06" length="0.12"/></geometry></collision>
  </link>
  <link name="upper_arm_link">
    <inertial><origin xyz="0 0 0.28"/><mass value="8.39"/>
      <inertia ixx="0.2269" ixy="0" ixz="0" iyy="0.2269" iyz="0" izz="0.0151"/></inertial>
    <collision><origin xyz="0 0 0.2125"/><geometry><cylinder radius="0.055" length="0.42"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <inertial><origin xyz="0 0 0.25"/><mass value="2.33"/>
      <inertia ixx="0.0312" ixy="0" ixz="0" iyy="0.0312" iyz="0" izz="0.0041"/></inertial>
    <collision><origin xyz="0 0 0.196"/><geometry><cylinder radius="0.045" length="0.38"/></geometry></collision>
  </link>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 0.093 0"/><mass value="1.22"/>
      <inertia ixx="0.0022" ixy="0" ixz="0" iyy="0.0022" iyz="0" izz="0.0022"/></inertial>
    <collision><origin xyz="0 0.093 0"/><geometry><cylinder radius="0.04" length="0.1"/></geometry></collision>
  </link>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0.09465"/><mass value="1.22"/>
      <inertia ixx="0.0022" ixy="0" ixz="0" iyy="0.0022" iyz="0" izz="0.0022"/></inertial>
    <collision><origin xyz="0 0 0.09465" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.1"/></geometry></collision>
  </link>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0.06 0"/><mass value="0.19"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <collision><origin xyz="0 0.06 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.04"/></geometry></collision>
  </link>
  <link name="hand">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.73"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0024"/></inertial>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.04 0.20 0.05"/></geometry></collision>
  </link>
  <link name="leftfinger">
    <inertial><origin xyz="0 0.006 0.045"/><mass value="0.1"/>
      <inertia ixx="2.0e-5" ixy="0" ixz="0" iyy="2.0e-5" iyz="0" izz="8.0e-6"/></inertial>
    <collision><origin xyz="0 0.006 0.045"/><geometry><box size="0.02 0.012 0.045"/></geometry></collision>
  </link>
  <link name="rightfinger">
    <inertial><origin xyz="0 -0.006 0.045"/><mass value="0.1"/>
      <inertia ixx="2.0e-5" ixy="0" ixz="0" iyy="2.0e-5" iyz="0" izz="8.0e-6"/></inertial>
    <collision><origin xyz="0 -0.006 0.045"/><geometry><box size="0.02 0.012 0.045"/></geometry></collision>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><parent link="base_link"/><child link="shoulder_link"/>
    <axis xyz="0 0 1"/><limit lower="-6.2832" upper="6.2832" effort="150" velocity="3.15"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <origin xyz="0 0.13585 0" rpy="0 1.5708 0"/><parent link="shoulder_link"/><child link="upper_arm_link"/>
    <axis xyz="0 1 0"/><limit lower="-6.2832" upper="6.2832" effort="150" velocity="3.15"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><parent link="upper_arm_link"/><child link="forearm_link"/>
    <axis xyz="0 1 0"/><limit lower="-3.1416" upper="3.1416" effort="150" velocity="3.15"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <origin xyz="0 0 0.39225" rpy="0 1.5708 0"/><parent link="forearm_link"/><child link="wrist_1_link"/>
    <axis xyz="0 1 0"/><limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.2"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <origin xyz="0 0.093 0" rpy="0 0 0"/><parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <axis xyz="0 0 1"/><limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.2"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <axis xyz="0 1 0"/><limit lower="-6.2832" upper="6.2832" effort="28" velocity="3.2"/>
  </joint>
  <joint name="hand_joint" type="fixed">
    <origin xyz="0 0.0823 0" rpy="-1.5708 0 0"/><parent link="wrist_3_link"/><child link="hand"/>
  </joint>
  <joint name="finger_joint1" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><parent link="hand"/><child link="leftfinger"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="70" velocity="0.2"/>
  </joint>
  <joint name="finger_joint2" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><parent link="hand"/><child link="rightfinger"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="70" velocity="0.2"/>
  </joint>
</robot>
