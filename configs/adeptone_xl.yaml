# AdeptOne XL, joints 1 and 2 (direct-drive SCARA, horizontal plane: no gravity).
# Sources: ../shared/reference/adeptone-model.md.  S = sourced, P = paper, E = estimate.
robot:
  name: adeptone_xl
  joints: 2
  period_s: 0.001                 # E: 1 ms servo period
  kinematics:
    l1_m: 0.425                   # S
    l2_m: 0.375                   # S
    joint_limits_deg: [[-150, 150], [-147, 147]]   # S
  dynamics:                       # E: lumped inertias
    a1_kgm2: 7.61
    a2_kgm2: 1.27
    a3_kgm2: 1.62
  actuator:
    torque_per_volt_Nm_per_V: [15.0, 5.0]      # E: K = a/R
    back_emf_V_s_per_rad: [0.3, 0.1]           # E: f_v in volts
    electrical_time_constant_s: [0.002, 0.002] # E: L/R
    coulomb_V: [0.4, 0.4]                      # E: D(θ̇) ≈ 6 N·m and 2 N·m
    viscous_Nms_per_rad: [2.0, 0.5]            # E
  dac: {range_V: [-10, 10], bits: 12}          # E
  encoder: {counts_per_rev: [262144, 262144], counter_bits: 32}   # E: 2^18
  volt_limit_V: [10.0, 10.0]
