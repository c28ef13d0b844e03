"""Feasibility at load: can the arm follow the desired trajectory within its voltage limit?

The robot model's steady-state voltage u = L̄(θd) θ̈d + h̄(θd, θ̇d) (eq. 22 of Jiang 2010, with
friction and back-EMF; ``RobotModel.inverse_voltage`` of the model the config describes, not the
learning law's deliberately wrong copy) is
evaluated along one period of θd at the control rate.  If a joint needs more than its voltage
limit no controller can track it (computed torque included), so the run is refused with a
ConfigError (exit 2) naming the joint, the peak voltage and the limit, unless
``trajectory.allow_infeasible`` is set.
"""
from __future__ import annotations

import numpy as np

from stack.errors import ConfigError
from stack.robot import RobotModel
from stack.trajectory import Trajectory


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


def check_feasible(cfg: dict, model: RobotModel, traj: Trajectory, volt_limit: np.ndarray) -> np.ndarray:
    """Raise ConfigError if a joint's peak voltage exceeds its limit (unless allowed); returns the peaks."""
    peak = peak_voltage(model, traj, float(cfg["robot"]["period_s"]))
    if cfg["trajectory"]["allow_infeasible"]:
        return peak
    for j, (p, lim) in enumerate(zip(peak, volt_limit)):
        if p > lim:
            raise ConfigError(f"infeasible: joint {j + 1} needs {p:.2f} V peak along the trajectory (robot "
                              f"model), the limit is {lim:.2f} V; set trajectory.allow_infeasible=true to run "
                              f"anyway", "trajectory")
    return peak
