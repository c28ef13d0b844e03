<?xml version="1.0"?>
<!--
  A planar three-link arm in a vertical plane (joint axes along y, gravity along −z), each link a
  uniform slender rod: centre of mass at mid-length, I = m l² / 12 about it (the textbook rod, e.g.
  Spong, Hutchinson & Vidyasagar, "Robot Modeling and Control", Wiley 2006, §7.3-7.4).
  Lengths 0.5, 0.4, 0.3 m; masses 8, 5, 2 kg (E: chosen, not a product).  At q = 0 the arm is
  stretched out horizontally along x, where gravity loads it most (joint 1: about 75 N·m).
-->
<robot name="three_link">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.618" upper="2.618" effort="200" velocity="5"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.16666666666666666" iyz="0" izz="0.16666666666666666"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.618" upper="2.618" effort="100" velocity="5"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.06666666666666667" iyz="0" izz="0.06666666666666667"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.618" upper="2.618" effort="50" velocity="5"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.015"/>
    </inertial>
  </link>
</robot>
