"""The regression guard: a learning trial that ends worse than the best one so far undoes itself.

After every learning trial the guard compares the trial's RMS position error per joint with the
best learning trial so far (the trial with the lowest mean over joints of RMS / RMS of trial 0,
the PD-only trial).  If any joint is worse than the best trial's by more than
``controller.regression_guard.threshold`` (0.1 = 10 %), the guard

* restores the learned state that produced the best trial (taken when that trial started), and
* multiplies every learning rate by ``rate_factor`` (``action: lower_rate``) or stops learning
  (``action: stop``); after ``max_restores`` restores learning stops in any case.

If the trial right after a restore (run from the best state) is still worse by more than the
threshold, the best state no longer reaches its error - the plant changed (a payload) - so that
trial becomes the new reference and learning resumes (at the lowered rate).

Each action is a line in the progress output and an entry under ``regression_guard`` in
summary.json.  The state that produced the best trial is what a run writes as its weights when
the guard is on, so ``--weights`` resumes from the best weights.  Off by default (the paper).
"""
from __future__ import annotations

import numpy as np

from stack.controllers import Controller


class RegressionGuard:
    """Tracks the best learning trial and restores its learned state on a regression."""

    def __init__(self, section: dict, controller: Controller) -> None:
        self.enabled = bool(section["enabled"]) and controller.learns
        self.threshold = float(section["threshold"])
        self.action = section["action"]
        self.rate_factor = float(section["rate_factor"])
        self.max_restores = int(section["max_restores"])
        self.controller = controller
        self.learning = True                 # False once the guard stopped learning
        self.best_trial: int | None = None
        self.best_rms: list[float] | None = None
        self.best_state: dict[str, np.ndarray] | None = None
        self.rate_scale = 1.0
        self.restores = 0
        self.events: list[dict] = []
        self._pd_rms: list[float] | None = None
        self._start_state: dict[str, np.ndarray] | None = None
        self._just_restored = False

    def before_trial(self, trial: int, learning: bool) -> None:
        """Keep the state this trial starts from (it becomes the best state if the trial is best)."""
        if self.enabled and learning:
            self._start_state = self.controller.state()

    def after_trial(self, trial: int, learning: bool, rms: list[float]) -> str | None:
        """Judge a finished trial; returns a progress note when the guard acted."""
        if not self.enabled:
            return None
        if not learning:
            if self._pd_rms is None:
                self._pd_rms = [max(v, 1e-12) for v in rms]
            return None
        ref = self._pd_rms or [1.0] * len(rms)
        score = float(np.mean([v / r for v, r in zip(rms, ref)]))
        if self.best_rms is None or score < self._score(self.best_rms, ref):
            self.best_trial, self.best_rms, self.best_state = trial, list(rms), self._start_state
            return None
        worst = max(v / b - 1.0 for v, b in zip(rms, self.best_rms))
        restored_before, self._just_restored = self._just_restored, False
        if worst <= self.threshold or self.best_state is None:
            return None
        if restored_before:     # the best trial's own state no longer reaches its error: the plant
            # changed (a payload, wear), so the old best is no reference any more; start again from here
            self.best_trial, self.best_rms, self.best_state = trial, list(rms), self._start_state
            self.learning = True
            self.events.append({"trial": trial, "worse_by": worst, "restored_trial": None,
                                "action": "new_baseline", "rate_scale": self.rate_scale})
            return (f"regression guard: trial {trial} ran the best state and is still {100 * worst:.0f} % worse: "
                    f"the plant changed; trial {trial} is the new reference, learning on")
        self._just_restored = True
        self.controller.load_state(self.best_state)
        self.restores += 1
        if self.action == "stop" or self.restores >= self.max_restores:
            self.learning = False
            action = "learning stopped"
        else:
            self.controller.scale_learning_rate(self.rate_factor)
            self.rate_scale *= self.rate_factor
            action = f"learning rate × {self.rate_scale:g}"
        self.events.append({"trial": trial, "worse_by": worst, "restored_trial": self.best_trial,
                            "action": "stop" if not self.learning else "lower_rate",
                            "rate_scale": self.rate_scale})
        return (f"regression guard: trial {trial} is {100 * worst:.0f} % worse than trial {self.best_trial}; "
                f"its learned state restored, {action}")

    @staticmethod
    def _score(rms: list[float], ref: list[float]) -> float:
        return float(np.mean([v / r for v, r in zip(rms, ref)]))

    def summary(self) -> dict:
        return {"enabled": self.enabled, "best_trial": self.best_trial, "restores": self.restores,
                "learning_stopped": not self.learning, "rate_scale": self.rate_scale, "events": self.events}
