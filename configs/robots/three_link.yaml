# A planar three-link arm in a vertical plane (robots/three_link.urdf: uniform rods, gravity on),
# driven through gears by voltage-controlled motors (eqs. 2-3 per joint).  Needs servostack[urdf].
# Tags as in ../adeptone_xl.yaml: S sourced, E estimate chosen to be self-consistent.
robot:
  name: three_link
  model:
    urdf: three_link.urdf           # joints: 3, from the file
  period_s: 0.001
  kinematics:
    joint_limits_deg: [[-150, 150], [-150, 150], [-150, 150]]     # E (the URDF's ±150°)
  actuator:
    torque_per_volt_Nm_per_V: [0.2, 0.2, 0.2]        # E: motor torque per volt (K = a/R)
    gear_ratio: [100, 60, 30]                        # E: joint torque per volt K r = 20, 12, 6 N·m/V
    rotor_inertia_kgm2: [5.0e-5, 5.0e-5, 5.0e-5]     # E: r² J_m = 0.5, 0.18, 0.045 kg·m² at the joints
    back_emf_V_s_per_rad: [0.3, 0.2, 0.1]            # E: f_v, volts per joint rad/s
    electrical_time_constant_s: [0.002, 0.002, 0.002]  # E: L/R
    coulomb_V: [0.2, 0.2, 0.2]                       # E: D(θ̇) = 4, 2.4, 1.2 N·m at the joints
    viscous_Nms_per_rad: [1.0, 0.5, 0.2]             # E
  dac: {range_V: [-10, 10], bits: 12}                # E
  encoder: {counts_per_rev: [262144, 262144, 262144], counter_bits: 32}   # E: 2^18
  volt_limit_V: [10.0, 10.0, 10.0]
