"""PD/PID alone: u = u_l of eq. (9), u_n = 0 - the baseline every other law is measured against.

The law is the paper's eq. (9) (Jiang 2010) with LinuxCNC's ``pid`` component's extras
(``stack.pid``: output limit, conditional integration, integrator bound, velocity feed-forward).
"""
from __future__ import annotations

import numpy as np

from stack.controllers.base import Controller


class PDController(Controller):
    """The configured PD/PID (``controller.pid``) and nothing else."""

    kind = "pd"

    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        self.pid.update(self._e_pos, self._e_vel, self._vd, dt)
