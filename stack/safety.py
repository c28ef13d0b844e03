"""Safety supervisor: the last stage of every tick, after every controller term, on every driver.

Per tick, in this order (``supervise``):

1. anything non-finite (angle, velocity, u_l, u_n) -> NON_FINITE fault;
2. soft joint-position limits (the robot's joint limits shrunk by ``position_margin_deg``) ->
   POSITION_LIMIT; |θ̇| above ``velocity_limit_deg_s`` -> VELOCITY_LIMIT;
3. a following-error trip that grows with speed (LinuxCNC style):
   |θd − θ| > ``following_error.min_deg`` + ``following_error.per_speed_s`` · |θ̇d| -> FOLLOWING_ERROR;
4. the network's output budget: |u_n| clipped to ``nn_budget_fraction`` of the joint's limit;
5. u = u_l + u_n is dead-zone compensated by the caller, then clipped to the voltage limit.

On any fault the loop writes 0 V, disables the servo and freezes learning.  The network's weights
are kept inside a ball of radius ``weight_norm_max`` (projection after every learning step), and a
NaN or inf in them is a NON_FINITE fault too.
"""
from __future__ import annotations

import math

import numpy as np

from stack.config import Mapping, Number, Vector
from stack.jit import njit
from stack.servoio import FaultCode

SCHEMA = Mapping({
    "nn_budget_fraction": Number(0.9, min=0.0, max=1.0,
                                 doc="|u_n| at most this fraction of the joint's voltage limit"),
    "weight_norm_max": Number(1000.0, positive=True, doc="bound on the Frobenius norm of [W, V]"),
    "position_margin_deg": Number(2.0, min=0.0, doc="soft limits = joint limits shrunk by this"),
    "velocity_limit_deg_s": Vector(Number(positive=True), "joints", [400.0, 400.0]),
    "following_error": Mapping({
        "min_deg": Vector(Number(positive=True), "joints", [20.0, 20.0]),
        "per_speed_s": Number(0.1, min=0.0, doc="extra allowed error per deg/s of demanded speed"),
    }),
})

# fault codes returned by the kernel (0 = no fault)
_CODES = {1: FaultCode.NON_FINITE, 2: FaultCode.POSITION_LIMIT, 3: FaultCode.VELOCITY_LIMIT,
          4: FaultCode.FOLLOWING_ERROR}


# rows of the packed limit matrix
POS_LO, POS_HI, VEL_MAX, FE_MIN, FE_PER_SPEED = range(5)


@njit
def check_state(theta: np.ndarray, vel: np.ndarray, e_pos: np.ndarray, vel_d: np.ndarray,
                u_l: np.ndarray, u_n: np.ndarray, limits: np.ndarray, where: np.ndarray) -> int:
    """The checks 1-3 above.  Returns 0 or a fault number; ``where[0]`` is the joint.

    ``limits`` rows: soft position low / high (rad), velocity limit (rad/s), following-error floor
    (rad) and its growth per unit of demanded speed (s); one column per joint.
    """
    pos_lo, pos_hi, vel_max, fe_min = limits[POS_LO], limits[POS_HI], limits[VEL_MAX], limits[FE_MIN]
    fe_per_speed = limits[FE_PER_SPEED]
    for j in range(theta.shape[0]):
        if not (np.isfinite(theta[j]) and np.isfinite(vel[j]) and np.isfinite(u_l[j])
                and np.isfinite(u_n[j])):
            where[0] = j
            return 1
    for j in range(theta.shape[0]):
        if theta[j] < pos_lo[j] or theta[j] > pos_hi[j]:
            where[0] = j
            return 2
        if abs(vel[j]) > vel_max[j]:
            where[0] = j
            return 3
        if abs(e_pos[j]) > fe_min[j] + fe_per_speed[j] * abs(vel_d[j]):
            where[0] = j
            return 4
    return 0


@njit
def limit_outputs(u_l: np.ndarray, u_n: np.ndarray, nn_on: bool, budget: np.ndarray,
                  u_sum: np.ndarray) -> None:
    """Clip u_n to its budget (in place) and form u = u_l + u_n (eq. 8)."""
    for j in range(u_l.shape[0]):
        if nn_on:
            if u_n[j] > budget[j]:
                u_n[j] = budget[j]
            elif u_n[j] < -budget[j]:
                u_n[j] = -budget[j]
        else:
            u_n[j] = 0.0
        u_sum[j] = u_l[j] + u_n[j]


@njit
def clip_voltage(u: np.ndarray, limit: np.ndarray) -> None:
    for j in range(u.shape[0]):
        if not np.isfinite(u[j]):
            u[j] = 0.0
        elif u[j] > limit[j]:
            u[j] = limit[j]
        elif u[j] < -limit[j]:
            u[j] = -limit[j]


@njit
def project_weights(W: np.ndarray, V: np.ndarray, norm_max: float) -> bool:
    """Keep ‖[W, V]‖ ≤ norm_max by scaling; returns False if a weight is not finite."""
    s = 0.0
    for v in W.ravel():
        s += v * v
    for v in V.ravel():
        s += v * v
    if not np.isfinite(s):
        return False
    if s > norm_max * norm_max:
        scale = norm_max / math.sqrt(s)
        W *= scale
        V *= scale
    return True


class SafetySupervisor:
    """Holds the limits of a validated ``safety`` section for one robot."""

    def __init__(self, section: dict, robot: dict, volt_limit: np.ndarray) -> None:
        joint = np.radians(np.asarray(robot["kinematics"]["joint_limits_deg"], dtype=np.float64))
        margin = math.radians(section["position_margin_deg"])
        fe = section["following_error"]
        fe_min = np.radians(np.asarray(fe["min_deg"], dtype=np.float64))
        self.limits = np.array([joint[:, 0] + margin, joint[:, 1] - margin,        # rows: see POS_LO ...
                                np.radians(np.asarray(section["velocity_limit_deg_s"], dtype=np.float64)),
                                fe_min, np.full(len(fe_min), float(fe["per_speed_s"]))])
        self.volt_limit = np.asarray(volt_limit, dtype=np.float64)
        self.nn_budget = self.volt_limit * float(section["nn_budget_fraction"])
        self.weight_norm_max = float(section["weight_norm_max"])
        self.where = np.zeros(1, dtype=np.int64)

    @staticmethod
    def fault_code(number: int) -> FaultCode:
        return _CODES[number]
