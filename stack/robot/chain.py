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
* ``mass[i]``, ``hvec[i]`` = m c (3) and ``ibar[i]`` (3 × 3): the body moved by joint i, in joint i's
  frame: its mass, first moment (c the centre of mass) and rotational inertia about the frame's origin
  (the spatial inertia [Ī, h×; h×ᵀ, m 1] of Featherstone eq. 2.63, kept in this compact form);
* ``armature[i]``: rotor inertia at the joint (r² J_m), added to M's diagonal;
* ``gravity`` (3): the gravity vector in base coordinates (m/s²).
"""
from __future__ import annotations

import math

import numpy as np

from stack.jit import njit

#: LLVM may reassociate, contract (fused multiply-add), use reciprocals and ignore the sign of zero in
#: these kernels: about 25 % off the forward dynamics (3.7 -> 2.8 us, 6 joints), results within a few
#: 1e-16 (relative) of the strict order.  NaN and infinity keep their meaning (no ``nnan``/``ninf``).
_FAST = {"reassoc", "contract", "arcp", "nsz"}


@njit(inline="always", fastmath=_FAST)
def _joint_transform(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, i: int,
                     q: float, E: np.ndarray, r: np.ndarray) -> None:
    """E[i] (3 × 3: parent → joint coordinates) and r[i] (joint origin in parent coordinates) of joint i.

    The helpers of this module take whole arrays and row indices, never row views: a view passed
    between compiled functions costs a reference count each way, which was most of their time."""
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    if prismatic[i]:
        for a in range(3):
            r[i, a] = pos[i, a] + q * (rot[i, a, 0] * ax + rot[i, a, 1] * ay + rot[i, a, 2] * az)
            for b in range(3):
                E[i, b, a] = rot[i, a, b]
        return
    # Rodrigues: Rj = I + s [a]x + (1 − c) [a]x²; R = rot · Rj; E = Rᵀ
    s, c = math.sin(q), math.cos(q)
    t = 1.0 - c
    r00, r01, r02 = c + t * ax * ax, t * ax * ay - s * az, t * ax * az + s * ay
    r10, r11, r12 = t * ay * ax + s * az, c + t * ay * ay, t * ay * az - s * ax
    r20, r21, r22 = t * az * ax - s * ay, t * az * ay + s * ax, c + t * az * az
    for a in range(3):
        r[i, a] = pos[i, a]
        p0, p1, p2 = rot[i, a, 0], rot[i, a, 1], rot[i, a, 2]
        E[i, 0, a] = p0 * r00 + p1 * r10 + p2 * r20
        E[i, 1, a] = p0 * r01 + p1 * r11 + p2 * r21
        E[i, 2, a] = p0 * r02 + p1 * r12 + p2 * r22


@njit(inline="always", fastmath=_FAST)
def _motion_transform(E: np.ndarray, r: np.ndarray, i: int, m: np.ndarray, out: np.ndarray) -> None:
    """out[i] = X_i m[i − 1] for X = [E 0; −E r× E]: ω' = E ω, v' = E (v − r × ω)."""
    w0, w1, w2 = m[i - 1, 0], m[i - 1, 1], m[i - 1, 2]
    u0 = m[i - 1, 3] - (r[i, 1] * w2 - r[i, 2] * w1)
    u1 = m[i - 1, 4] - (r[i, 2] * w0 - r[i, 0] * w2)
    u2 = m[i - 1, 5] - (r[i, 0] * w1 - r[i, 1] * w0)
    for a in range(3):
        out[i, a] = E[i, a, 0] * w0 + E[i, a, 1] * w1 + E[i, a, 2] * w2
        out[i, 3 + a] = E[i, a, 0] * u0 + E[i, a, 1] * u1 + E[i, a, 2] * u2


@njit(inline="always", fastmath=_FAST)
def _force_transform_back(E: np.ndarray, r: np.ndarray, i: int, f: np.ndarray, fi: int, out: np.ndarray,
                          oi: int) -> None:
    """out[oi] += X_iᵀ f[fi]: a force in joint i's coordinates to its parent's (n = Eᵀ n' + r × Eᵀ f')."""
    f0 = E[i, 0, 0] * f[fi, 3] + E[i, 1, 0] * f[fi, 4] + E[i, 2, 0] * f[fi, 5]
    f1 = E[i, 0, 1] * f[fi, 3] + E[i, 1, 1] * f[fi, 4] + E[i, 2, 1] * f[fi, 5]
    f2 = E[i, 0, 2] * f[fi, 3] + E[i, 1, 2] * f[fi, 4] + E[i, 2, 2] * f[fi, 5]
    for a in range(3):
        out[oi, a] += E[i, 0, a] * f[fi, 0] + E[i, 1, a] * f[fi, 1] + E[i, 2, a] * f[fi, 2]
    out[oi, 3] += f0
    out[oi, 4] += f1
    out[oi, 5] += f2
    out[oi, 0] += r[i, 1] * f2 - r[i, 2] * f1
    out[oi, 1] += r[i, 2] * f0 - r[i, 0] * f2
    out[oi, 2] += r[i, 0] * f1 - r[i, 1] * f0


@njit(fastmath=_FAST)
def _transforms(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                q: np.ndarray, E: np.ndarray, r: np.ndarray) -> None:
    for i in range(q.shape[0]):
        _joint_transform(rot, pos, axis, prismatic, i, q[i], E, r)


@njit(inline="always", fastmath=_FAST)
def _inertia_times(mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray, i: int, w0: float, w1: float,
                   w2: float, l0: float, l1: float, l2: float) -> tuple:
    """Body i's spatial inertia times [ω; v]: [Ī ω + h × v; m v − h × ω] (Featherstone eq. 2.63)."""
    m = mass[i]
    hx, hy, hz = hvec[i, 0], hvec[i, 1], hvec[i, 2]
    n0 = ibar[i, 0, 0] * w0 + ibar[i, 0, 1] * w1 + ibar[i, 0, 2] * w2 + hy * l2 - hz * l1
    n1 = ibar[i, 1, 0] * w0 + ibar[i, 1, 1] * w1 + ibar[i, 1, 2] * w2 + hz * l0 - hx * l2
    n2 = ibar[i, 2, 0] * w0 + ibar[i, 2, 1] * w1 + ibar[i, 2, 2] * w2 + hx * l1 - hy * l0
    return n0, n1, n2, m * l0 - (hy * w2 - hz * w1), m * l1 - (hz * w0 - hx * w2), m * l2 - (hx * w1 - hy * w0)


@njit(fastmath=_FAST)
def _rnea(axis: np.ndarray, prismatic: np.ndarray, mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray,
          armature: np.ndarray, gravity: np.ndarray, E: np.ndarray, r: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
          with_gravity: bool, v: np.ndarray, a: np.ndarray, f: np.ndarray, out: np.ndarray) -> None:
    """RNEA on precomputed joint transforms; v, a, f are (n × 6) scratch."""
    n = qd.shape[0]
    for i in range(n):
        o = 3 if prismatic[i] else 0          # the motion subspace S_i: the axis, angular or linear
        ax0, ax1, ax2 = axis[i, 0], axis[i, 1], axis[i, 2]
        if i == 0:      # the base: at rest, accelerating at −g (gravity as a base acceleration)
            for k in range(6):
                v[0, k] = 0.0
                a[0, k] = 0.0
            if with_gravity:
                for k in range(3):
                    a[0, 3 + k] = -(E[0, k, 0] * gravity[0] + E[0, k, 1] * gravity[1] + E[0, k, 2] * gravity[2])
        else:
            _motion_transform(E, r, i, v, v)
            _motion_transform(E, r, i, a, a)
        w = qd[i]
        # a_i += S q̈ + v_i ×m (S q̇)   (v_i before adding S q̇: the term S q̇ ×m S q̇ vanishes)
        j0, j1, j2 = ax0 * w, ax1 * w, ax2 * w
        if o == 0:
            a[i, 0] += v[i, 1] * j2 - v[i, 2] * j1
            a[i, 1] += v[i, 2] * j0 - v[i, 0] * j2
            a[i, 2] += v[i, 0] * j1 - v[i, 1] * j0
            a[i, 3] += v[i, 4] * j2 - v[i, 5] * j1
            a[i, 4] += v[i, 5] * j0 - v[i, 3] * j2
            a[i, 5] += v[i, 3] * j1 - v[i, 4] * j0
        else:
            a[i, 3] += v[i, 1] * j2 - v[i, 2] * j1
            a[i, 4] += v[i, 2] * j0 - v[i, 0] * j2
            a[i, 5] += v[i, 0] * j1 - v[i, 1] * j0
        v[i, o] += j0
        v[i, o + 1] += j1
        v[i, o + 2] += j2
        a[i, o] += ax0 * qdd[i]
        a[i, o + 1] += ax1 * qdd[i]
        a[i, o + 2] += ax2 * qdd[i]
        # f_i = I a_i + v_i ×f (I v_i)
        f[i, 0], f[i, 1], f[i, 2], f[i, 3], f[i, 4], f[i, 5] = _inertia_times(
            mass, hvec, ibar, i, a[i, 0], a[i, 1], a[i, 2], a[i, 3], a[i, 4], a[i, 5])
        o0, o1, o2, v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2], v[i, 3], v[i, 4], v[i, 5]
        n0, n1, n2, g0, g1, g2 = _inertia_times(mass, hvec, ibar, i, o0, o1, o2, v0, v1, v2)
        # v ×f (n, g) = [ω × n + v × g; ω × g]
        f[i, 0] += o1 * n2 - o2 * n1 + v1 * g2 - v2 * g1
        f[i, 1] += o2 * n0 - o0 * n2 + v2 * g0 - v0 * g2
        f[i, 2] += o0 * n1 - o1 * n0 + v0 * g1 - v1 * g0
        f[i, 3] += o1 * g2 - o2 * g1
        f[i, 4] += o2 * g0 - o0 * g2
        f[i, 5] += o0 * g1 - o1 * g0
    for i in range(n - 1, -1, -1):
        o = 3 if prismatic[i] else 0
        out[i] = armature[i] * qdd[i] + axis[i, 0] * f[i, o] + axis[i, 1] * f[i, o + 1] + axis[i, 2] * f[i, o + 2]
        if i > 0:
            _force_transform_back(E, r, i, f, i, f, i - 1)


@njit(fastmath=_FAST)
def _crba(axis: np.ndarray, prismatic: np.ndarray, mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray,
          armature: np.ndarray, E: np.ndarray, r: np.ndarray, cm: np.ndarray, ch: np.ndarray,
          cI: np.ndarray, F: np.ndarray, M: np.ndarray) -> None:
    """CRBA on precomputed joint transforms; composite bodies (cm, ch, cI) and F (2 × 6) scratch.

    A composite body (m, h, Ī) moves to its parent's frame as m' = m, h' = Eᵀh + m r,
    Ī' = EᵀĪE + (2 hr·r + m r·r) 1 − r hrᵀ − hr rᵀ − m r rᵀ with hr = Eᵀh (Featherstone §2.13)."""
    n = axis.shape[0]
    for i in range(n):
        cm[i] = mass[i]
        for a in range(3):
            ch[i, a] = hvec[i, a]
            for b in range(3):
                cI[i, a, b] = ibar[i, a, b]
    for i in range(n - 1, 0, -1):
        m = cm[i]
        r0, r1, r2 = r[i, 0], r[i, 1], r[i, 2]
        # hr = Eᵀ h (the composite's first moment in parent axes, about the child's origin)
        hr0 = E[i, 0, 0] * ch[i, 0] + E[i, 1, 0] * ch[i, 1] + E[i, 2, 0] * ch[i, 2]
        hr1 = E[i, 0, 1] * ch[i, 0] + E[i, 1, 1] * ch[i, 1] + E[i, 2, 1] * ch[i, 2]
        hr2 = E[i, 0, 2] * ch[i, 0] + E[i, 1, 2] * ch[i, 1] + E[i, 2, 2] * ch[i, 2]
        # Ī' = Eᵀ Ī E − [hr]×[r]× − [r]×[hr]× − m [r]×[r]×, with [a]×[b]× = b aᵀ − (a·b) 1
        hr_r = hr0 * r0 + hr1 * r1 + hr2 * r2
        rr = r0 * r0 + r1 * r1 + r2 * r2
        diag = 2.0 * hr_r + m * rr
        rv = (r0, r1, r2)
        hv = (hr0, hr1, hr2)
        for a in range(3):
            for b in range(a, 3):
                acc = 0.0
                for k in range(3):
                    t = cI[i, k, 0] * E[i, 0, b] + cI[i, k, 1] * E[i, 1, b] + cI[i, k, 2] * E[i, 2, b]
                    acc += E[i, k, a] * t
                acc -= rv[a] * hv[b] + hv[a] * rv[b] + m * rv[a] * rv[b]
                if a == b:
                    acc += diag
                cI[i - 1, a, b] += acc
                if b != a:
                    cI[i - 1, b, a] += acc
        cm[i - 1] += m
        ch[i - 1, 0] += hr0 + m * r0
        ch[i - 1, 1] += hr1 + m * r1
        ch[i - 1, 2] += hr2 + m * r2
    # F[0]: the force column carried down the chain, F[1]: scratch
    for i in range(n):
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        h0, h1, h2 = ch[i, 0], ch[i, 1], ch[i, 2]
        if prismatic[i]:       # F = Ic [0; a] = [h × a; m a]
            F[0, 0], F[0, 1], F[0, 2] = h1 * a2 - h2 * a1, h2 * a0 - h0 * a2, h0 * a1 - h1 * a0
            F[0, 3], F[0, 4], F[0, 5] = cm[i] * a0, cm[i] * a1, cm[i] * a2
        else:                  # F = Ic [a; 0] = [Ī a; a × h]
            for k in range(3):
                F[0, k] = cI[i, k, 0] * a0 + cI[i, k, 1] * a1 + cI[i, k, 2] * a2
            F[0, 3], F[0, 4], F[0, 5] = a1 * h2 - a2 * h1, a2 * h0 - a0 * h2, a0 * h1 - a1 * h0
        o = 3 if prismatic[i] else 0
        M[i, i] = armature[i] + a0 * F[0, o] + a1 * F[0, o + 1] + a2 * F[0, o + 2]
        for j in range(i - 1, -1, -1):   # F ← X_{j+1}ᵀ F, then M[i, j] = S_jᵀ F
            for a in range(6):
                F[1, a] = 0.0
            _force_transform_back(E, r, j + 1, F, 0, F, 1)
            for a in range(6):
                F[0, a] = F[1, a]
            oj = 3 if prismatic[j] else 0
            acc = axis[j, 0] * F[0, oj] + axis[j, 1] * F[0, oj + 1] + axis[j, 2] * F[0, oj + 2]
            M[i, j] = acc
            M[j, i] = acc


@njit(fastmath=_FAST)
def rnea(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, mass: np.ndarray,
         hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray, gravity: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
         with_gravity: bool, E: np.ndarray, r: np.ndarray, v: np.ndarray, a: np.ndarray, f: np.ndarray,
         out: np.ndarray) -> None:
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (armature included) by the recursive Newton–Euler algorithm.
    E (n × 3 × 3), r, v, a, f: scratch."""
    _transforms(rot, pos, axis, prismatic, q, E, r)
    _rnea(axis, prismatic, mass, hvec, ibar, armature, gravity, E, r, qd, qdd, with_gravity, v, a, f, out)


@njit(fastmath=_FAST)
def crba(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, mass: np.ndarray,
         hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray, q: np.ndarray, E: np.ndarray,
         r: np.ndarray, cm: np.ndarray, ch: np.ndarray, cI: np.ndarray, F: np.ndarray, M: np.ndarray) -> None:
    """M(q) (n × n, full symmetric, armature on the diagonal) by the composite-rigid-body algorithm."""
    _transforms(rot, pos, axis, prismatic, q, E, r)
    _crba(axis, prismatic, mass, hvec, ibar, armature, E, r, cm, ch, cI, F, M)


@njit(fastmath=_FAST)
def cholesky_factor(M: np.ndarray, L: np.ndarray) -> None:
    """M = L Lᵀ for a symmetric positive-definite M (the lower triangle of L is written)."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]


@njit(fastmath=_FAST)
def cholesky_substitute(L: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = (L Lᵀ)⁻¹ b by forward and back substitution on a factor of ``cholesky_factor``."""
    n = b.shape[0]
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


@njit(fastmath=_FAST)
def cholesky_solve(M: np.ndarray, b: np.ndarray, L: np.ndarray, out: np.ndarray) -> None:
    """out = M⁻¹ b for a symmetric positive-definite M (Cholesky M = L Lᵀ; L is scratch)."""
    cholesky_factor(M, L)
    cholesky_substitute(L, b, out)


@njit(fastmath=_FAST)
def forward_dynamics(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                     mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray,
                     gravity: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, E: np.ndarray,
                     r: np.ndarray, v: np.ndarray, a: np.ndarray, f: np.ndarray, cm: np.ndarray,
                     ch: np.ndarray, cI: np.ndarray, F: np.ndarray, M: np.ndarray, L: np.ndarray,
                     h: np.ndarray, out: np.ndarray) -> None:
    """q̈ = M(q)⁻¹ (τ − h(q, q̇)): RNEA for h (q̈ = 0: ``out`` is zeroed first and used as q̈),
    CRBA for M, a Cholesky solve."""
    n = q.shape[0]
    _transforms(rot, pos, axis, prismatic, q, E, r)
    for i in range(n):
        out[i] = 0.0
    _rnea(axis, prismatic, mass, hvec, ibar, armature, gravity, E, r, qd, out, True, v, a, f, h)
    _crba(axis, prismatic, mass, hvec, ibar, armature, E, r, cm, ch, cI, F, M)
    for i in range(n):
        h[i] = tau[i] - h[i]
    cholesky_solve(M, h, L, out)


@njit(fastmath=_FAST)
def inverse_inertia(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                    mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray,
                    q: np.ndarray, k: np.ndarray, coupled: bool, E: np.ndarray, r: np.ndarray,
                    cm: np.ndarray, ch: np.ndarray, cI: np.ndarray, F: np.ndarray, M: np.ndarray,
                    L: np.ndarray, col: np.ndarray, out: np.ndarray) -> None:
    """out = L̄⁻¹(q) = M(q)⁻¹ K (eqs. 22, 25), or its diagonal K_j / M_jj when not ``coupled``."""
    n = q.shape[0]
    _transforms(rot, pos, axis, prismatic, q, E, r)
    _crba(axis, prismatic, mass, hvec, ibar, armature, E, r, cm, ch, cI, F, M)
    if not coupled:
        for i in range(n):
            for j in range(n):
                out[i, j] = k[j] / M[j, j] if i == j else 0.0
        return
    unit = F[0, :n]
    cholesky_factor(M, L)                  # once: each column of M⁻¹ is a substitution on it
    for j in range(n):
        for i in range(n):
            unit[i] = 1.0 if i == j else 0.0
        cholesky_substitute(L, unit, col)
        for i in range(n):
            out[i, j] = col[i] * k[j]


class ChainParams:
    """The parameter arrays of one serial chain (see the module docstring) and its scratch buffers
    (allocated once: the kernels allocate nothing).  ``com`` and ``inertia_com`` per body: the centre
    of mass and the rotational inertia about it, in the joint's frame (URDF ``<inertial>``)."""

    def __init__(self, rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                 mass: np.ndarray, com: np.ndarray, inertia_com: np.ndarray, armature: np.ndarray,
                 gravity: np.ndarray) -> None:
        def arr(x: np.ndarray, dtype: type = np.float64) -> np.ndarray:
            return np.ascontiguousarray(x, dtype=dtype)

        self.rot, self.pos, self.axis = arr(rot), arr(pos), arr(axis)
        self.prismatic = arr(prismatic, np.bool_)
        self.mass = arr(mass)
        com = arr(com)
        self.hvec = arr(self.mass[:, None] * com)
        # Ī = I_c + m ([c]×[c]×ᵀ) = I_c + m (c·c 1 − c cᵀ)   (parallel axis)
        self.ibar = arr(arr(inertia_com) + self.mass[:, None, None] * (
            np.einsum("ij,kl->ikl", (com * com).sum(axis=1)[:, None], np.eye(3)) - np.einsum("ik,il->ikl", com, com)))
        self.armature = arr(armature)
        self.gravity = arr(gravity)
        n = self.n = self.rot.shape[0]
        self.E, self.r = np.zeros((n, 3, 3)), np.zeros((n, 3))
        self.v, self.a, self.f = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
        self.cm, self.ch, self.cI = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
        self.F = np.zeros((2, max(6, n)))
        self.M, self.L, self.h, self.col = np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._zero = np.zeros(n)

    def model_args(self) -> tuple:
        """The parameter arrays, in the kernels' argument order."""
        return self.rot, self.pos, self.axis, self.prismatic, self.mass, self.hvec, self.ibar, self.armature

    def fd_scratch(self) -> tuple:
        """Scratch arrays of ``forward_dynamics`` after τ: E, r, v, a, f, cm, ch, cI, F, M, L, h."""
        return self.E, self.r, self.v, self.a, self.f, self.cm, self.ch, self.cI, self.F, self.M, self.L, self.h

    def mass_matrix(self, q: np.ndarray, out: np.ndarray) -> None:
        crba(*self.model_args(), q, self.E, self.r, self.cm, self.ch, self.cI, self.F, out)

    def bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
        rnea(*self.model_args(), self.gravity, q, qd, self._zero, True, self.E, self.r, self.v, self.a,
             self.f, out)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, out: np.ndarray) -> None:
        rnea(*self.model_args(), self.gravity, q, qd, qdd, True, self.E, self.r, self.v, self.a, self.f, out)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        forward_dynamics(*self.model_args(), self.gravity, q, qd, tau, *self.fd_scratch(), out)

    def inverse_inertia(self, q: np.ndarray, k: np.ndarray, coupled: bool, out: np.ndarray) -> None:
        inverse_inertia(*self.model_args(), q, k, coupled, self.E, self.r, self.cm, self.ch, self.cI,
                        self.F, self.M, self.L, self.col, out)
