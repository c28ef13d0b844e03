"""Feasibility at load: can the arm follow the desired trajectory within its voltage limit?

The robot model's steady-state voltage u = L̄(θd) θ̈d + h̄(θd, θ̇d) (eq. 22 of Jiang 2010, with
friction and back-EMF; ``RobotModel.inverse_voltage`` of the model the config describes, not the
learning law's deliberately wrong copy) is
evaluated along one period of θd at the control rate.  If a joint needs more than its voltage
limit no controller can track it (computed torque included).  ``trajectory.feasibility``:
``check`` (the default) refuses the run with a ConfigError (exit 2) naming the joint, the peak
voltage and the limit; ``warn`` (run anyway: ``servostack run --run-infeasible``) says the same in
one progress line and summary.json's ``trajectory_feasible``; ``off`` skips it.
"""
from __future__ import annotations

import json

import numpy as np

from stack.errors import ConfigError
from stack.robot import RobotModel
from stack.trajectory import Trajectory


_PEAKS: dict[str, np.ndarray] = {}     # peak voltages by (robot, trajectory, limits) sections


def peak_voltage(model: RobotModel, traj: Trajectory, period_s: float) -> np.ndarray:
    """max over one period of |u_j| the model needs along the trajectory, per joint (V)."""
    ticks = max(2, int(round(traj.period_s / period_s)))
    pos, vel, acc = traj.sample(np.arange(ticks) * period_s)
    peak = np.zeros(model.joints)
    u = np.zeros(model.joints)
    for k in range(ticks):
        model.inverse_voltage(pos[k], vel[k], acc[k], u)
        np.maximum(peak, np.abs(u), out=peak)
    return peak


def infeasibility(peak: np.ndarray, volt_limit: np.ndarray) -> str | None:
    """The message naming the first joint whose peak voltage exceeds its limit, or None."""
    for j, (p, lim) in enumerate(zip(peak, volt_limit)):
        if p > lim:
            return (f"infeasible: joint {j + 1} needs {p:.2f} V peak along the trajectory (robot model), "
                    f"the limit is {lim:.2f} V")
    return None


def check_feasible(cfg: dict, model: RobotModel, traj: Trajectory,
                   volt_limit: np.ndarray) -> tuple[np.ndarray, str | None]:
    """Peak voltages and the infeasibility message (None if feasible or not checked); raises
    ConfigError for ``trajectory.feasibility: check``."""
    mode = cfg["trajectory"]["feasibility"]
    if mode == "off":
        return np.zeros(model.joints), None
    key = json.dumps([cfg["robot"], cfg["trajectory"], [float(v) for v in volt_limit]], sort_keys=True, default=str)
    if key not in _PEAKS:            # a sweep builds many runners of one robot and trajectory
        if len(_PEAKS) > 256:
            _PEAKS.clear()
        _PEAKS[key] = peak_voltage(model, traj, float(cfg["robot"]["period_s"]))
    peak = _PEAKS[key].copy()
    message = infeasibility(peak, volt_limit)
    if message and mode == "check":
        raise ConfigError(f"{message}; --run-infeasible (trajectory.feasibility=warn) runs it anyway",
                          "trajectory.feasibility")
    return peak, message
