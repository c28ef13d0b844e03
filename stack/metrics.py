"""Per-trial figures of merit, computed from a recorded time series (``stack.loop.SIGNALS``).

``nn_effort_share[j]`` = RMS(u_n,j) / (RMS(u_l,j) + RMS(u_n,j)): how much of the voltage the
network provides - above 0.5 it has "taken over" from the PD controller (paper §6.4).
"""
from __future__ import annotations

import numpy as np

from stack.loop import SIGNALS


def columns(record: np.ndarray, joints: int) -> dict[str, np.ndarray]:
    """Split a record (ticks × (1 + 7n)) into named (ticks × n) blocks, plus ``t``."""
    out = {"t": record[:, 0]}
    for i, name in enumerate(SIGNALS):
        out[name] = record[:, 1 + i * joints:1 + (i + 1) * joints]
    return out


def _rms(a: np.ndarray) -> list[float]:
    if a.shape[0] == 0:
        return [0.0] * a.shape[1]
    return [float(v) for v in np.sqrt(np.mean(a * a, axis=0))]


def trial_metrics(record: np.ndarray, joints: int) -> dict:
    """RMS/max position error (deg), RMS velocity error (deg/s), network share, RMS voltage."""
    c = columns(record, joints)
    e_pos = np.degrees(c["theta_d"] - c["theta"])
    e_vel = np.degrees(c["theta_dot_d"] - c["theta_dot"])
    rms_l, rms_n = _rms(c["u_l"]), _rms(c["u_n"])
    share = [n / (l + n) if (l + n) > 0 else 0.0 for l, n in zip(rms_l, rms_n)]
    return {
        "rms_position_error_deg": _rms(e_pos),
        "max_position_error_deg": [float(v) for v in (np.abs(e_pos).max(axis=0) if len(e_pos) else
                                                      np.zeros(joints))],
        "rms_velocity_error_deg_s": _rms(e_vel),
        "nn_effort_share": share,
        "rms_voltage": _rms(c["u"]),
    }


def flattening_trial(rms_by_trial: list[list[float]], tolerance: float = 0.05) -> list[int | None]:
    """Per joint, the first learning trial k after which the next trial improves the RMS error by
    less than ``tolerance`` (relative): where the learning curve flattens.  None if it never does."""
    if len(rms_by_trial) < 3:
        return [None] * (len(rms_by_trial[0]) if rms_by_trial else 0)
    out: list[int | None] = []
    for j in range(len(rms_by_trial[0])):
        found = None
        for k in range(1, len(rms_by_trial) - 1):
            a, b = rms_by_trial[k][j], rms_by_trial[k + 1][j]
            if a <= 0 or (a - b) / a < tolerance:
                found = k
                break
        out.append(found)
    return out
