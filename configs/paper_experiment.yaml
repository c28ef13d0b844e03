# Jiang (2010) Section 6.3: the trajectory-tracking experiment on the AdeptOne XL, joints 1-2.
# The real arm's amplifiers have a dead band; the paper added dead-zone compensating inputs to the
# PD inputs.  Here the simulated plant gets a non-symmetric dead band (E: chosen, see
# docs/deadzone.md) and the compensation uses the widths identified by
#   servostack identify deadzone configs/paper_experiment.yaml --out configs/deadzone_identified.yaml
extends: [paper_simulation.yaml, deadzone_identified.yaml]
name: paper_experiment
robot:
  deadband:                       # E: amplifier dead band, volts at the amplifier input
    right_V: [0.5, 0.4]
    left_V: [-0.6, -0.35]
trajectory:
  amplitude_deg: [25.0, 20.0]     # P
controller:
  velocity:                       # measured: the least-squares fit gives the compensation the
    kind: lsq                     # clearest gain here (docs/reproduction.md, docs/velocity.md)
    window: 5
  pid:
    kp: [1.5, 0.6]                # P
    kv: [1.3, 0.4]                # P
  deadzone:
    enabled: true                 # P: "dead-zone compensating inputs" added to the PD inputs
trials:
  count: 6                        # P: 6 trials shown
