"""The PID feedback term u_l of eq. (9), with what a servo engineer expects from LinuxCNC's pid.

    u_l = kv (θ̇d − θ̇) + kp (θd − θ) + ki ∫(θd − θ) dt + FF1 θ̇d          eq. (9) (+ feed-forward)

The errors are taken in the unit ``controller.gain_units`` names (degrees by default: the paper's
gains only make a working loop on errors in degrees).  Extras: an output limit (``maxoutput``) with a
``saturated`` flag per joint, conditional integration (the integrator holds while the output is
saturated in the direction the error pushes), and a bound on the integrator's contribution
|ki ∫e| (``maxerrorI`` in volts).
"""
from __future__ import annotations

import math

import numpy as np

from stack.jit import njit


# rows of the packed gain matrix
KP, KV, KI, FF1, I_LIMIT, OUT_LIMIT = range(6)


@njit
def pid_step(e_pos: np.ndarray, e_vel: np.ndarray, vel_d: np.ndarray, dt: float, scale: float,
             gains: np.ndarray, conditional: bool, integ: np.ndarray, saturated: np.ndarray,
             out: np.ndarray) -> None:
    """One PID update; errors in radians are multiplied by ``scale`` (180/π for degree gains).

    ``gains`` rows: kp, kv, ki, FF1, integrator limit (V), output limit (V); one column per joint.
    """
    kp, kv, ki, ff1 = gains[KP], gains[KV], gains[KI], gains[FF1]
    i_limit, out_limit = gains[I_LIMIT], gains[OUT_LIMIT]
    for j in range(out.shape[0]):
        u, ig, sat = pid_joint(e_pos[j], e_vel[j], vel_d[j], dt, scale, kp[j], kv[j], ki[j], ff1[j], i_limit[j],
                               out_limit[j], conditional, integ[j], saturated[j], out[j])
        integ[j] = ig
        saturated[j] = sat
        out[j] = u


@njit(inline="always")
def pid_joint(e_pos: float, e_vel: float, vel_d: float, dt: float, scale: float, kp: float, kv: float, ki: float,
              ff1: float, i_limit: float, out_limit: float, conditional: bool, integ: float, saturated: int,
              u_prev: float) -> tuple[float, float, int]:
    """One joint of ``pid_step`` on scalars (also the batch's lanes kernel, ``stack.batch.lanes``):
    (u, integrator, saturated).  Scalars only and no calls, so a loop over robots vectorises."""
    ep = e_pos * scale
    u = kp * ep + kv * e_vel * scale + ff1 * vel_d * scale
    if ki > 0.0:
        pushing_out = (saturated != 0) & (ep * u_prev > 0.0)
        if not (conditional & pushing_out):
            lim = i_limit / ki
            integ = integ + ep * dt
            integ = lim if integ > lim else (-lim if integ < -lim else integ)
        u += ki * integ
    if u > out_limit:
        return out_limit, integ, 1
    if u < -out_limit:
        return -out_limit, integ, 1
    return u, integ, 0


class PID:
    """Per-joint PID of eq. (9) over preallocated arrays."""

    def __init__(self, section: dict, gain_units: str, out: np.ndarray | None = None) -> None:
        self.gains = np.array([section["kp"], section["kv"], section["ki"], section["velocity_feedforward"],
                               section["integrator_limit_V"], section["output_limit_V"]], dtype=np.float64)
        self.kp, self.kv, self.ki = self.gains[KP], self.gains[KV], self.gains[KI]
        self.conditional = bool(section["conditional_integration"])
        self.scale = 180.0 / math.pi if gain_units == "deg" else 1.0
        n = self.gains.shape[1]
        self.integrator = np.zeros(n)
        self.saturated = np.zeros(n, dtype=np.int8)
        self.output = np.zeros(n) if out is None else out     # a controller may own the array

    def reset(self) -> None:
        """Clear the integrator and the output (on enable and re-enable)."""
        self.integrator[:] = 0.0
        self.saturated[:] = 0
        self.output[:] = 0.0

    def update(self, e_pos: np.ndarray, e_vel: np.ndarray, vel_d: np.ndarray, dt: float) -> np.ndarray:
        """u_l for the errors θd − θ, θ̇d − θ̇ (radians); returns the output array (updated in place)."""
        pid_step(e_pos, e_vel, vel_d, dt, self.scale, self.gains, self.conditional, self.integrator,
                 self.saturated, self.output)
        return self.output
