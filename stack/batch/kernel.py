"""The compiled segment kernel: one robot's ticks in one call, and B robots side by side.

``robot_segment`` runs one stretch of ticks of the in-process simulated servo and the core's tick
(``stack.loop``): read (the simulated encoder, ``drivers.sim.plant.encoder_counts``) → decode
(``stack.encoder``) → estimate (``stack.velocity``'s low-pass difference) → desired row and errors
(eq. 11) → control (PD of eq. 9 and u_n of eq. 10, ``stack.controllers.neural``) → safety checks
(``stack.safety``) → learn (eqs. 12-27 and the weight projection) → budget, eq. (8) → dead-zone
compensation → voltage limit → write (the ServoIO base's clip, the D/A, the RK4 plant of eqs. 1-3)
→ record, with the plant and the nominal model of either the AdeptOne closed form
(``step_plant``, ``stack.robot.adeptone``) or a compiled serial chain (``chain``: ``step_chain``,
``stack.robot.chain``: URDF robots of any n).  It calls the very kernels the per-call path calls,
in the same order on the same numbers, so its results are the per-call path's to the last digit.

``run_batch`` runs ``robot_segment`` for every active robot of a struct-of-arrays batch (leading
axis = robot), in parallel over robots (``prange``: numba's threads, ``numba.set_num_threads``).
A robot that faults stops at that tick (``status``: ticks done, fault number, joint); the others
go on.  The fused single-robot tick calls ``robot_segment`` itself (``stack.batch.engine``).

The compiled code is cached on disk in a folder keyed on all of servostack's sources (``stack.jit``),
so a change in any kernel it calls compiles it afresh.

Fault numbers: 1-4 are ``stack.safety.check_state``'s, 5 is a learned state that is no longer
finite (``stack.safety.project_weights``), 6 a non-finite command at the ServoIO's write.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from drivers.dac import quantize_to_volts
from drivers.sim.plant import encoder_counts, step_chain, step_plant
from stack.controllers.neural import nn_adapt, nn_command, nn_learn_step
from stack.deadzone import _compensate
from stack.encoder import _decode
from stack.jit import njit
from stack.loop import record_row, tick_inputs
from stack.pid import pid_step
from stack.robot.chain import inverse_inertia as chain_inverse_inertia
from stack.safety import check_state, clip_voltage, limit_outputs
from stack.servoio import _sanitize
from stack.velocity import _lowpass_step

LEARNED_NOT_FINITE = 5
COMMAND_NOT_FINITE = 6

# est[:, i]: the low-pass difference's time constant, the dt its alpha was computed for, alpha
EST_TAU, EST_DT, EST_ALPHA = 0, 1, 2
# dac[:, i]: the converter's mid voltage, step, lowest and highest count
DAC_MID, DAC_LSB, DAC_LO, DAC_HI = 0, 1, 2, 3
# clock[:, i]: the plant's tick count (simulated time = ticks * period), the last feedback time
CLK_TICKS, CLK_LAST = 0, 1
# status[:, i]: ticks completed, fault number (0: none), joint
ST_TICKS, ST_FAULT, ST_JOINT = 0, 1, 2
# sums[:, i, j]: per-trial sums for the metrics kept in the kernel (independent of the record)
SUM_EPOS2, SUM_EVEL2, SUM_UL2, SUM_UN2, SUM_U2, MAX_EPOS = range(6)
N_SUMS = 6
DEG = 180.0 / math.pi


@njit
def robot_segment(ticks: int, nn_output: bool, learning: bool,
                  pos_d: np.ndarray, vel_d: np.ndarray, vel_cmp: np.ndarray, acc_d: np.ndarray,
                  params: np.ndarray, x: np.ndarray, work: np.ndarray, period: float, substeps: int,
                  chain: bool, c_rot: np.ndarray, c_pos: np.ndarray, c_axis: np.ndarray, c_prismatic: np.ndarray,
                  c_mass: np.ndarray, c_hvec: np.ndarray, c_ibar: np.ndarray, c_armature: np.ndarray,
                  c_gravity: np.ndarray, c_pa: np.ndarray, c_work: np.ndarray, c_E: np.ndarray, c_r: np.ndarray,
                  c_v: np.ndarray, c_a: np.ndarray, c_f: np.ndarray, c_cm: np.ndarray, c_ch: np.ndarray,
                  c_cI: np.ndarray, c_F: np.ndarray, c_M: np.ndarray, c_L: np.ndarray, c_h: np.ndarray,
                  counts_per_rad: np.ndarray, plant_bits: int, noise: np.ndarray, zero: np.ndarray,
                  clock: np.ndarray, dac: np.ndarray, dac_counts: np.ndarray, volts: np.ndarray,
                  io_limit: np.ndarray, command: np.ndarray,
                  counts: np.ndarray, enc_last: np.ndarray, enc_total: np.ndarray, enc_bits: int,
                  rad_per_count: np.ndarray, enc_offset: np.ndarray, theta: np.ndarray,
                  fresh: np.ndarray, none_fresh: np.ndarray, stale: np.ndarray,
                  est_last: np.ndarray, est_age: np.ndarray, vel: np.ndarray, est: np.ndarray,
                  qd: np.ndarray, ad: np.ndarray, e: np.ndarray,
                  deg: float, gains: np.ndarray, conditional: bool, integ: np.ndarray,
                  saturated: np.ndarray, u_l: np.ndarray,
                  mode: int, in_scale: np.ndarray, xin: np.ndarray, W: np.ndarray, V: np.ndarray,
                  bipolar: bool, f: np.ndarray, u_n: np.ndarray,
                  skind: int, window_s: float, model: np.ndarray, kconst: np.ndarray, coupled: bool,
                  linv: np.ndarray, m_rot: np.ndarray, m_pos: np.ndarray, m_axis: np.ndarray,
                  m_prismatic: np.ndarray, m_mass: np.ndarray, m_hvec: np.ndarray, m_ibar: np.ndarray,
                  m_armature: np.ndarray, m_col: np.ndarray, ring: np.ndarray, ring_state: np.ndarray,
                  acc: np.ndarray,
                  b: np.ndarray, gamma: np.ndarray, lam: float, g: np.ndarray, dv: np.ndarray,
                  norm_max: float, C: np.ndarray, c_rate: float,
                  limits: np.ndarray, where: np.ndarray, budget: np.ndarray, volt_limit: np.ndarray,
                  dz_on: bool, dz: np.ndarray, dz_delta: float, u_sum: np.ndarray, u: np.ndarray,
                  rec: np.ndarray, sums: np.ndarray, status: np.ndarray) -> None:
    """Up to ``ticks`` ticks of one robot (see the module docstring); state arrays in place."""
    n = theta.shape[0]
    e_pos, vd_now = e[:n], qd[n:]
    recording = rec.shape[0] > 0
    noisy = noise.shape[0] > 0
    last_t = clock[CLK_LAST]
    status[ST_FAULT] = 0
    done = 0
    for k in range(ticks):
        # read: SimServoIO._read (time = ticks * period; counts, with this read's noise)
        t = clock[CLK_TICKS] * period
        encoder_counts(x, counts_per_rad, plant_bits, noise[k] if noisy else zero, counts)
        if t > last_t:
            dt = t - last_t
            est_fresh = fresh
            last_t = t
        else:
            dt = 0.0
            est_fresh = none_fresh
        _decode(counts, enc_last, enc_total, enc_bits, rad_per_count, enc_offset, theta, fresh, stale)
        # estimate: LowPassDifference.update (alpha recomputed when dt changes)
        if dt != est[EST_DT]:
            est[EST_DT] = dt
            tau = est[EST_TAU]
            est[EST_ALPHA] = 1.0 if tau == 0.0 or dt <= 0.0 else 1.0 - math.exp(-dt / tau)
        _lowpass_step(theta, est_last, est_age, vel, dt, est[EST_ALPHA], est_fresh)
        tick_inputs(k, pos_d, vel_d, vel_cmp, acc_d, theta, vel, qd, ad, e)
        # control: eqs. (9), (10)
        if nn_output:
            nn_command(mode, e, qd, ad, theta, vel, dt, deg, gains, conditional, integ, saturated, u_l,
                       in_scale, xin, W, V, bipolar, f, u_n, C)
        else:
            pid_step(e[:n], e[n:], vd_now, dt, deg, gains, conditional, integ, saturated, u_l)
        code = check_state(theta, vel, e_pos, vd_now, u_l, u_n, limits, where)
        if code:
            status[ST_FAULT] = code
            status[ST_JOINT] = where[0]
            break
        if learning:                                                      # eqs. (12)-(27)
            if chain:       # L̄⁻¹(θ) of the nominal serial chain (its parameters, the plant's scratch)
                chain_inverse_inertia(m_rot, m_pos, m_axis, m_prismatic, m_mass, m_hvec, m_ibar, m_armature,
                                      theta, kconst, coupled, c_E, c_r, c_cm, c_ch, c_cI, c_F, c_M, c_L,
                                      m_col, linv)
                ok = nn_learn_step(skind, dt, window_s, linv, ring, ring_state, acc, b, e, xin, f, W, V,
                                   gamma, lam, bipolar, g, dv, norm_max, C, c_rate)
            else:
                ok = nn_adapt(skind, dt, window_s, theta, model, kconst, coupled, linv, ring, ring_state,
                              acc, b, e, xin, f, W, V, gamma, lam, bipolar, g, dv, norm_max, C, c_rate)
            if not ok:
                status[ST_FAULT] = LEARNED_NOT_FINITE
                status[ST_JOINT] = -1
                break
        limit_outputs(u_l, u_n, nn_output, budget, u_sum)                 # eq. (8), budget
        if dz_on:                                                         # compensate
            _compensate(u_sum, dz[0], dz[1], dz[2], dz[3], dz_delta, u)
        else:
            for j in range(n):
                u[j] = u_sum[j]
        clip_voltage(u, volt_limit)                                       # limit
        # write: ServoIO.write's clip, then SimServoIO._write (D/A, one plant period)
        if not _sanitize(u, io_limit, command):
            status[ST_FAULT] = COMMAND_NOT_FINITE
            status[ST_JOINT] = -1
            break
        quantize_to_volts(command, dac[DAC_MID], dac[DAC_LSB], np.int64(dac[DAC_LO]), np.int64(dac[DAC_HI]),
                          dac_counts, volts)
        if chain:
            step_chain(c_rot, c_pos, c_axis, c_prismatic, c_mass, c_hvec, c_ibar, c_armature, c_gravity, c_pa,
                       volts, x, period, substeps, c_work, c_E, c_r, c_v, c_a, c_f, c_cm, c_ch, c_cI, c_F,
                       c_M, c_L, c_h)
        else:
            step_plant(params, volts, x, period, substeps, work)
        clock[CLK_TICKS] += 1.0
        if recording:
            record_row(rec, k, t, qd, theta, vel, u_l, u_n, u)            # record
        for j in range(n):
            ep = (qd[j] - theta[j]) * DEG
            ev = (qd[n + j] - vel[j]) * DEG
            sums[SUM_EPOS2, j] += ep * ep
            sums[SUM_EVEL2, j] += ev * ev
            sums[SUM_UL2, j] += u_l[j] * u_l[j]
            sums[SUM_UN2, j] += u_n[j] * u_n[j]
            sums[SUM_U2, j] += u[j] * u[j]
            if abs(ep) > sums[MAX_EPOS, j]:
                sums[MAX_EPOS, j] = abs(ep)
        done = k + 1
    clock[CLK_LAST] = last_t
    status[ST_TICKS] = done


@njit(parallel=True)
def run_batch(active, ticks, nn_output, learning, pos_d, vel_d, vel_cmp, acc_d, params, x, work, period,
              substeps, chain, c_rot, c_pos, c_axis, c_prismatic, c_mass, c_hvec, c_ibar, c_armature, c_gravity,
              c_pa, c_work, c_E, c_r, c_v, c_a, c_f, c_cm, c_ch, c_cI, c_F, c_M, c_L, c_h, counts_per_rad,
              plant_bits, noise, zero, clock, dac, dac_counts, volts, io_limit,
              command, counts, enc_last, enc_total, enc_bits, rad_per_count, enc_offset, theta, fresh,
              none_fresh, stale, est_last, est_age, vel, est, qd, ad, e, deg, gains, conditional, integ,
              saturated, u_l, mode, in_scale, xin, W, V, bipolar, f, u_n, skind, window_s, model, kconst,
              coupled, linv, m_rot, m_pos, m_axis, m_prismatic, m_mass, m_hvec, m_ibar, m_armature, m_col,
              ring, ring_state, acc, b, gamma, lam, g, dv, norm_max, C, c_rate, limits, where,
              budget, volt_limit, dz_on, dz, dz_delta, u_sum, u, rec, sums, status):
    """``robot_segment`` for every active robot r of the batch (its rows of every array), in
    parallel over robots (``prange``)."""
    for r in numba.prange(active.shape[0]):
        if not active[r]:
            status[r, ST_TICKS] = 0
            continue
        robot_segment(ticks[r], nn_output[r], learning[r], pos_d[r], vel_d[r], vel_cmp[r], acc_d[r],
                      params[r], x[r], work[r], period[r], substeps[r], chain[r], c_rot[r], c_pos[r],
                      c_axis[r], c_prismatic[r], c_mass[r], c_hvec[r], c_ibar[r], c_armature[r], c_gravity[r],
                      c_pa[r], c_work[r], c_E[r], c_r[r], c_v[r], c_a[r], c_f[r], c_cm[r], c_ch[r], c_cI[r],
                      c_F[r], c_M[r], c_L[r], c_h[r], counts_per_rad[r], plant_bits[r],
                      noise[r], zero, clock[r], dac[r], dac_counts[r], volts[r], io_limit[r], command[r],
                      counts[r], enc_last[r], enc_total[r], enc_bits[r], rad_per_count[r], enc_offset[r],
                      theta[r], fresh, none_fresh, stale[r], est_last[r], est_age[r], vel[r], est[r],
                      qd[r], ad[r], e[r], deg[r], gains[r], conditional[r], integ[r], saturated[r], u_l[r],
                      mode[r], in_scale[r], xin[r], W[r], V[r], bipolar[r], f[r], u_n[r],
                      skind[r], window_s[r], model[r], kconst[r], coupled[r], linv[r], m_rot[r], m_pos[r],
                      m_axis[r], m_prismatic[r], m_mass[r], m_hvec[r], m_ibar[r], m_armature[r], m_col[r],
                      ring[r], ring_state[r],
                      acc[r], b[r], gamma[r], lam[r], g[r], dv[r], norm_max[r], C[r], c_rate[r],
                      limits[r], where[r], budget[r], volt_limit[r], dz_on[r], dz[r], dz_delta[r],
                      u_sum[r], u[r], rec[r], sums[r], status[r])
