# written by servostack identify deadzone, 2026-12-13
# from: configs/paper_experiment.yaml, driver sim
# ramp 0.2 V/s, positions [-20.0, 0.0, 20.0] deg, 2 repeats; band test: True
# joint 1: breakaway_right_V +0.9720 ± 0.0003 V; breakaway_left_V -1.0719 ± 0.0003 V; band_right_V +0.5041 ± 0.0033 V; band_left_V -0.6026 ± 0.0046 V
# joint 2: breakaway_right_V +0.8424 ± 0.0003 V; breakaway_left_V -0.7923 ± 0.0003 V; band_right_V +0.4055 ± 0.0075 V; band_left_V -0.3496 ± 0.0059 V
controller:
  deadzone:
    enabled: true
    right_V: [0.5041, 0.4055]
    left_V: [-0.6026, -0.3496]
