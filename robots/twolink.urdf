<?xml version="1.0"?>
<!--
  The two-link arm of Wu et al., Robotica 2022, section 4.1, Table I.

  The arm moves in the world x-z plane (a vertical plane); gravity is -z, Pinocchio's default.
  Both joints turn about -y, so a positive angle lifts the link from +x towards +z and the tip is
    x = l1 cos q1 + l2 cos(q1+q2),   z = l1 sin q1 + l2 sin(q1+q2),
  which is the paper's planar (x, y) with its y along world z; G0 then has the paper's cos q1.
  q1 is measured from the horizontal.  Centre of mass at half length (l_ci = l_i / 2, which the
  paper does not state).  I_i of Table I is about the axis out of the page through the centre of
  mass: the iyy entry here.  The joints are continuous: the desired circle winds q1 about ten
  turns in 20 s.  Effort limits are the paper's saturation U_m = [15, 5] N m.
-->
<robot name="twolink">
  <link name="base_link">
    <visual>
      <geometry><cylinder radius="0.03" length="0.06"/></geometry>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
    </visual>
  </link>

  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="15.0" velocity="100.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.06125" iyz="0" izz="0.06125"/>
    </inertial>
    <visual>
      <origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.35"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>

  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="5.0" velocity="100.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.155 0 0" rpy="0 0 0"/>
      <mass value="0.85"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.02042" iyz="0" izz="0.02042"/>
    </inertial>
    <visual>
      <origin xyz="0.155 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.012" length="0.31"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>

  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.31 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
