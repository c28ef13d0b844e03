# PD + learning network (Jiang 2010, Fig. 4) on the six joints of the PUMA 560 of robots/puma560.yaml.
#   servostack run configs/puma560.yaml        (needs servostack[urdf])
extends: robots/puma560.yaml
name: puma560
trajectory:
  kind: sine                        # about a bent-elbow pose away from the joint limits
  amplitude_deg: [30.0, 20.0, 25.0, 40.0, 30.0, 45.0]
  offset_deg: [0.0, -45.0, 180.0, 0.0, 45.0, 0.0]
  period_s: 2.0
controller:
  structure: fig4
  gain_units: deg
  pid:                              # E: ω_n ≈ 15 rad/s, ζ ≈ 0.7 on M at the offset pose (armature included)
    kp: [1.11, 1.09, 0.38, 0.20, 0.19, 0.20]           # V/deg
    kv: [0.104, 0.102, 0.035, 0.018, 0.017, 0.018]     # V/(deg/s)
    ki: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    output_limit_V: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
  velocity:
    kind: lowpass
    cutoff_hz: 100.0
  network:
    hidden: 12                      # 12-12-6
    gamma: [0.03, 0.03, 0.01, 0.002, 0.002, 0.002]    # E: ∝ 1/b_jj (b ≈ w K r / M_jj ≈ 0.9, 0.9, 2.6, 5, 5, 5)
    lambda: 0.001                   # E: the paper's 0.01 (and 0.005) let the hidden layer chatter by
    init_scale: 0.2                 #    trial 3-5 (every joint at ~9 V RMS); 0.001 learns smoothly
trials:
  count: 10
driver:
  name: sim
  options:
    initial_deg: [0.0, -45.0, 180.0, 0.0, 45.0, 0.0]   # start at the trajectory's centre
