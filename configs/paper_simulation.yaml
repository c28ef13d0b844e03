# Jiang (2010) Section 6.2: trajectory tracking simulation of the AdeptOne XL, joints 1-2.
extends: adeptone_xl.yaml
name: paper_simulation
trajectory:
  kind: sine                      # "triangle functions" = trigonometric functions (三角関数)
  amplitude_deg: [45.0, 30.0]     # P
  period_s: 2.0                   # E: not given in the paper
controller:
  structure: fig4                 # P: the network sees the state q = [θ, θ̇]
  gain_units: deg                 # see the reference: the gains only work on errors in degrees
  pid:
    kp: [0.6, 0.1]                # P
    kv: [0.8, 0.3]                # P
    ki: [0.0, 0.0]                # P: PD
  velocity:                       # 2^18 counts/rev: a light low-pass is enough.  The Kalman default
    kind: lowpass                 # tracks a little better by trial 4, but with the learning law's model
    cutoff_hz: 100.0              # 30 % wrong its learning curve rises once by 6 % (docs/velocity.md)
  network:
    hidden: 4                     # P: 4-4-2
    gamma: [0.07, 0.04]           # P: γ_j1, γ_j2
    lambda: 0.01                  # P: λ_ij
trials:
  count: 4                        # P: "fourth learning"
driver:
  name: sim
