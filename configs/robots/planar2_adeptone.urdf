<?xml version="1.0"?>
<!--
  The AdeptOne XL joints 1-2 as a planar two-link arm in URDF: the same robot as the closed form of
  configs/adeptone_xl.yaml (stack/robot/adeptone.py), so that the two can be checked against each other
  (tests/test_urdf.py: M, h and forward dynamics to 1e-9, and whole runs to 1e-9).

  Source: the lumped parameters a1 = 7.61, a2 = 1.27, a3 = 1.62 kg·m² of
  /work/shared/reference/adeptone-model.md ("E: lumped inertias from m1 = 30 kg, m2 = 20 kg,
  lc1 = 0.21, lc2 = 0.19, rotor inertias"), link length l1 = 0.425 m (S, public AdeptOne simulator code).
  With the two-link formulas a1 = I1 + m1 lc1² + m2 l1² + a2, a2 = I2 + m2 lc2², a3 = m2 l1 lc2:
    lc2 = a3 / (m2 l1)            = 0.19058823529411767 m
    I2  = a2 − m2 lc2²            = 0.5435224913494808 kg·m²   (about the centre of mass, z)
    I1  = a1 − a2 − m2 l1² − m1 lc1² = 1.4045000000000003 kg·m² (link 1 + rotors, about its centre of mass)
  Both joints turn about z (vertical): gravity along −z does no work, as on the horizontal SCARA.
  The small x/y inertias only keep the tensors physical; they do not enter the planar dynamics.
-->
<robot name="planar2_adeptone">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.618" upper="2.618" effort="200" velocity="10"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.21 0 0" rpy="0 0 0"/>
      <mass value="30.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="1.4045000000000003" iyz="0" izz="1.4045000000000003"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.566" upper="2.566" effort="100" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.19058823529411767 0 0" rpy="0 0 0"/>
      <mass value="20.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.5435224913494808" iyz="0" izz="0.5435224913494808"/>
    </inertial>
  </link>
</robot>
