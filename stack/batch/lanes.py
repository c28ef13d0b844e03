"""The batch tick robot-inner: B robots side by side in SIMD lanes, stage by stage.

``stack.batch.kernel.run_batch`` runs robot after robot, each robot's whole segment the single
robot's compiled code.  Here every stage of the tick - read (the simulated encoder) → decode →
estimate (low-pass difference) → desired row and errors (eq. 11) → control (PID of eq. 9, u_n of
eq. 10) → safety checks → learn (L̄⁻¹(θ) of eq. 25, b of eq. 27, eqs. 12-21, the projection) →
budget, eq. (8) → dead-zone compensation → voltage limit → write (the ServoIO clip, the D/A, the
RK4 plant of eqs. 1-3) → record - is one loop over the robots with the robot axis last and
contiguous (``run`` moves it there and back), so LLVM runs 4 robots per AVX2 instruction.  Loops over joints, hidden
nodes and inputs sit outside the robot loops; each robot's sums keep the single path's order.

The numbers are the single robot's code's, bit for bit: the same operations in the same order
(each robot's sums keep the single path's order), and exp, tanh, sin and cos from ``stack.vecmath``,
which the single robot's code calls too (``tests/test_lanes.py``, ``tests/test_batch.py``).  A robot
that faults is not finished here: its lane is flagged (``bad``) and ``stack.batch.engine`` runs that
robot's segment again from its saved state on the single robot's kernel, so a faulted robot's
fault, tick and safe state are exactly a single run's (``run`` works on copies of the state, so the
saved state is as it was, even for a robot alone in its batch).

Covered (``groups``): the AdeptOne closed-form plant without the Stribeck term, 2 joints, the
paper's nn controller in every structure, input, activation, sensitivity kind, PID extra, dead
zone and linear path; one kernel call per group of robots whose code-selecting flags (structure,
sensitivity kind, ...) and sensitivity-ring positions are equal.  Anything else runs
``run_batch`` in the same batch.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from drivers.sim.plant import (dead_band, P_A1, P_A2, P_A3, P_BL, P_BR, P_BV, P_DC, P_DS, P_EPS, P_FV, P_K, P_ML,
                               P_MR, P_TE)
from stack.batch import kernel as K
from stack import vecmath as vm
from stack.jit import njit
from stack.controllers.neural import ERROR, MEASURED
from stack.pid import FF1, I_LIMIT, KI, KP, KV, OUT_LIMIT, pid_joint
from stack.safety import FE_MIN, FE_PER_SPEED, POS_HI, POS_LO, VEL_MAX

_LANE = {"inline": "always", "error_model": "numpy"}


@njit(**_LANE)
def _finite(v: float) -> bool:
    """``np.isfinite`` as arithmetic (NaN and ±inf give v - v = NaN), which LLVM vectorises."""
    return v - v == 0.0


@njit(**_LANE)
def _derivatives(a1: float, a2: float, a3: float, dc1: float, dc2: float, e1: float, e2: float, te1: float,
                 te2: float, k1: float, k2: float, fv1: float, fv2: float, bv1: float, bv2: float, v1: float,
                 v2: float, q2: float, w1: float, w2: float, t1: float, t2: float
                 ) -> tuple[float, float, float, float, float, float]:
    """``drivers.sim.plant._derivatives`` (eqs. 1-3, no Stribeck term) on one robot's scalars:
    (θ̇1, θ̇2, θ̈1, θ̈2, τ̇1, τ̇2)."""
    s2, c2 = vm.sincos(q2)
    m11 = a1 + 2.0 * a3 * c2
    m12 = a2 + a3 * c2
    h1 = -a3 * s2 * (2.0 * w1 * w2 + w2 * w2)
    h2 = a3 * s2 * w1 * w1
    g1 = k1 * (v1 - fv1 * w1)
    g2 = k2 * (v2 - fv2 * w2)
    r1 = (t1 if te1 > 0.0 else g1) - bv1 * w1 - k1 * ((dc1 + 0.0) * vm.tanh(w1 / e1))
    r2 = (t2 if te2 > 0.0 else g2) - bv2 * w2 - k2 * ((dc2 + 0.0) * vm.tanh(w2 / e2))
    r1 -= h1
    r2 -= h2
    det = m11 * a2 - m12 * m12
    return (w1, w2, (a2 * r1 - m12 * r2) / det, (-m12 * r1 + m11 * r2) / det,
            (g1 - t1) / te1 if te1 > 0.0 else 0.0, (g2 - t2) / te2 if te2 > 0.0 else 0.0)


@njit(error_model="numpy")
def _plant(lo: int, hi: int, p: np.ndarray, u: np.ndarray, x: np.ndarray, period: np.ndarray, substeps: int,
           v: np.ndarray) -> None:
    """``drivers.sim.plant.step_plant`` for robots lo..hi-1: one control period under the held
    voltages ``u`` (2, B), RK4 sub-steps; ``v`` (2, B) scratch."""
    ulo, uhi = np.uint64(lo), np.uint64(hi)     # unsigned: no negative-index wrap (LLVM then vectorises)
    for r in range(ulo, uhi):
        v[0, r] = dead_band(u[0, r], p[P_BR, r], p[P_BL, r], p[P_MR, r], p[P_ML, r])
        v[1, r] = dead_band(u[1, r], p[P_BR + 1, r], p[P_BL + 1, r], p[P_MR + 1, r], p[P_ML + 1, r])
    for _ in range(substeps):
        for r in range(ulo, uhi):
            h = period[r] / substeps
            a1, a2, a3 = p[P_A1, r], p[P_A2, r], p[P_A3, r]
            dc1, dc2, e1, e2 = p[P_DC, r], p[P_DC + 1, r], p[P_EPS, r], p[P_EPS + 1, r]
            te1, te2, k1, k2 = p[P_TE, r], p[P_TE + 1, r], p[P_K, r], p[P_K + 1, r]
            fv1, fv2, bv1, bv2 = p[P_FV, r], p[P_FV + 1, r], p[P_BV, r], p[P_BV + 1, r]
            v1, v2 = v[0, r], v[1, r]
            q1, q2, w1, w2, t1, t2 = x[0, r], x[1, r], x[2, r], x[3, r], x[4, r], x[5, r]
            a = _derivatives(a1, a2, a3, dc1, dc2, e1, e2, te1, te2, k1, k2, fv1, fv2, bv1, bv2, v1, v2,
                             q2, w1, w2, t1, t2)
            b = _derivatives(a1, a2, a3, dc1, dc2, e1, e2, te1, te2, k1, k2, fv1, fv2, bv1, bv2, v1, v2,
                             q2 + 0.5 * h * a[1], w1 + 0.5 * h * a[2], w2 + 0.5 * h * a[3],
                             t1 + 0.5 * h * a[4], t2 + 0.5 * h * a[5])
            c = _derivatives(a1, a2, a3, dc1, dc2, e1, e2, te1, te2, k1, k2, fv1, fv2, bv1, bv2, v1, v2,
                             q2 + 0.5 * h * b[1], w1 + 0.5 * h * b[2], w2 + 0.5 * h * b[3],
                             t1 + 0.5 * h * b[4], t2 + 0.5 * h * b[5])
            d = _derivatives(a1, a2, a3, dc1, dc2, e1, e2, te1, te2, k1, k2, fv1, fv2, bv1, bv2, v1, v2,
                             q2 + h * c[1], w1 + h * c[2], w2 + h * c[3], t1 + h * c[4], t2 + h * c[5])
            x[0, r] = q1 + h / 6.0 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0])
            x[1, r] = q2 + h / 6.0 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1])
            x[2, r] = w1 + h / 6.0 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2])
            x[3, r] = w2 + h / 6.0 * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3])
            x[4, r] = t1 + h / 6.0 * (a[4] + 2.0 * b[4] + 2.0 * c[4] + d[4])
            x[5, r] = t2 + h / 6.0 * (a[5] + 2.0 * b[5] + 2.0 * c[5] + d[5])
    for r in range(ulo, uhi):      # T_e = 0: the torque follows the voltage at once
        for j in range(2):
            if p[P_TE + j, r] <= 0.0:
                x[4 + j, r] = p[P_K + j, r] * (v[j, r] - p[P_FV + j, r] * x[2 + j, r])


@njit(error_model="numpy")
def lanes_segment(lo: int, hi: int, ticks: int, nn_output: bool, learning: bool, substeps: int, mode: int,
                  bipolar: bool, skind: int, conditional: bool, coupled: bool, dz_on: bool, head0: int,
                  pos_d: np.ndarray, vel_d: np.ndarray, vel_cmp: np.ndarray, acc_d: np.ndarray,
                  params: np.ndarray, x: np.ndarray, period: np.ndarray, counts_per_rad: np.ndarray,
                  plant_mask: np.ndarray, noise: np.ndarray, clock: np.ndarray, dac: np.ndarray,
                  dac_counts: np.ndarray, volts: np.ndarray, io_limit: np.ndarray, command: np.ndarray,
                  counts: np.ndarray, enc_last: np.ndarray, enc_total: np.ndarray, enc_wide: np.ndarray,
                  enc_half: np.ndarray, enc_mask: np.ndarray, rad_per_count: np.ndarray,
                  enc_offset: np.ndarray, theta: np.ndarray,
                  est_last: np.ndarray, est_age: np.ndarray, vel: np.ndarray, est: np.ndarray,
                  qd: np.ndarray, ad: np.ndarray, e: np.ndarray, deg: np.ndarray, gains: np.ndarray,
                  integ: np.ndarray, saturated: np.ndarray, u_l: np.ndarray, in_scale: np.ndarray,
                  xin: np.ndarray, W: np.ndarray, V: np.ndarray, f: np.ndarray, u_n: np.ndarray,
                  window_s: np.ndarray, model: np.ndarray, kconst: np.ndarray, linv: np.ndarray,
                  ring: np.ndarray, acc: np.ndarray, b: np.ndarray, gamma: np.ndarray, lam: np.ndarray,
                  g: np.ndarray, dv: np.ndarray, norm_max: np.ndarray, C: np.ndarray, c_rate: np.ndarray,
                  limits: np.ndarray, budget: np.ndarray, volt_limit: np.ndarray, dz: np.ndarray,
                  dz_delta: np.ndarray, u_sum: np.ndarray, u: np.ndarray, rec: np.ndarray, sums: np.ndarray,
                  bad: np.ndarray) -> None:
    """``ticks`` ticks of robots lo..hi-1 (module docstring); every array has the robot axis last.
    ``bad[r]``: the tick robot r faulted at (-1: none), after which its lane is not to be used."""
    B = x.shape[1]
    ulo, uhi = np.uint64(lo), np.uint64(hi)     # unsigned: no negative-index wrap (LLVM then vectorises)
    n_in, hidden = W.shape[0], W.shape[1]
    n_v = V.shape[0]
    n_c = C.shape[0]
    size = ring.shape[0]
    recording = rec.shape[0] > 0
    t_now = np.empty(B)
    dt_now = np.empty(B)
    fresh = np.zeros(B, dtype=np.bool_)
    z = np.empty(B)
    s = np.empty(B)
    ok = np.empty(B, dtype=np.bool_)
    v_scratch = np.empty((2, B))
    head = head0
    for k in range(ticks):
        # read: the plant's time, whether it is new (SimServoIO._read), the estimator's alpha
        for r in range(ulo, uhi):
            t = clock[K.CLK_TICKS, r] * period[r]
            last_t = clock[K.CLK_LAST, r]
            fr = t > last_t
            dt = t - last_t if fr else 0.0
            clock[K.CLK_LAST, r] = t if fr else last_t
            t_now[r] = t
            dt_now[r] = dt
            fresh[r] = fr
            if dt != est[K.EST_DT, r]:                      # LowPassDifference.update (rare)
                est[K.EST_DT, r] = dt
                tau = est[K.EST_TAU, r]
                est[K.EST_ALPHA, r] = 1.0 if tau == 0.0 or dt <= 0.0 else 1.0 - math.exp(-dt / tau)
        for j in range(2):
            # encoder counts (encoder_counts), unwrap and radians (stack.encoder._decode), the
            # low-pass difference (stack.velocity._lowpass_step), q_d and e (eq. 11, tick_inputs)
            for r in range(ulo, uhi):
                c = np.int64(math.floor(x[j, r] * counts_per_rad[j, r] + noise[k, j, r])) & plant_mask[r]
                d = c - enc_last[j, r]
                d = d if enc_wide[r] else ((d + enc_half[r]) & enc_mask[r]) - enc_half[r]
                counts[j, r] = c
                enc_total[j, r] += d
                enc_last[j, r] = c
                th = enc_offset[j, r] + enc_total[j, r] * rad_per_count[j, r]
                fr = fresh[r]
                last, age, w = est_last[j, r], est_age[j, r], vel[j, r]
                raw = (th - last) / (age + dt_now[r])      # fresh: the difference since the last sample
                w_new = w + est[K.EST_ALPHA, r] * (raw - w)
                vel[j, r] = w_new if fr else w
                est_last[j, r] = th if fr else last
                est_age[j, r] = 0.0 if fr else age
                th = th if fr else last + w * age           # stale: predicted at constant velocity
                theta[j, r] = th
                qd[j, r] = pos_d[k, j, r]
                qd[2 + j, r] = vel_d[k, j, r]
                ad[j, r] = acc_d[k, j, r]
                e[j, r] = qd[j, r] - th
                e[2 + j, r] = vel_cmp[k, j, r] - vel[j, r]
        # control: PID, eq. (9)
        for j in range(2):
            for r in range(ulo, uhi):
                uj, ig, sat = pid_joint(e[j, r], e[2 + j, r], qd[2 + j, r], dt_now[r], deg[r], gains[KP, j, r],
                                   gains[KV, j, r], gains[KI, j, r], gains[FF1, j, r], gains[I_LIMIT, j, r],
                                   gains[OUT_LIMIT, j, r], conditional, integ[j, r], saturated[j, r], u_l[j, r])
                u_l[j, r] = uj
                integ[j, r] = ig
                saturated[j, r] = sat
        if nn_output:            # u_n = V f(W q), eq. (10) (stack.controllers.neural.nn_command)
            for j in range(2):
                if mode == MEASURED:
                    for r in range(ulo, uhi):
                        xin[j, r] = theta[j, r]
                        xin[2 + j, r] = vel[j, r]
                elif mode == ERROR:
                    for r in range(ulo, uhi):
                        xin[j, r] = e[j, r]
                        xin[2 + j, r] = e[2 + j, r]
                else:
                    for r in range(ulo, uhi):
                        xin[j, r] = qd[j, r] * in_scale[j, r]
                        xin[2 + j, r] = qd[2 + j, r] * in_scale[2 + j, r]
                        xin[4 + j, r] = ad[j, r] * in_scale[4 + j, r]
            for h in range(hidden):
                for r in range(ulo, uhi):
                    z[r] = 0.0
                for i in range(n_in):
                    for r in range(ulo, uhi):
                        z[r] += W[i, h, r] * xin[i, r]
                if bipolar:
                    for r in range(ulo, uhi):
                        f[h, r] = vm.tanh(z[r])
                else:
                    for r in range(ulo, uhi):
                        f[h, r] = vm.sigmoid(z[r])
            for m in range(2):
                for r in range(ulo, uhi):
                    z[r] = 0.0
                for h in range(n_v):
                    for r in range(ulo, uhi):
                        z[r] += V[h, m, r] * f[h, r]
                for r in range(ulo, uhi):
                    u_n[m, r] = z[r]
                for i in range(n_c):
                    for r in range(ulo, uhi):
                        u_n[m, r] += C[i, m, r] * xin[i, r]
        # safety checks 1-3 (stack.safety.check_state): the lane is flagged, the robot replayed
        for r in range(ulo, uhi):
            fault = False
            for j in range(2):
                th, w = theta[j, r], vel[j, r]
                fault |= not (_finite(th) and _finite(w) and _finite(u_l[j, r])
                              and _finite(u_n[j, r]))
                fault |= (th < limits[POS_LO, j, r]) | (th > limits[POS_HI, j, r])
                fault |= abs(w) > limits[VEL_MAX, j, r]
                fault |= abs(e[j, r]) > limits[FE_MIN, j, r] + limits[FE_PER_SPEED, j, r] * abs(qd[2 + j, r])
            bad[r] = k if fault and bad[r] < 0 else bad[r]
        if learning:             # eqs. (12)-(27) (stack.controllers.neural.nn_adapt)
            for r in range(ulo, uhi):
                # L̄⁻¹(θ), eq. (25) (stack.robot.adeptone.inverse_inertia)
                c2 = vm.sincos(theta[1, r])[1]
                a1, a2, a3 = model[0, r], model[1, r], model[2, r]
                m11 = a1 + 2.0 * a3 * c2
                m12 = a2 + a3 * c2
                k0, k1 = kconst[0, r], kconst[1, r]
                if coupled:
                    det = m11 * a2 - m12 * m12
                    linv[0, 0, r] = a2 / det * k0
                    linv[0, 1, r] = -m12 / det * k1
                    linv[1, 0, r] = -m12 / det * k0
                    linv[1, 1, r] = m11 / det * k1
                else:
                    linv[0, 0, r] = k0 / m11
                    linv[1, 1, r] = k1 / a2
                    linv[0, 1, r] = 0.0
                    linv[1, 0, r] = 0.0
            for i in range(2):   # b of eq. (27) (stack.sensitivity.accumulate_b)
                for m in range(2):
                    if skind == 0:
                        for r in range(ulo, uhi):
                            acc[i, m, r] += dt_now[r] * linv[i, m, r]
                    elif skind == 1:
                        for r in range(ulo, uhi):
                            acc[i, m, r] = dt_now[r] * linv[i, m, r]
                    else:
                        for r in range(ulo, uhi):
                            step = dt_now[r] * linv[i, m, r]
                            acc[i, m, r] += step - ring[head, i, m, r]
                            ring[head, i, m, r] = step
                    for r in range(ulo, uhi):
                        b[2 + i, m, r] = acc[i, m, r]
                        b[i, m, r] = 0.5 * window_s[r] * acc[i, m, r] if skind == 3 else 0.0
            if skind >= 2:
                head = head + 1 if head + 1 < size else 0
            for m in range(2):   # g_k = eᵀ b_k (eqs. 15, 16; stack.network.learn)
                for r in range(ulo, uhi):
                    z[r] = 0.0
                for i in range(4):
                    for r in range(ulo, uhi):
                        z[r] += e[i, r] * b[i, m, r]
                for r in range(ulo, uhi):
                    g[m, r] = z[r]
            for h in range(hidden):      # δ_j with the old V (eqs. 18-20)
                for r in range(ulo, uhi):
                    z[r] = 0.0
                for m in range(2):
                    for r in range(ulo, uhi):
                        z[r] += g[m, r] * V[h, m, r]
                for r in range(ulo, uhi):
                    fh = f[h, r]
                    dv[h, r] = z[r] * ((1.0 - fh * fh) if bipolar else fh * (1.0 - fh))
            for h in range(n_v):         # Δv_jk = γ_k g_k f_j (eqs. 12, 14, 17)
                for m in range(2):
                    for r in range(ulo, uhi):
                        V[h, m, r] += gamma[m, r] * g[m, r] * f[h, r]
            for i in range(n_in):        # Δw_ij = λ δ_j q_i (eqs. 13, 18, 21)
                for h in range(hidden):
                    for r in range(ulo, uhi):
                        W[i, h, r] += lam[r] * dv[h, r] * xin[i, r]
            for r in range(ulo, uhi):
                ok[r] = True
                s[r] = 0.0
            for i in range(n_c):         # the linear path (stack.controllers.neural.linear_step)
                for m in range(2):
                    for r in range(ulo, uhi):
                        C[i, m, r] += c_rate[r] * gamma[m, r] * g[m, r] * xin[i, r]
                        ok[r] &= _finite(C[i, m, r])
            # the projection into the weight ball (stack.safety.project_weights)
            for i in range(n_in):
                for h in range(hidden):
                    for r in range(ulo, uhi):
                        s[r] += W[i, h, r] * W[i, h, r]
            for h in range(n_v):
                for m in range(2):
                    for r in range(ulo, uhi):
                        s[r] += V[h, m, r] * V[h, m, r]
            scaled = 0
            for r in range(ulo, uhi):
                finite = _finite(s[r])
                bad[r] = k if not (finite and ok[r]) and bad[r] < 0 else bad[r]
                big = finite and s[r] > norm_max[r] * norm_max[r]
                z[r] = norm_max[r] / math.sqrt(s[r]) if big else 1.0
                scaled += big
            if scaled:           # W, V scaled by 1 elsewhere: the same numbers
                for i in range(n_in):
                    for h in range(hidden):
                        for r in range(ulo, uhi):
                            W[i, h, r] *= z[r]
                for h in range(n_v):
                    for m in range(2):
                        for r in range(ulo, uhi):
                            V[h, m, r] *= z[r]
        for j in range(2):
            for r in range(ulo, uhi):
                # eq. (8) and the budget (limit_outputs), the dead zone (_compensate), the
                # voltage limit (clip_voltage), the ServoIO's clip (_sanitize), the D/A
                un = u_n[j, r]
                un = (budget[j, r] if un > budget[j, r] else (-budget[j, r] if un < -budget[j, r] else un)) \
                    if nn_output else 0.0
                u_n[j, r] = un
                us = u_l[j, r] + un
                u_sum[j, r] = us
                if dz_on:
                    phi = 0.5 * (1.0 + vm.tanh(us / dz_delta[r]))
                    uj = phi * (us / dz[2, j, r] + dz[0, j, r]) + (1.0 - phi) * (us / dz[3, j, r] + dz[1, j, r])
                else:
                    uj = us
                vl = volt_limit[j, r]
                uj = 0.0 if not _finite(uj) else (vl if uj > vl else (-vl if uj < -vl else uj))
                u[j, r] = uj
                lim = io_limit[j, r]
                cmd = lim if uj > lim else (-lim if uj < -lim else uj)
                command[j, r] = cmd
                q = np.rint((cmd - dac[K.DAC_MID, r]) / dac[K.DAC_LSB, r])
                q = dac[K.DAC_LO, r] if q < dac[K.DAC_LO, r] else (dac[K.DAC_HI, r] if q > dac[K.DAC_HI, r] else q)
                cq = np.int64(q)
                dac_counts[j, r] = cq
                volts[j, r] = dac[K.DAC_MID, r] + cq * dac[K.DAC_LSB, r]
        _plant(lo, hi, params, volts, x, period, substeps, v_scratch)
        for r in range(ulo, uhi):
            clock[K.CLK_TICKS, r] += 1.0
        if recording:            # record (stack.loop.record_row)
            for r in range(ulo, uhi):
                rec[k, 0, r] = t_now[r]
            for j in range(2):
                for r in range(ulo, uhi):
                    rec[k, 1 + j, r] = qd[j, r]
                    rec[k, 3 + j, r] = theta[j, r]
                    rec[k, 5 + j, r] = qd[2 + j, r]
                    rec[k, 7 + j, r] = vel[j, r]
                    rec[k, 9 + j, r] = u_l[j, r]
                    rec[k, 11 + j, r] = u_n[j, r]
                    rec[k, 13 + j, r] = u[j, r]
        for j in range(2):       # the metrics' sums (stack.batch.kernel.robot_segment)
            for r in range(ulo, uhi):
                ep = (qd[j, r] - theta[j, r]) * K.DEG
                ev = (qd[2 + j, r] - vel[j, r]) * K.DEG
                sums[K.SUM_EPOS2, j, r] += ep * ep
                sums[K.SUM_EVEL2, j, r] += ev * ev
                sums[K.SUM_UL2, j, r] += u_l[j, r] * u_l[j, r]
                sums[K.SUM_UN2, j, r] += u_n[j, r] * u_n[j, r]
                sums[K.SUM_U2, j, r] += u[j, r] * u[j, r]
                sums[K.MAX_EPOS, j, r] = abs(ep) if abs(ep) > sums[K.MAX_EPOS, j, r] else sums[K.MAX_EPOS, j, r]


@njit(parallel=True, error_model="numpy")
def run_lanes(bounds, ticks, nn_output, learning, substeps, mode, bipolar, skind, conditional, coupled, dz_on,
              head0, pos_d, vel_d, vel_cmp, acc_d, params, x, period, counts_per_rad, plant_mask, noise,
              clock, dac, dac_counts, volts, io_limit, command, counts, enc_last, enc_total, enc_wide, enc_half,
              enc_mask, rad_per_count, enc_offset, theta, est_last, est_age, vel, est, qd, ad, e, deg, gains,
              integ, saturated, u_l, in_scale, xin, W, V, f, u_n, window_s, model, kconst, linv, ring, acc, b,
              gamma, lam, g, dv, norm_max, C, c_rate, limits, budget, volt_limit, dz, dz_delta, u_sum, u, rec,
              sums, bad):
    """``lanes_segment`` for each stretch of robots ``bounds[c]`` = (lo, hi), in parallel (``prange``)."""
    for c in numba.prange(bounds.shape[0]):
        lanes_segment(bounds[c, 0], bounds[c, 1], ticks, nn_output, learning, substeps, mode, bipolar, skind,
                      conditional, coupled, dz_on, head0, pos_d, vel_d, vel_cmp, acc_d, params, x,
                      period, counts_per_rad, plant_mask, noise, clock, dac, dac_counts, volts, io_limit,
                      command, counts, enc_last, enc_total, enc_wide, enc_half, enc_mask, rad_per_count,
                      enc_offset, theta, est_last, est_age, vel, est, qd, ad, e, deg, gains, integ, saturated,
                      u_l, in_scale, xin, W, V, f, u_n, window_s, model, kconst, linv, ring, acc, b, gamma, lam,
                      g, dv, norm_max, C, c_rate, limits, budget, volt_limit, dz, dz_delta, u_sum, u, rec, sums,
                      bad)


#: the flags that select code: equal within a group of ``groups`` (one kernel call)
UNIFORM = ("ticks", "nn_output", "learning", "substeps", "mode", "bipolar", "skind", "conditional", "coupled",
           "dz_on")
#: the batch's per-robot arrays the lanes kernel reads, in its order after the flags
_ARRAYS = ("pos_d", "vel_d", "vel_cmp", "acc_d", "params", "x", "period", "counts_per_rad", "plant_mask",
           "noise", "clock", "dac", "dac_counts", "volts", "io_limit", "command", "counts", "enc_last",
           "enc_total", "enc_wide", "enc_half", "enc_mask", "rad_per_count", "enc_offset", "theta", "est_last",
           "est_age", "vel", "est", "qd", "ad", "e", "deg", "gains", "integ", "saturated", "u_l", "in_scale",
           "xin", "W", "V", "f", "u_n", "window_s", "model", "kconst", "linv", "ring", "acc", "b", "gamma",
           "lam", "g", "dv", "norm_max", "C", "c_rate", "limits", "budget", "volt_limit", "dz", "dz_delta",
           "u_sum", "u", "rec", "sums")
#: the arrays the kernel writes (given back to the batch for the robots that did not fault)
_WRITTEN = ("x", "clock", "dac_counts", "volts", "command", "counts", "enc_last", "enc_total", "theta",
            "est_last", "est_age", "vel", "est", "qd", "ad", "e", "integ", "saturated", "u_l", "xin", "W", "V",
            "f", "u_n", "linv", "ring", "acc", "b", "g", "dv", "C", "u_sum", "u", "rec", "sums")
_LANE_WIDTH = 8


def groups(args: dict[str, np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """The batch ``args`` (``stack.batch.pack.gather``) split for the lanes kernel: the robots it
    covers, in groups whose code-selecting flags and sensitivity-ring positions are equal (one
    kernel call each), and the robots it does not cover (``run_batch`` runs those).  A robot's
    path depends on its own config only, never on the robots beside it in the batch."""
    covered = ~args["chain"] & ~args["params"][:, P_DS:P_DS + 2].any(axis=1)
    keys = np.column_stack([args[name].astype(np.float64) for name in UNIFORM] + [args["ring_state"]])
    found: dict[tuple, list[int]] = {}
    for r in np.flatnonzero(covered):
        found.setdefault(tuple(keys[r]), []).append(int(r))
    return [np.array(rows, dtype=np.int64) for rows in found.values()], np.flatnonzero(~covered)


def _lanes(a: np.ndarray) -> np.ndarray:
    """The robot axis (first) moved last, in a new contiguous array: never a view of ``a`` (for one
    robot, or an axis of length 1, ``np.ascontiguousarray`` would give one), as the kernel writes it
    and a robot that faults is run again from ``a`` as it was."""
    return np.moveaxis(a, 0, -1).copy()


def run(args: dict[str, np.ndarray], rows: np.ndarray, threads: int) -> np.ndarray:
    """One segment of the robots ``rows`` of the batch ``args`` (one of ``groups``) on the lanes
    kernel, ``threads`` stretches of robots in parallel; the results go back into ``args`` for
    every robot that did not fault.  Returns the robots that faulted (their rows of ``args`` are as
    they were: the caller runs them again on the single robot's kernel)."""
    B = rows.shape[0]
    r0 = int(rows[0])
    T = int(args["ticks"][r0])
    plant_bits, enc_bits = args["plant_bits"][rows], args["enc_bits"][rows]
    derived = {"plant_mask": np.where(plant_bits < 64, (np.int64(1) << np.minimum(plant_bits, 63)) - np.int64(1),
                                      np.int64(-1)),
               "enc_wide": enc_bits >= 64,
               "enc_half": np.int64(1) << (np.minimum(enc_bits, 64) - 1)}
    derived["enc_mask"] = (derived["enc_half"] - np.int64(1)) * np.int64(2) + np.int64(1)
    whole = B == args["x"].shape[0]          # rows = every robot of the batch (in order, from groups)
    lanes = {name: _lanes(args[name] if whole else args[name][rows]) for name in _ARRAYS if name not in derived}
    lanes.update(derived)
    if lanes["noise"].shape[0] == 0:
        lanes["noise"] = np.zeros((T, 2, B))
    bad = np.full(B, -1, dtype=np.int64)
    step = -(-B // max(1, threads))
    step = -(-step // _LANE_WIDTH) * _LANE_WIDTH
    bounds = np.array([(lo, min(B, lo + step)) for lo in range(0, B, step)], dtype=np.int64)
    head0, filled0 = (int(v) for v in args["ring_state"][r0])
    flags = [args[name][r0].item() for name in UNIFORM]
    run_lanes(bounds, *flags, head0, *(lanes[name] for name in _ARRAYS), bad)
    ok = bad < 0
    done = rows[ok]
    for name in _WRITTEN:
        if whole and ok.all():
            args[name][...] = np.moveaxis(lanes[name], -1, 0)
        else:
            args[name][done] = np.moveaxis(lanes[name], -1, 0)[ok]
    if args["learning"][r0] and args["skind"][r0] >= 2:
        size = args["ring"].shape[1]
        args["ring_state"][done] = ((head0 + T) % size, min(size, filled0 + T))
    args["status"][done, K.ST_TICKS] = T
    args["status"][done, K.ST_FAULT] = 0
    return rows[~ok]
