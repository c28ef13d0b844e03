"""PD-type iterative learning control (Arimoto) with a zero-phase Q filter, carried trial to trial.

    u_ff^{k+1}(t) = Q[ u_ff^k(t) + Φ e^k(t + δ) + Γ ė^k(t + δ) ]          u = u_l(t) + u_ff^k(t)

Arimoto, Kawamura & Miyazaki, "Bettering operation of robots by learning", J. Robotic Systems 1
(1984) (the D-type law, and its PD-type extension); the Q filter for robustness as in Norrlöf &
Gunnarsson, "Time and frequency domain convergence properties in iterative learning control",
Int. J. Control 75 (2002), and Bristow, Tharayil & Alleyne, "A survey of iterative learning
control", IEEE Control Systems 26 (2006).  Q is a Butterworth low-pass of order ``ilc.q_order``
at ``ilc.q_cutoff_hz``, run forwards and backwards over the periodic trial (zero phase: the trial
is tiled three times so that the filter's start-up falls outside it).  Φ = g·kp, Γ = g·kv are a
multiple ``ilc.learning_gain`` of the configured PD's gains (volts per degree), and δ =
``ilc.lead_ticks`` is an optional phase lead.  The errors are the loop's e (lag-matched if
``controller.velocity_error`` says so), recorded every tick; the update runs at the end of each
trial (``end_trial``), so trial k + 1 plays what trials 0..k taught.  u_n is the feed-forward.
"""
from __future__ import annotations

import numpy as np
from scipy import signal

from stack.controllers.base import Controller
from stack.robot import RobotModel


class IterativeLearningController(Controller):
    """PD feedback plus a feed-forward table learned between trials."""

    kind = "ilc"
    learns = True
    observes = True

    def __init__(self, cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> None:
        super().__init__(cfg, joints, period_s, robot_model)
        sec = cfg["controller"]["ilc"]
        self.gain = float(sec["learning_gain"])
        self.lead = int(sec["lead_ticks"])
        nyquist = 0.5 / self.period_s
        cutoff = min(float(sec["q_cutoff_hz"]) / nyquist, 0.99)
        self._b, self._a = signal.butter(int(sec["q_order"]), cutoff)
        from stack.trajectory import Trajectory
        ticks = int(round(cfg["trials"]["periods_per_trial"] * Trajectory.from_config(cfg).period_s / self.period_s))
        self.feedforward = np.zeros((max(ticks, 1), joints))       # one value per tick of a trial
        self._errors = np.zeros((max(ticks, 1), 2 * joints))
        self._seen = 0

    def _begin_trial(self, trial: int, ticks: int, learning: bool) -> None:
        if self.feedforward.shape[0] != ticks:
            self.feedforward = np.zeros((ticks, self.n))
            self._errors = np.zeros((ticks, 2 * self.n))
        self._seen = 0

    def _observe(self, k: int) -> None:
        if k < self._errors.shape[0]:
            self._errors[k] = self.e
            self._seen = k + 1

    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        self.pid.update(self._e_pos, self._e_vel, self._vd, dt)
        if k < self.feedforward.shape[0]:
            self.u_n[:] = self.feedforward[k]

    def _end_trial(self, learn: bool) -> None:
        ticks = self.feedforward.shape[0]
        if not learn or self._seen < ticks:
            return
        n, scale = self.n, self.pid.scale
        e = np.roll(self._errors, -self.lead, axis=0)
        update = self.feedforward + self.gain * scale * (self.pid.kp * e[:, :n] + self.pid.kv * e[:, n:])
        tiled = np.concatenate([update, update, update])
        filtered = signal.filtfilt(self._b, self._a, tiled, axis=0)[ticks:2 * ticks]
        if np.isfinite(filtered).all():
            self.feedforward[:] = filtered

    def _state(self) -> dict[str, np.ndarray]:
        return {"feedforward": self.feedforward}

    def _load_state(self, state: dict[str, np.ndarray]) -> None:
        self.feedforward = np.array(state["feedforward"], dtype=np.float64)
        self._errors = np.zeros((self.feedforward.shape[0], 2 * self.n))

    def _scale_rate(self, factor: float) -> None:
        self.gain *= factor
