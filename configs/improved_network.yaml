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
                                  # 0.74° -> 0.11° by trial 10, at the paper's rates)
    # Rates tuned over the learning suite (tools/learning_suite.py: 14 cases x network seeds 0, 1, 2,
    # 30 trials; docs/learning.md).  With the paper's rates ([0.07, 0.04], 0.01, C at 1x, constant)
    # the sum of sines ended at 1.29x its best trial (seed 0); with these every one of the 42 runs
    # ends within 1.2x of its best, at the cost of a slower sum of sines (joint 2, trial 30).
    gamma: [0.1, 0.04]            # output layer, per joint
    lambda: 0.02                  # hidden layer
    linear_rate: 0.6              # C's rate as a multiple of gamma
    anneal_trials: 40             # rates x 1/(1 + k/40) in learning trial k + 1
  regression_guard:
    # Off: a trial's error is not a function of the learned state alone (encoder noise, the
    # plant's slow joint-2 offset), so restoring the best weights does not bring the best error
    # back (docs/learning.md, measured).  On, it still re-baselines after a plant change such as a
    # payload.  tools/learning_suite.py measures "improved NN + guard" beside it.
    enabled: false
    threshold: 0.1
    grace_trials: 5
trials:
  count: 30
