"""Compiled rigid-body dynamics of a serial chain (revolute and prismatic joints): the hot path of
URDF robots.

Featherstone, *Rigid Body Dynamics Algorithms* (Springer 2008): spatial motion vectors [ω; v],
the recursive Newton–Euler algorithm (RNEA, Table 5.1) for h(q, q̇) = C q̇ + g and τ = M q̈ + h,
and the composite-rigid-body algorithm (CRBA, Table 6.2) for M(q); q̈ = M⁻¹(τ − h) by a Cholesky
solve.  The parameters come from a Pinocchio model built from the URDF (``stack.robot.urdf``), which
is also the reference these kernels are tested against (ABA, CRBA, RNEA, to 1e-9).

Chain parameters, per joint i (0-based; joint i's parent is joint i − 1, joint 0's the fixed base):

* ``rot[i]`` (3 × 3), ``pos[i]`` (3): the placement of joint i's frame in its parent's frame
  (rotation from joint to parent coordinates, origin in parent coordinates), as URDF ``<origin>``;
* ``axis[i]`` (3, unit) and ``prismatic[i]``: the joint axis in its own frame, and its type;
* ``inertia[i]`` (6 × 6): the spatial inertia of the body moved by joint i, in joint i's frame;
* ``armature[i]``: rotor inertia at the joint (r² J_m), added to M's diagonal;
* ``gravity`` (3): the gravity vector in base coordinates (m/s²).
"""
from __future__ import annotations

import math

import numpy as np

from stack.jit import njit


def spatial_inertia(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """6 × 6 spatial inertia about a frame's origin of a body with mass, centre of mass ``com`` and
    rotational inertia ``inertia_com`` about the centre of mass (Featherstone eq. 2.63)."""
    cx = np.array([[0.0, -com[2], com[1]], [com[2], 0.0, -com[0]], [-com[1], com[0], 0.0]])
    out = np.zeros((6, 6))
    out[:3, :3] = inertia_com + mass * cx @ cx.T
    out[:3, 3:] = mass * cx
    out[3:, :3] = mass * cx.T
    out[3:, 3:] = mass * np.eye(3)
    return out


@njit
def _joint_transform(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: bool, q: float,
                     E: np.ndarray, r: np.ndarray) -> None:
    """E (3 × 3: parent → joint coordinates) and r (joint origin in parent coordinates) of one joint."""
    ax, ay, az = axis[0], axis[1], axis[2]
    if prismatic:
        for a in range(3):
            r[a] = pos[a] + q * (rot[a, 0] * ax + rot[a, 1] * ay + rot[a, 2] * az)
            for b in range(3):
                E[b, a] = rot[a, b]
        return
    # Rodrigues: Rj = I + s [a]x + (1 − c) [a]x²; R = rot · Rj; E = Rᵀ
    s, c = math.sin(q), math.cos(q)
    t = 1.0 - c
    rj = np.empty((3, 3))
    rj[0, 0] = c + t * ax * ax
    rj[0, 1] = t * ax * ay - s * az
    rj[0, 2] = t * ax * az + s * ay
    rj[1, 0] = t * ay * ax + s * az
    rj[1, 1] = c + t * ay * ay
    rj[1, 2] = t * ay * az - s * ax
    rj[2, 0] = t * az * ax - s * ay
    rj[2, 1] = t * az * ay + s * ax
    rj[2, 2] = c + t * az * az
    for a in range(3):
        r[a] = pos[a]
        for b in range(3):
            acc = 0.0
            for k in range(3):
                acc += rot[a, k] * rj[k, b]
            E[b, a] = acc


@njit
def _motion_transform(E: np.ndarray, r: np.ndarray, m: np.ndarray, out: np.ndarray) -> None:
    """out = X m for X = [E 0; −E r× E]: ω' = E ω, v' = E (v − r × ω)."""
    w0, w1, w2 = m[0], m[1], m[2]
    u0 = m[3] - (r[1] * w2 - r[2] * w1)
    u1 = m[4] - (r[2] * w0 - r[0] * w2)
    u2 = m[5] - (r[0] * w1 - r[1] * w0)
    for a in range(3):
        out[a] = E[a, 0] * w0 + E[a, 1] * w1 + E[a, 2] * w2
        out[3 + a] = E[a, 0] * u0 + E[a, 1] * u1 + E[a, 2] * u2


@njit
def _force_transform_back(E: np.ndarray, r: np.ndarray, f: np.ndarray, out: np.ndarray) -> None:
    """out += Xᵀ f: a force in joint coordinates to parent coordinates (n = Eᵀ n' + r × Eᵀ f')."""
    fx = np.empty(3)
    for a in range(3):
        fx[a] = E[0, a] * f[3] + E[1, a] * f[4] + E[2, a] * f[5]
    for a in range(3):
        out[a] += E[0, a] * f[0] + E[1, a] * f[1] + E[2, a] * f[2]
        out[3 + a] += fx[a]
    out[0] += r[1] * fx[2] - r[2] * fx[1]
    out[1] += r[2] * fx[0] - r[0] * fx[2]
    out[2] += r[0] * fx[1] - r[1] * fx[0]


@njit
def _cross_motion(v: np.ndarray, m: np.ndarray, out: np.ndarray) -> None:
    """out += v ×m m = [ω × m_ω; ω × m_v + v × m_ω]."""
    out[0] += v[1] * m[2] - v[2] * m[1]
    out[1] += v[2] * m[0] - v[0] * m[2]
    out[2] += v[0] * m[1] - v[1] * m[0]
    out[3] += v[1] * m[5] - v[2] * m[4] + v[4] * m[2] - v[5] * m[1]
    out[4] += v[2] * m[3] - v[0] * m[5] + v[5] * m[0] - v[3] * m[2]
    out[5] += v[0] * m[4] - v[1] * m[3] + v[3] * m[1] - v[4] * m[0]


@njit
def _cross_force(v: np.ndarray, f: np.ndarray, out: np.ndarray) -> None:
    """out += v ×f f = [ω × f_n + v × f_f; ω × f_f]."""
    out[0] += v[1] * f[2] - v[2] * f[1] + v[4] * f[5] - v[5] * f[4]
    out[1] += v[2] * f[0] - v[0] * f[2] + v[5] * f[3] - v[3] * f[5]
    out[2] += v[0] * f[1] - v[1] * f[0] + v[3] * f[4] - v[4] * f[3]
    out[3] += v[1] * f[5] - v[2] * f[4]
    out[4] += v[2] * f[3] - v[0] * f[5]
    out[5] += v[0] * f[4] - v[1] * f[3]


@njit
def _transforms(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                q: np.ndarray, E: np.ndarray, r: np.ndarray) -> None:
    for i in range(q.shape[0]):
        _joint_transform(rot[i], pos[i], axis[i], prismatic[i], q[i], E[i], r[i])


@njit
def _subspace(axis: np.ndarray, prismatic: bool, out: np.ndarray) -> None:
    for a in range(6):
        out[a] = 0.0
    o = 3 if prismatic else 0
    for a in range(3):
        out[o + a] = axis[a]


@njit
def rnea(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, inertia: np.ndarray,
         armature: np.ndarray, gravity: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
         with_gravity: bool, work: np.ndarray, out: np.ndarray) -> None:
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (armature included) by the recursive Newton–Euler algorithm.

    ``work`` is scratch of shape (n, 6, 6) or larger in the first axis: rows hold E, r, v, a, f."""
    n = q.shape[0]
    E = work[:n, 0:3, 0:3]
    r = work[:n, 3, 0:3]
    v = work[:n, 4]
    a = work[:n, 5]
    f = np.zeros((n, 6))
    _transforms(rot, pos, axis, prismatic, q, E, r)
    s = np.empty(6)
    vj = np.empty(6)
    v_prev = np.zeros(6)        # the base: at rest, accelerating at −g (gravity as a base acceleration)
    a_prev = np.zeros(6)
    if with_gravity:
        for k in range(3):
            a_prev[3 + k] = -gravity[k]
    for i in range(n):
        _subspace(axis[i], prismatic[i], s)
        for k in range(6):
            vj[k] = s[k] * qd[i]
        _motion_transform(E[i], r[i], v_prev, v[i])
        _motion_transform(E[i], r[i], a_prev, a[i])
        for k in range(6):
            v[i, k] += vj[k]
            a[i, k] += s[k] * qdd[i]
        _cross_motion(v[i], vj, a[i])
        iv = np.zeros(6)
        for k in range(6):
            acc_a = 0.0
            acc_v = 0.0
            for m in range(6):
                acc_a += inertia[i, k, m] * a[i, m]
                acc_v += inertia[i, k, m] * v[i, m]
            f[i, k] = acc_a
            iv[k] = acc_v
        _cross_force(v[i], iv, f[i])
        for k in range(6):
            v_prev[k] = v[i, k]
            a_prev[k] = a[i, k]
    for i in range(n - 1, -1, -1):
        _subspace(axis[i], prismatic[i], s)
        acc = armature[i] * qdd[i]
        for k in range(6):
            acc += s[k] * f[i, k]
        out[i] = acc
        if i > 0:
            _force_transform_back(E[i], r[i], f[i], f[i - 1])


@njit
def crba(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, inertia: np.ndarray,
         armature: np.ndarray, q: np.ndarray, work: np.ndarray, M: np.ndarray) -> None:
    """M(q) (n × n, full symmetric, armature on the diagonal) by the composite-rigid-body algorithm."""
    n = q.shape[0]
    E = work[:n, 0:3, 0:3]
    r = work[:n, 3, 0:3]
    _transforms(rot, pos, axis, prismatic, q, E, r)
    ic = inertia.copy()
    X = np.zeros((6, 6))
    tmp = np.zeros((6, 6))
    F = np.zeros(6)
    G = np.zeros(6)
    s = np.empty(6)
    for i in range(n - 1, -1, -1):
        if i > 0:   # Ic[i-1] += Xᵀ Ic[i] X
            for a in range(3):
                for b in range(3):
                    X[a, b] = E[i, a, b]
                    X[3 + a, 3 + b] = E[i, a, b]
            # −E r× in the lower-left block
            for a in range(3):
                X[3 + a, 0] = -(E[i, a, 1] * r[i, 2] - E[i, a, 2] * r[i, 1])
                X[3 + a, 1] = -(E[i, a, 2] * r[i, 0] - E[i, a, 0] * r[i, 2])
                X[3 + a, 2] = -(E[i, a, 0] * r[i, 1] - E[i, a, 1] * r[i, 0])
            for a in range(6):
                for b in range(6):
                    acc = 0.0
                    for k in range(6):
                        acc += ic[i, a, k] * X[k, b]
                    tmp[a, b] = acc
            for a in range(6):
                for b in range(6):
                    acc = 0.0
                    for k in range(6):
                        acc += X[k, a] * tmp[k, b]
                    ic[i - 1, a, b] += acc
    for i in range(n):
        _subspace(axis[i], prismatic[i], s)
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += ic[i, a, b] * s[b]
            F[a] = acc
        acc = armature[i]
        for a in range(6):
            acc += s[a] * F[a]
        M[i, i] = acc
        for j in range(i - 1, -1, -1):   # F ← X_{j+1}ᵀ F, then M[i, j] = S_jᵀ F
            for a in range(6):
                G[a] = 0.0
            _force_transform_back(E[j + 1], r[j + 1], F, G)
            for a in range(6):
                F[a] = G[a]
            _subspace(axis[j], prismatic[j], s)
            acc = 0.0
            for a in range(6):
                acc += s[a] * F[a]
            M[i, j] = acc
            M[j, i] = acc


@njit
def cholesky_solve(M: np.ndarray, b: np.ndarray, L: np.ndarray, out: np.ndarray) -> None:
    """out = M⁻¹ b for a symmetric positive-definite M (Cholesky M = L Lᵀ; L is scratch)."""
    n = b.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * out[k]
        out[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = out[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * out[k]
        out[i] = acc / L[i, i]


@njit
def forward_dynamics(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                     inertia: np.ndarray, armature: np.ndarray, gravity: np.ndarray, q: np.ndarray,
                     qd: np.ndarray, tau: np.ndarray, work: np.ndarray, M: np.ndarray, L: np.ndarray,
                     h: np.ndarray, out: np.ndarray) -> None:
    """q̈ = M(q)⁻¹ (τ − h(q, q̇)): RNEA for h, CRBA for M, a Cholesky solve."""
    n = q.shape[0]
    zero = np.zeros(n)
    rnea(rot, pos, axis, prismatic, inertia, armature, gravity, q, qd, zero, True, work, h)
    crba(rot, pos, axis, prismatic, inertia, armature, q, work, M)
    for i in range(n):
        h[i] = tau[i] - h[i]
    cholesky_solve(M, h, L, out)


class ChainParams:
    """The parameter arrays of one serial chain (see the module docstring) and scratch buffers."""

    def __init__(self, rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                 inertia: np.ndarray, armature: np.ndarray, gravity: np.ndarray) -> None:
        self.rot = np.ascontiguousarray(rot, dtype=np.float64)
        self.pos = np.ascontiguousarray(pos, dtype=np.float64)
        self.axis = np.ascontiguousarray(axis, dtype=np.float64)
        self.prismatic = np.ascontiguousarray(prismatic, dtype=np.bool_)
        self.inertia = np.ascontiguousarray(inertia, dtype=np.float64)
        self.armature = np.ascontiguousarray(armature, dtype=np.float64)
        self.gravity = np.ascontiguousarray(gravity, dtype=np.float64)
        n = self.n = self.rot.shape[0]
        self.work = np.zeros((n, 6, 6))
        self.L = np.zeros((n, n))
        self.M = np.zeros((n, n))
        self.h = np.zeros(n)

    def args(self) -> tuple:
        return self.rot, self.pos, self.axis, self.prismatic, self.inertia

    def mass_matrix(self, q: np.ndarray, out: np.ndarray) -> None:
        crba(*self.args(), self.armature, q, self.work, out)

    def bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
        rnea(*self.args(), self.armature, self.gravity, q, qd, np.zeros(self.n), True, self.work, out)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, out: np.ndarray) -> None:
        rnea(*self.args(), self.armature, self.gravity, q, qd, qdd, True, self.work, out)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        forward_dynamics(*self.args(), self.armature, self.gravity, q, qd, tau, self.work, self.M,
                         self.L, self.h, out)
