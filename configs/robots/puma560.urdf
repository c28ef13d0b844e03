<?xml version="1.0"?>
<!--
  Unimation PUMA 560, joints 1-6, with the inertial parameters of
    B. Armstrong, O. Khatib, J. Burdick, "The Explicit Dynamic Model and Inertial Parameters of the
    PUMA 560 Arm", Proc. IEEE Int. Conf. Robotics and Automation, San Francisco, 1986, pp. 510-518,
  in their modified (Craig) Denavit-Hartenberg frames, as tabulated in P. Corke's Robotics Toolbox
  (mdl_puma560akb / puma560akb):
    row i: alpha_(i-1), a_(i-1), d_i = (0, 0, 0), (-pi/2, 0, 0.2435), (0, 0.4318, -0.0934),
           (pi/2, -0.0203, 0.4331), (-pi/2, 0, 0), (pi/2, 0, 0)
    masses 17.4, 4.8, 0.82, 0.34, 0.09 kg (links 2-6); link 1 only Izz = 0.35 kg·m² about its axis
  Each joint's <origin> is Rx(alpha) Tx(a) Tz(d): xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0);
  centres of mass and inertias (about the centre of mass) are in the link frames, as in the paper.
  Armstrong et al. give no mass for link 1 (it does not enter the dynamics: its frame origin lies on
  the joint-1 axis, where gravity and joint 1's rotation do no work); 1 kg at that origin stands in
  for it so the link has inertial data.  Motor rotor inertias and gear ratios are in puma560.yaml.
  Gravity along -z (joint 1 vertical).
-->
<robot name="puma560">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7925" upper="2.7925" effort="100" velocity="5"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.35"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0.2435 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.927" upper="0.785" effort="100" velocity="5"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.068 0.006 -0.016" rpy="0 0 0"/>
      <mass value="17.4"/>
      <inertia ixx="0.13" ixy="0" ixz="0" iyy="0.524" iyz="0" izz="0.539"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.4318 0 -0.0934" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.785" upper="3.927" effort="100" velocity="5"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 -0.070 0.014" rpy="0 0 0"/>
      <mass value="4.8"/>
      <inertia ixx="0.066" ixy="0" ixz="0" iyy="0.0125" iyz="0" izz="0.066"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.0203 -0.4331 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9199" upper="2.9671" effort="20" velocity="8"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0 0 -0.019" rpy="0 0 0"/>
      <mass value="0.82"/>
      <inertia ixx="1.8e-3" ixy="0" ixz="0" iyy="1.8e-3" iyz="0" izz="1.3e-3"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453" upper="1.7453" effort="20" velocity="8"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.34"/>
      <inertia ixx="0.3e-3" ixy="0" ixz="0" iyy="0.3e-3" iyz="0" izz="0.4e-3"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.6426" upper="4.6426" effort="20" velocity="8"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.032" rpy="0 0 0"/>
      <mass value="0.09"/>
      <inertia ixx="0.15e-3" ixy="0" ixz="0" iyy="0.15e-3" iyz="0" izz="0.04e-3"/>
    </inertial>
  </link>
</robot>
