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
    r00, r01, r02 = c + t * ax * ax, t * ax * ay - s * az, t * ax * az + s * ay
    r10, r11, r12 = t * ay * ax + s * az, c + t * ay * ay, t * ay * az - s * ax
    r20, r21, r22 = t * az * ax - s * ay, t * az * ay + s * ax, c + t * az * az
    for a in range(3):
        r[a] = pos[a]
        p0, p1, p2 = rot[a, 0], rot[a, 1], rot[a, 2]
        E[0, a] = p0 * r00 + p1 * r10 + p2 * r20
        E[1, a] = p0 * r01 + p1 * r11 + p2 * r21
        E[2, a] = p0 * r02 + p1 * r12 + p2 * r22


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
    f0 = E[0, 0] * f[3] + E[1, 0] * f[4] + E[2, 0] * f[5]
    f1 = E[0, 1] * f[3] + E[1, 1] * f[4] + E[2, 1] * f[5]
    f2 = E[0, 2] * f[3] + E[1, 2] * f[4] + E[2, 2] * f[5]
    for a in range(3):
        out[a] += E[0, a] * f[0] + E[1, a] * f[1] + E[2, a] * f[2]
    out[3] += f0
    out[4] += f1
    out[5] += f2
    out[0] += r[1] * f2 - r[2] * f1
    out[1] += r[2] * f0 - r[0] * f2
    out[2] += r[0] * f1 - r[1] * f0


@njit
def _transforms(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                q: np.ndarray, E: np.ndarray, r: np.ndarray) -> None:
    for i in range(q.shape[0]):
        _joint_transform(rot[i], pos[i], axis[i], prismatic[i], q[i], E[i], r[i])


@njit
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
            _motion_transform(E[i], r[i], v[i - 1], v[i])
            _motion_transform(E[i], r[i], a[i - 1], a[i])
        w = qd[i]
        # a_i += S q̈ + v_i ×m (S q̇)   (v_i before adding S q̇: the term S q̇ ×m S q̇ vanishes)
        j0, j1, j2 = ax0 * w, ax1 * w, ax2 * w
        vi = v[i]
        ai = a[i]
        if o == 0:
            ai[0] += vi[1] * j2 - vi[2] * j1
            ai[1] += vi[2] * j0 - vi[0] * j2
            ai[2] += vi[0] * j1 - vi[1] * j0
            ai[3] += vi[4] * j2 - vi[5] * j1
            ai[4] += vi[5] * j0 - vi[3] * j2
            ai[5] += vi[3] * j1 - vi[4] * j0
        else:
            ai[3] += vi[1] * j2 - vi[2] * j1
            ai[4] += vi[2] * j0 - vi[0] * j2
            ai[5] += vi[0] * j1 - vi[1] * j0
        vi[o] += j0
        vi[o + 1] += j1
        vi[o + 2] += j2
        ai[o] += ax0 * qdd[i]
        ai[o + 1] += ax1 * qdd[i]
        ai[o + 2] += ax2 * qdd[i]
        # f_i = I a_i + v_i ×f (I v_i), with I [ω; v] = [Ī ω + h × v; m v − h × ω]
        m = mass[i]
        hx, hy, hz = hvec[i, 0], hvec[i, 1], hvec[i, 2]
        Ib = ibar[i]
        fi = f[i]
        for src in range(2):
            z = ai if src == 0 else vi
            w0, w1, w2, l0, l1, l2 = z[0], z[1], z[2], z[3], z[4], z[5]
            n0 = Ib[0, 0] * w0 + Ib[0, 1] * w1 + Ib[0, 2] * w2 + hy * l2 - hz * l1
            n1 = Ib[1, 0] * w0 + Ib[1, 1] * w1 + Ib[1, 2] * w2 + hz * l0 - hx * l2
            n2 = Ib[2, 0] * w0 + Ib[2, 1] * w1 + Ib[2, 2] * w2 + hx * l1 - hy * l0
            g0 = m * l0 - (hy * w2 - hz * w1)
            g1 = m * l1 - (hz * w0 - hx * w2)
            g2 = m * l2 - (hx * w1 - hy * w0)
            if src == 0:
                fi[0], fi[1], fi[2], fi[3], fi[4], fi[5] = n0, n1, n2, g0, g1, g2
            else:           # v ×f (n, g) = [ω × n + v × g; ω × g]
                o0, o1, o2, v0, v1, v2 = vi[0], vi[1], vi[2], vi[3], vi[4], vi[5]
                fi[0] += o1 * n2 - o2 * n1 + v1 * g2 - v2 * g1
                fi[1] += o2 * n0 - o0 * n2 + v2 * g0 - v0 * g2
                fi[2] += o0 * n1 - o1 * n0 + v0 * g1 - v1 * g0
                fi[3] += o1 * g2 - o2 * g1
                fi[4] += o2 * g0 - o0 * g2
                fi[5] += o0 * g1 - o1 * g0
    for i in range(n - 1, -1, -1):
        o = 3 if prismatic[i] else 0
        out[i] = armature[i] * qdd[i] + axis[i, 0] * f[i, o] + axis[i, 1] * f[i, o + 1] + axis[i, 2] * f[i, o + 2]
        if i > 0:
            _force_transform_back(E[i], r[i], f[i], f[i - 1])


@njit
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
        Ei, ri = E[i], r[i]
        m = cm[i]
        r0, r1, r2 = ri[0], ri[1], ri[2]
        # hr = Eᵀ h (the composite's first moment in parent axes, about the child's origin)
        hr0 = Ei[0, 0] * ch[i, 0] + Ei[1, 0] * ch[i, 1] + Ei[2, 0] * ch[i, 2]
        hr1 = Ei[0, 1] * ch[i, 0] + Ei[1, 1] * ch[i, 1] + Ei[2, 1] * ch[i, 2]
        hr2 = Ei[0, 2] * ch[i, 0] + Ei[1, 2] * ch[i, 1] + Ei[2, 2] * ch[i, 2]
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
                    t = cI[i, k, 0] * Ei[0, b] + cI[i, k, 1] * Ei[1, b] + cI[i, k, 2] * Ei[2, b]
                    acc += Ei[k, a] * t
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
    Fa, Fb = F[0], F[1]
    for i in range(n):
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        h0, h1, h2 = ch[i, 0], ch[i, 1], ch[i, 2]
        Ic = cI[i]
        if prismatic[i]:       # F = Ic [0; a] = [h × a; m a]
            Fa[0], Fa[1], Fa[2] = h1 * a2 - h2 * a1, h2 * a0 - h0 * a2, h0 * a1 - h1 * a0
            Fa[3], Fa[4], Fa[5] = cm[i] * a0, cm[i] * a1, cm[i] * a2
        else:                  # F = Ic [a; 0] = [Ī a; a × h]
            for k in range(3):
                Fa[k] = Ic[k, 0] * a0 + Ic[k, 1] * a1 + Ic[k, 2] * a2
            Fa[3], Fa[4], Fa[5] = a1 * h2 - a2 * h1, a2 * h0 - a0 * h2, a0 * h1 - a1 * h0
        o = 3 if prismatic[i] else 0
        M[i, i] = armature[i] + a0 * Fa[o] + a1 * Fa[o + 1] + a2 * Fa[o + 2]
        for j in range(i - 1, -1, -1):   # F ← X_{j+1}ᵀ F, then M[i, j] = S_jᵀ F
            for a in range(6):
                Fb[a] = 0.0
            _force_transform_back(E[j + 1], r[j + 1], Fa, Fb)
            for a in range(6):
                Fa[a] = Fb[a]
            oj = 3 if prismatic[j] else 0
            acc = axis[j, 0] * Fa[oj] + axis[j, 1] * Fa[oj + 1] + axis[j, 2] * Fa[oj + 2]
            M[i, j] = acc
            M[j, i] = acc


@njit
def rnea(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, mass: np.ndarray,
         hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray, gravity: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
         with_gravity: bool, E: np.ndarray, r: np.ndarray, v: np.ndarray, a: np.ndarray, f: np.ndarray,
         out: np.ndarray) -> None:
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (armature included) by the recursive Newton–Euler algorithm.
    E (n × 3 × 3), r, v, a, f: scratch."""
    _transforms(rot, pos, axis, prismatic, q, E, r)
    _rnea(axis, prismatic, mass, hvec, ibar, armature, gravity, E, r, qd, qdd, with_gravity, v, a, f, out)


@njit
def crba(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray, mass: np.ndarray,
         hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray, q: np.ndarray, E: np.ndarray,
         r: np.ndarray, cm: np.ndarray, ch: np.ndarray, cI: np.ndarray, F: np.ndarray, M: np.ndarray) -> None:
    """M(q) (n × n, full symmetric, armature on the diagonal) by the composite-rigid-body algorithm."""
    _transforms(rot, pos, axis, prismatic, q, E, r)
    _crba(axis, prismatic, mass, hvec, ibar, armature, E, r, cm, ch, cI, F, M)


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


@njit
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
    for j in range(n):
        for i in range(n):
            unit[i] = 1.0 if i == j else 0.0
        cholesky_solve(M, unit, L, col)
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
