<?xml version="1.0"?>
<!-- A Franka-Emika-Panda-like 7-DoF arm with a parallel two-finger gripper.
     Kinematics (joint origins, axes, limits) are the Panda's (franka_description); masses are
     the Panda's rounded; collision shapes are simple primitives (no meshes). Frames: z up,
     base on the world origin. The tool centre point is 0.1034 m along the hand's z axis
     (declared in franka.toml). The fingers weigh 100 g (the Panda's: 15 g) so that contacts
     stay stiff at the 5 ms solver substep. -->
<robot name="franka">
  <link name="panda_link0">
    <inertial><origin xyz="-0.04 0 0.06"/><mass value="3.0"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.016"/></inertial>
    <collision><origin xyz="-0.03 0 0.08"/><geometry><cylinder radius="0.08" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <inertial><origin xyz="0 -0.03 -0.12"/><mass value="4.97"/>
      <inertia ixx="0.70" ixy="0" ixz="0" iyy="0.70" iyz="0" izz="0.009"/></inertial>
    <collision><origin xyz="0 0 -0.10"/><geometry><cylinder radius="0.06" length="0.22"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <inertial><origin xyz="0 -0.07 0.03"/><mass value="0.65"/>
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.028" iyz="0" izz="0.025"/></inertial>
    <collision><origin xyz="0 -0.10 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.06" length="0.22"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <inertial><origin xyz="0.04 0.02 -0.07"/><mass value="3.23"/>
      <inertia ixx="0.037" ixy="0" ixz="0" iyy="0.036" iyz="0" izz="0.011"/></inertial>
    <collision><origin xyz="0.04 0 -0.06"/><geometry><cylinder radius="0.06" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <inertial><origin xyz="-0.05 0.10 0.03"/><mass value="3.59"/>
      <inertia ixx="0.026" ixy="0" ixz="0" iyy="0.019" iyz="0" izz="0.029"/></inertial>
    <collision><origin xyz="-0.04 0.06 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.06" length="0.14"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <inertial><origin xyz="0 0.04 -0.11"/><mass value="1.23"/>
      <inertia ixx="0.036" ixy="0" ixz="0" iyy="0.028" iyz="0" izz="0.008"/></inertial>
    <collision><origin xyz="0 0.03 -0.13"/><geometry><cylinder radius="0.055" length="0.20"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <inertial><origin xyz="0.06 -0.01 0.01"/><mass value="1.67"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0.045 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.05" length="0.10"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <inertial><origin xyz="0.01 0.01 0.08"/><mass value="0.74"/>
      <inertia ixx="0.013" ixy="0" ixz="0" iyy="0.010" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.045" length="0.07"/></geometry></collision>
  </link>
  <link name="panda_hand">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.73"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0024"/></inertial>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.04 0.20 0.05"/></geometry></collision>
  </link>
  <link name="panda_leftfinger">
    <inertial><origin xyz="0 0.006 0.045"/><mass value="0.1"/>
      <inertia ixx="2.0e-5" ixy="0" ixz="0" iyy="2.0e-5" iyz="0" izz="8.0e-6"/></inertial>
    <collision><origin xyz="0 0.006 0.045"/><geometry><box size="0.02 0.012 0.045"/></geometry></collision>
  </link>
  <link name="panda_rightfinger">
    <inertial><origin xyz="0 -0.006 0.045"/><mass value="0.1"/>
      <inertia ixx="2.0e-5" ixy="0" ixz="0" iyy="2.0e-5" iyz="0" izz="8.0e-6"/></inertial>
    <collision><origin xyz="0 -0.006 0.045"/><geometry><box size="0.02 0.012 0.045"/></geometry></collision>
  </link>

  <joint name="panda_joint1" type="revolute">
    <origin xyz="0 0 0.333" rpy="0 0 0"/><parent link="panda_link0"/><child link="panda_link1"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <origin xyz="0 0 0" rpy="-1.5708 0 0"/><parent link="panda_link1"/><child link="panda_link2"/>
    <axis xyz="0 0 1"/><limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <origin xyz="0 -0.316 0" rpy="1.5708 0 0"/><parent link="panda_link2"/><child link="panda_link3"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <origin xyz="0.0825 0 0" rpy="1.5708 0 0"/><parent link="panda_link3"/><child link="panda_link4"/>
    <axis xyz="0 0 1"/><limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <origin xyz="-0.0825 0.384 0" rpy="-1.5708 0 0"/><parent link="panda_link4"/><child link="panda_link5"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <origin xyz="0 0 0" rpy="1.5708 0 0"/><parent link="panda_link5"/><child link="panda_link6"/>
    <axis xyz="0 0 1"/><limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <origin xyz="0.088 0 0" rpy="1.5708 0 0"/><parent link="panda_link6"/><child link="panda_link7"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_hand_joint" type="fixed">
    <origin xyz="0 0 0.107" rpy="0 0 -0.7853982"/><parent link="panda_link7"/><child link="panda_hand"/>
  </joint>
  <joint name="panda_finger_joint1" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><parent link="panda_hand"/><child link="panda_leftfinger"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="70" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><parent link="panda_hand"/><child link="panda_rightfinger"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="70" velocity="0.2"/>
  </joint>
</robot>
