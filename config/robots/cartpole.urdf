<?xml version="1.0"?>
<!-- The cart-pole of gymnasium's CartPole-v1: a 1.0 kg cart on a frictionless prismatic joint
     along +x and a uniform 0.1 kg pole, 1 m long (gymnasium's `length` 0.5 is half of it), on a
     revolute joint at the cart's centre, about -z so that a positive angle tips it towards +x.
     Push force 10 N. corral-sim builds the multibody from these values and a test checks them
     against gymnasium's constants. -->
<robot name="cartpole">
  <link name="track">
    <visual>
      <geometry><box size="4.8 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="cart">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <!-- A solid 0.4 × 0.24 × 0.2 m box. -->
      <inertia ixx="0.008133333333333333" iyy="0.016666666666666666" izz="0.018133333333333335" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <geometry><box size="0.4 0.24 0.2"/></geometry>
    </visual>
  </link>
  <link name="pole">
    <inertial>
      <origin xyz="0 0.5 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.008333333333333333" iyy="0.000001" izz="0.008333333333333333" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0.5 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.02" length="1.0"/></geometry>
    </visual>
  </link>
  <joint name="cart" type="prismatic">
    <parent link="track"/>
    <child link="cart"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <!-- The episode fails at |x| > 2.4 m; the joint itself never stops the cart. -->
    <limit lower="-1000" upper="1000" effort="10.0" velocity="1000"/>
  </joint>
  <joint name="pole" type="revolute">
    <parent link="cart"/>
    <child link="pole"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-10000" upper="10000" effort="0.000001" velocity="1000"/>
  </joint>
</robot>
