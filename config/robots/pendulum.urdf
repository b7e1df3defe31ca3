<?xml version="1.0"?>
<!-- The pendulum of gymnasium's Pendulum-v1: a uniform rod, 1 kg, 1 m, on a hinge about +z at
     the base origin; the rod points along +y at joint position 0 (upright). Torque limit 2 N·m,
     speed limit 8 rad/s. The inertia is the thin rod's m l²/12 about its centre (a tiny axial
     term keeps the tensor positive). corral-sim builds the multibody from these values and a test
     checks them against gymnasium's constants. -->
<robot name="pendulum">
  <link name="base">
    <visual>
      <geometry><cylinder radius="0.05" length="0.05"/></geometry>
    </visual>
  </link>
  <link name="rod">
    <inertial>
      <origin xyz="0 0.5 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.08333333333333333" iyy="0.000001" izz="0.08333333333333333" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0.5 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
    </visual>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/>
    <child link="rod"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- The hinge turns freely: the position limits are far beyond any episode. -->
    <limit lower="-10000" upper="10000" effort="2.0" velocity="8.0"/>
  </joint>
</robot>
