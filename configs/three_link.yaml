# PD + learning network (Jiang 2010, Fig. 4) on the vertical three-link arm of robots/three_link.yaml:
# gravity loads every joint, which the PD loop leaves as a tracking error and the network learns.
#   servostack run configs/three_link.yaml        (needs servostack[urdf])
extends: robots/three_link.yaml
name: three_link
trajectory:
  kind: sine
  amplitude_deg: [30.0, 30.0, 30.0]
  offset_deg: [0.0, 0.0, 0.0]
  period_s: 2.0
controller:
  structure: fig4
  gain_units: deg
  pid:                              # E: gravity sag ≤ 2° at q = 0; ω_n ≈ 19-28 rad/s, ζ ≈ 0.7 (M(0), armature in)
    kp: [1.86, 0.86, 0.24]          # V/deg
    kv: [0.137, 0.05, 0.012]        # V/(deg/s)
    ki: [0.0, 0.0, 0.0]
    output_limit_V: [10.0, 10.0, 10.0]
  velocity:
    kind: lowpass
    cutoff_hz: 100.0
  network:
    hidden: 8                       # 6-8-3
    gamma: [0.03, 0.01, 0.002]      # E: ∝ 1/b_jj (b ≈ w K r / M_jj is 0.85, 2.8, 14); 0.1 on joint 1 diverges
    lambda: 0.01
trials:
  count: 10
driver:
  name: sim
