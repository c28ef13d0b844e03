# The paper's PD + network (configs/paper_simulation.yaml) with the changes of issue 11 that help
# beyond the paper's case (measured case by case in docs/learning.md, tools/learning_suite.py):
extends: paper_simulation.yaml
name: improved_network
controller:
  kind: nn
  velocity_error: lag_matched     # θ̇d delayed by the estimator's own lag (1.64 ms here) − θ̇est
  network:
    input: desired                # [θd, θ̇d, θ̈d] scaled by their peaks, instead of [θ, θ̇]
    linear: true                  # u_n = V f(W q) + C q: the linear path carries the part of the
                                  # inverse dynamics that is linear in θ̇d, θ̈d (sum of sines: joint 2
                                  # 0.74° -> 0.11° by trial 10)
  regression_guard:
    # Off: measured in every suite case, restoring the best weights made the network worse
    # (the plant's slow joint-2 offset is state no restore brings back; a payload looks like a
    # regression).  tools/learning_suite.py measures "improved NN + guard" beside it.
    enabled: false
    threshold: 0.1
    grace_trials: 5
trials:
  count: 30
