# The paper's PD + network (configs/paper_simulation.yaml) with the three changes of issue 11
# that help beyond the paper's case (measured in docs/learning.md):
extends: paper_simulation.yaml
name: improved_network
controller:
  kind: nn
  velocity_error: lag_matched     # θ̇d delayed by the estimator's own lag (1.64 ms here) − θ̇est
  network:
    input: desired                # [θd, θ̇d, θ̈d] scaled by their peaks, instead of [θ, θ̇]
  regression_guard:
    enabled: true                 # a trial > 10 % worse than the best restores the best weights
    threshold: 0.1
trials:
  count: 30
