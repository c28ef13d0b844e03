"""The regression guard: a learning trial that ends worse than the best one so far undoes itself.

After every learning trial the guard compares the trial's RMS position error per joint with the
best learning trial so far (the trial with the lowest mean over joints of RMS / RMS of trial 0,
the PD-only trial).  If any joint is worse than the best trial's by more than
``controller.regression_guard.threshold`` (0.1 = 10 %), and the trial is past the first
``grace_trials`` learning trials (a network's first trials often trade one joint's error for the
other's before both fall), the guard

* restores **all** the learned state that produced the best trial, as it was when that trial
  started (``Controller.state()``: the network's W and V, an ILC table, Slotine–Li's â), and the
  learning rates that trial ran with, and
* on the first regression multiplies the rates by ``rate_factor`` and learning goes on
  (``action: lower_rate``); on the ``max_restores``-th regression (default 2: the second) or with
  ``action: stop`` learning across trials stops, frozen at the restored best state:

  - ``frozen: replay`` (default): every later trial starts again from the best state with the best
    trial's rates, so it replays the best trial (the network still adapts within the trial, as it
    did in the best trial, but nothing is carried to the next one);
  - ``frozen: hold``: the best state is held with no learning at all.  The network's within-trial
    adaptation is part of its performance, so a held state can track worse than the trial it
    started (docs/learning.md measures it); for a law whose learning destroys (the diverging
    literal eq. 27) holding is what keeps the best.

A replay that ends worse than the best by more than the threshold shows that the best state no
longer gives its error: the plant changed (a payload) or carries state that no restore brings
back.  The guard then **re-baselines** (``action: rebaseline`` in its events): the replayed trial
becomes the reference best, learning across trials resumes at the best trial's rates ×
``rate_factor``, and the restores are counted afresh.  *Changed deliberately (this stop):* the
guard used to stay frozen at the pre-change state for good.  A held state (``frozen: hold``) is
not judged again.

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
        self.grace = int(section["grace_trials"])
        self.frozen_mode = section["frozen"]
        self.stage = "learn"                 # learn -> replay or hold (frozen at the best state)
        self.controller = controller
        self.learning = True                 # False: the loop does not learn (frozen: hold)
        self.best_trial: int | None = None
        self.best_rms: list[float] | None = None
        self.best_state: dict[str, np.ndarray] | None = None
        self.best_rate_scale = 1.0
        self.rate_scale = 1.0
        self.restores = 0
        self.events: list[dict] = []
        self._pd_rms: list[float] | None = None
        self._start_state: dict[str, np.ndarray] | None = None

    @property
    def frozen(self) -> bool:
        """True once learning across trials stopped (replaying or holding the best state)."""
        return self.stage != "learn"

    def before_trial(self, trial: int, learning: bool) -> None:
        """Keep the state this trial starts from (it becomes the best state if the trial is best);
        once frozen, start every trial from the best state again."""
        if not self.enabled:
            return
        if self.frozen and self.best_state is not None:
            self._load_best()
        if learning or self.frozen:
            self._start_state = self.controller.state()

    def after_trial(self, trial: int, learning: bool, rms: list[float]) -> str | None:
        """Judge a finished trial; returns a progress note when the guard acted."""
        if not self.enabled:
            return None
        if trial == 0 or not (learning or self.frozen):      # the PD-only trial: the scale of the score
            if self._pd_rms is None:
                self._pd_rms = [max(v, 1e-12) for v in rms]
            return None
        ref = self._pd_rms or [1.0] * len(rms)
        if self.best_rms is None or self._score(rms, ref) < self._score(self.best_rms, ref):
            self._set_best(trial, rms)
            return None
        worst = max(v / b - 1.0 for v, b in zip(rms, self.best_rms))
        if worst <= self.threshold or self.best_state is None or trial <= self.grace:
            return None
        pct = f"{100 * worst:.0f} %"
        if self.frozen:
            if self.stage == "replay":        # the best state, replayed, no longer gives the best
                return self._rebaseline(trial, rms, worst, pct)
            return None                       # held: nothing more to undo
        self._load_best()                                          # every learned array, and its rates
        self.restores += 1
        if self.action == "stop" or self.restores >= self.max_restores:
            self.stage = self.frozen_mode
            self.learning = self.stage == "replay"
            action, what = "stop", ("learning stopped: every later trial replays the best state"
                                    if self.learning else "learning stopped, the best state held")
        else:
            self.controller.scale_learning_rate(self.rate_factor)
            self.rate_scale *= self.rate_factor
            action, what = "lower_rate", f"learning rate × {self.rate_scale:g}"
        return self._event(trial, worst, action, f"regression guard: trial {trial} is {pct} worse than trial "
                           f"{self.best_trial}; its learned state restored, {what}")

    def _rebaseline(self, trial: int, rms: list[float], worst: float, pct: str) -> str:
        """A replay of the best state (its learned arrays and its rates: what the best trial ran)
        ended worse than the best by more than the threshold: that state no longer reproduces its
        error - the plant changed (a payload) or carries state no restore brings back.  Freezing
        there would hold a stale reference (measured: +5 kg payload, 0.65 / 3.6° for good), so the
        replayed trial becomes the reference and learning across trials resumes, at the rates the
        best trial ran with × ``rate_factor``, with the restores counted afresh."""
        before = self.best_trial
        self.stage, self.learning, self.restores = "learn", True, 0
        self._set_best(trial, rms)
        self.controller.scale_learning_rate(self.rate_factor)
        self.rate_scale *= self.rate_factor
        self.best_rate_scale = self.rate_scale
        return self._event(trial, worst, "rebaseline", f"regression guard: trial {trial} replayed trial {before}'s "
                           f"state and is {pct} worse: that state no longer gives its error (the plant changed?); "
                           f"trial {trial} is the new reference, learning goes on at rate × {self.rate_scale:g}", before)

    def _event(self, trial: int, worst: float, action: str, note: str, restored: int | None = None) -> str:
        self.events.append({"trial": trial, "worse_by": worst,
                            "restored_trial": self.best_trial if restored is None else restored,
                            "action": action, "rate_scale": self.rate_scale})
        return note

    def _load_best(self) -> None:
        """Every learned array of the best trial as it started, and the rates it ran with."""
        self.controller.load_state(self.best_state)
        self.controller.scale_learning_rate(self.best_rate_scale / self.rate_scale)
        self.rate_scale = self.best_rate_scale

    def _set_best(self, trial: int, rms: list[float]) -> None:
        self.best_trial, self.best_rms, self.best_state = trial, list(rms), self._start_state
        self.best_rate_scale = self.rate_scale

    @staticmethod
    def _score(rms: list[float], ref: list[float]) -> float:
        return float(np.mean([v / r for v, r in zip(rms, ref)]))

    def summary(self) -> dict:
        rebaselines = sum(e["action"] == "rebaseline" for e in self.events)
        return {"enabled": self.enabled, "best_trial": self.best_trial,
                "restores": len(self.events) - rebaselines, "rebaselines": rebaselines,
                "learning_stopped": self.frozen, "stage": self.stage, "rate_scale": self.rate_scale, "events": self.events}
