# Unimation PUMA 560, joints 1-6 (robots/puma560.urdf: Armstrong, Khatib & Burdick 1986 inertial
# parameters, gravity on), each joint a geared DC motor driven by voltage (eqs. 2-3).  Needs servostack[urdf].
# S: sourced; E: estimate chosen to be self-consistent.
#   gear ratios and motor rotor inertias: S, Armstrong, Khatib & Burdick (1986) as tabulated in
#     P. Corke's Robotics Toolbox (mdl_puma560akb: G = 62.6111, 107.815, 53.7063, 76.0364, 71.923,
#     76.686; Jm = 291, 409, 299, 35, 35, 35 ×1e-6 kg·m²); the signs of G (motor direction) dropped
#   friction: S, motor-referenced viscous B and Coulomb Tc (mean of the two directions) of Corke &
#     Armstrong-Helouvry, "A search for consensus among model parameters reported for the PUMA 560
#     robot", ICRA 1994 (mdl_puma560): B = 1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6
#     N·m·s/rad → at the joint G² B; Tc ≈ 0.415, 0.099, 0.119, 0.014, 0.012, 0.0072 N·m → in volts Tc/K
#   motor torque per volt: E (torque constant ≈ 0.228 N·m/A for the big motors, 0.0534 for the
#     wrist, behind an amplifier of 1 A/V)
robot:
  name: puma560
  model:
    urdf: puma560.urdf              # joints: 6, from the file
  period_s: 0.001
  kinematics:                       # S: the URDF's limits (Corke's qlim), deg
    joint_limits_deg: [[-160, 160], [-225, 45], [-45, 225], [-110, 170], [-100, 100], [-266, 266]]
  actuator:
    torque_per_volt_Nm_per_V: [0.228, 0.228, 0.228, 0.0534, 0.0534, 0.0534]       # E
    gear_ratio: [62.6111, 107.815, 53.7063, 76.0364, 71.923, 76.686]               # S
    rotor_inertia_kgm2: [291.0e-6, 409.0e-6, 299.0e-6, 35.0e-6, 35.0e-6, 35.0e-6]   # S
    back_emf_V_s_per_rad: [1.0, 1.0, 1.0, 0.5, 0.5, 0.5]                           # E
    electrical_time_constant_s: [0.002, 0.002, 0.002, 0.001, 0.001, 0.001]         # E: L/R
    viscous_Nms_per_rad: [5.80, 9.50, 3.98, 0.412, 0.427, 0.216]                   # S: G² B
    coulomb_V: [1.82, 0.43, 0.52, 0.26, 0.22, 0.135]                              # S/E: Tc / K
  dac: {range_V: [-10, 10], bits: 16}                # E
  encoder: {counts_per_rev: [262144, 262144, 262144, 262144, 262144, 262144], counter_bits: 32}  # E
  volt_limit_V: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
