<?xml version="1.0"?>
<!-- One link turning about the vertical z axis: gravity does no work, so with a linear spring
     torque the closed loop is a harmonic oscillator with a known solution (RK4 order test). -->
<robot name="onelink">
  <link name="base"/>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/>
    <limit effort="1000" lower="-100" upper="100" velocity="100"/>
  </joint>
  <link name="arm">
    <inertial><origin xyz="0.5 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
  </link>
  <joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/>
    <origin xyz="1 0 0"/></joint>
  <link name="tip"/>
</robot>
