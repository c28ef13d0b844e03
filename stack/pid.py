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
        ep = e_pos[j] * scale
        u = kp[j] * ep + kv[j] * e_vel[j] * scale + ff1[j] * vel_d[j] * scale
        if ki[j] > 0.0:
            pushing_out = saturated[j] != 0 and (ep * out[j] > 0.0)
            if not (conditional and pushing_out):
                integ[j] += ep * dt
                lim = i_limit[j] / ki[j]
                if integ[j] > lim:
                    integ[j] = lim
                elif integ[j] < -lim:
                    integ[j] = -lim
            u += ki[j] * integ[j]
        if u > out_limit[j]:
            u = out_limit[j]
            saturated[j] = 1
        elif u < -out_limit[j]:
            u = -out_limit[j]
            saturated[j] = 1
        else:
            saturated[j] = 0
        out[j] = u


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
