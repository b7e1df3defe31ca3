<?xml version="1.0"?>
<!-- A two-link planar arm: two revolute joints about the vertical axis, links 0.35 m and 0.30 m
     long, moving in a horizontal plane 0.15 m above the table (z up, base on the world origin).
     The tool centre point is the tip of the second link (declared in planar2.toml). -->
<robot name="planar2">
  <link name="base">
    <inertial><origin xyz="0 0 0.075"/><mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.003"/></inertial>
    <collision><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.05" length="0.12"/></geometry></collision>
  </link>
  <link name="link1">
    <inertial><origin xyz="0.175 0 0"/><mass value="1.0"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.010" iyz="0" izz="0.010"/></inertial>
    <collision><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.04 0.04"/></geometry></collision>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.15 0 0"/><mass value="0.6"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0045"/></inertial>
    <collision><origin xyz="0.15 0 0"/><geometry><box size="0.30 0.03 0.03"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.15" rpy="0 0 0"/><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="30" velocity="3.0"/>
  </joint>
  <joint name="elbow" type="revolute">
    <origin xyz="0.35 0 0" rpy="0 0 0"/><parent link="link1"/><child link="link2"/>
    <axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="20" velocity="3.0"/>
  </joint>
</robot>
