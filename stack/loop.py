"""The control loop: one tick is read → estimate → control → compensate → limit → write → record.

``ControlLoop`` owns the core's blocks for one ServoIO: encoder decoding, velocity estimation, the
controller (``stack.controllers``, chosen by ``controller.kind``: the paper's PD u_l (eq. 9) +
network u_n (eq. 10) and its learning law (eqs. 12-27) by default), dead-zone compensation, the
safety supervisor and the recorder.  The supervisor, the budget on u_n, the compensation and the
limits are the loop's, applied to every controller.  ``run_segment`` runs a stretch of a
precomputed desired trajectory with the controller's output (u_n) and learning switched on or off,
and stops at the first fault after driving the servo to its safe state (0 V, disabled, learning
frozen).  Data flows one way through a tick; all buffers are allocated once.

Fused tick: where the loop allows it (the in-process simulated servo, the paper's nn controller,
a low-pass velocity estimate, no pacer, no tap) ``run_segment`` runs the whole segment in one
compiled call (``stack.batch``: the same kernels in the same order, so the same digits); a stop
request is then seen at the next segment.  ``fuse = False`` (``SERVOSTACK_FUSE=0``) forces the
per-call tick.

Freshness: the ServoIO base class says per joint whether this tick's counts are new
(``Feedback.fresh``) and owns the one staleness rule (a joint stale for ``stale_ticks_fault``
ticks is DRIVE_TIMEOUT).  A stale joint is predicted by the velocity estimator's model, never
differentiated: the D term, the safety checks and the learning law see the prediction.

Faults latch in the ServoIO: every fault the loop stops on (its own, the drive's, an e-stop, a
signal) stays latched there, so ``enable()`` is refused (:class:`~stack.servoio.FaultLatched`)
until :meth:`ControlLoop.reset_fault` (the CiA 402 / ros2_control fault-reset transition:
FAULT -> explicit reset -> disabled -> enable).  A stop request (a signal, an e-stop) is never
cleared by ``enable()``.
"""
from __future__ import annotations

import copy
import dataclasses
import gc
import math
import os
import time
from typing import Callable

import numpy as np

from stack.deadzone import DeadZoneCompensator
from stack.encoder import EncoderDecoder
from stack.errors import BusError
from stack.controllers import make_controller
from stack.jit import njit
from stack.pacing import DeadlinePacer
from stack.robot import robot_model_from_config
from stack.safety import SafetySupervisor, check_state, clip_voltage, limit_outputs
from stack.servoio import Fault, FaultCode, ServoIO
from stack.trajectory import delayed
from stack.velocity import make_estimator

# time-series columns: t, then per joint θd, θ, θ̇d, θ̇ (estimated), u_l, u_n, u
SIGNALS = ("theta_d", "theta", "theta_dot_d", "theta_dot", "u_l", "u_n", "u")


@njit
def tick_inputs(k: int, pos_d: np.ndarray, vel_d: np.ndarray, vel_cmp: np.ndarray, acc_d: np.ndarray,
                theta: np.ndarray, vel: np.ndarray, qd: np.ndarray, ad: np.ndarray, e: np.ndarray) -> None:
    """q_d = [θd; θ̇d], θ̈d and e = q_d − q (eq. 11), the velocity error against ``vel_cmp``
    (θ̇d itself, or θ̇d delayed by the estimator's lag: ``controller.velocity_error``)."""
    n = theta.shape[0]
    for j in range(n):
        qd[j] = pos_d[k, j]
        qd[n + j] = vel_d[k, j]
        ad[j] = acc_d[k, j]
        e[j] = qd[j] - theta[j]
        e[n + j] = vel_cmp[k, j] - vel[j]


@njit
def record_row(rec: np.ndarray, k: int, t: float, qd: np.ndarray, theta: np.ndarray, vel: np.ndarray,
               u_l: np.ndarray, u_n: np.ndarray, u: np.ndarray) -> None:
    n = theta.shape[0]
    rec[k, 0] = t
    for j in range(n):
        rec[k, 1 + j] = qd[j]
        rec[k, 1 + n + j] = theta[j]
        rec[k, 1 + 2 * n + j] = qd[n + j]
        rec[k, 1 + 3 * n + j] = vel[j]
        rec[k, 1 + 4 * n + j] = u_l[j]
        rec[k, 1 + 5 * n + j] = u_n[j]
        rec[k, 1 + 6 * n + j] = u[j]


@dataclasses.dataclass
class SegmentResult:
    """What one run of the loop did: ticks completed, wall time, the fault that stopped it."""

    ticks: int
    wall_s: float
    fault: Fault | None
    record: np.ndarray
    pacing: dict | None = None
    stale_readings: list[int] | None = None    # per joint: readings predicted, not measured


class ControlLoop:
    """Runs the core's tick on one ServoIO."""

    def __init__(self, cfg: dict, io: ServoIO) -> None:
        robot, ctl = cfg["robot"], cfg["controller"]
        self.io = io
        self.spec = io.spec
        n = self.n = self.spec.joints
        if n != robot["joints"]:
            raise ValueError(f"driver has {n} joints, robot.joints is {robot['joints']}")
        self.period_s = float(self.spec.period_s)
        self.encoder = EncoderDecoder(self.spec.counts_per_rev, self.spec.counter_bits)
        self.estimator = make_estimator(ctl["velocity"], n, self.period_s,
                                        rad_per_count=self.encoder.rad_per_count)
        # the robot's model (stack.robot), shared with the controller; model-based controllers and
        # the learning law apply controller.model_error to it (``self.nominal_model``)
        self.robot_model = robot_model_from_config(robot)
        self.controller = make_controller(cfg, n, self.period_s, self.robot_model)
        ctl_obj = self.controller
        self.pid = ctl_obj.pid
        # the paper's controller's blocks, for tools and tests (None for other kinds)
        self.network = getattr(ctl_obj, "network", None)
        self.sensitivity = getattr(ctl_obj, "sensitivity", None)
        self.model = getattr(ctl_obj, "model", None)
        self.nominal_model = ctl_obj.nominal_model
        self.lag_matched = ctl["velocity_error"] == "lag_matched"
        self.velocity_lag_s = self.estimator.lag_s
        self.deadzone = DeadZoneCompensator(ctl["deadzone"])
        volt_limit = np.minimum(np.asarray(self.spec.volt_limit, dtype=np.float64),
                                np.asarray(robot["volt_limit_V"], dtype=np.float64))
        self.safety = SafetySupervisor(cfg["safety"], robot, volt_limit)
        self.qd = np.zeros(2 * n)
        self.ad = np.zeros(n)
        self.e = np.zeros(2 * n)
        self.controller.bind(self.qd, self.ad, self.e)
        self.u_l = self.controller.u_l
        self.u_n = self.controller.u_n     # the controller writes u_n here; the budget clips it in place
        self.u_sum = np.zeros(n)
        self.u = np.zeros(n)
        self._zero = np.zeros(n)
        self.enabled = False
        self.learning_frozen = False
        self.stop_requested: Fault | None = None
        # an observer of every recorded row, ``tap(rec, k)`` (the live view's ring: stack.live);
        # called after the write, so the command has gone out before it runs
        self.tap: Callable[[np.ndarray, int], None] | None = None
        self.faults: list[Fault] = []
        self._last_time = 0.0
        self._all_fresh = np.ones(n, dtype=np.bool_)
        self._none_fresh = np.zeros(n, dtype=np.bool_)
        # run a segment in one compiled call where the loop allows it (stack.batch: the in-process
        # simulated servo, the nn controller, no pacer, no tap); False (or SERVOSTACK_FUSE=0 in the
        # environment): always the per-call tick
        self.fuse = os.environ.get("SERVOSTACK_FUSE", "1") != "0"

    def warm_up(self) -> None:
        """Call every kernel of the tick once on scratch copies, so that compiling or loading the
        compiled code (tens of ms) happens here, not inside the first paced ticks.  For real-time
        runs only: in simulated time the first tick's latency does not matter (and, measured, the
        simulated-time tick rate is a few % higher without it)."""
        n = self.n
        theta, vel = np.zeros(n), np.zeros(n)
        rows = np.zeros((1, n))
        qd, ad, e = np.zeros(2 * n), np.zeros(n), np.zeros(2 * n)
        copy.deepcopy(self.encoder).update(np.zeros(n, dtype=np.int64), self._all_fresh)
        copy.deepcopy(self.estimator).update(theta, self.period_s, self._all_fresh)
        tick_inputs(0, rows, rows, rows, rows, theta, vel, qd, ad, e)
        ctl = copy.deepcopy(self.controller)
        ctl.bind(qd, ad, e)
        ctl.command(0, theta, vel, self.period_s, False)
        ctl.command(0, theta, vel, self.period_s, True)
        ctl.adapt(0, theta, vel, self.period_s)
        u_l, u_n = ctl.u_l, ctl.u_n
        sup = self.safety
        check_state(theta, vel, e[:n], qd[n:], u_l, u_n, sup.limits, np.zeros(1, dtype=np.int64))
        u_sum, u = np.zeros(n), np.zeros(n)
        limit_outputs(u_l, u_n, True, sup.nn_budget, u_sum)
        dz = copy.deepcopy(self.deadzone)
        dz.enabled = True
        dz.apply(u_sum, u)
        clip_voltage(u, sup.volt_limit)
        record_row(np.zeros((1, 1 + len(SIGNALS) * n)), 0, 0.0, qd, theta, vel, u_l, u_n, u)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> np.ndarray:
        """Open and enable the servo, and re-sync every stateful block to the measured state."""
        self.io.open()
        return self.enable()

    def enable(self) -> np.ndarray:
        """Enable (or re-enable) and re-sync: encoder, estimator, integrators and sensitivity.

        Returns the measured angles, from which the caller plans (nothing jumps on re-enable).
        Refused (:class:`~stack.servoio.FaultLatched`) while a fault is latched in the ServoIO:
        call :meth:`reset_fault` first.  A pending stop request of a signal is kept: the servo is
        not enabled and the request is recorded as the fault.
        """
        if self.stop_requested is not None and self.stop_requested.code == FaultCode.INTERRUPTED:
            self.safe_stop(self.stop_requested)
            return self.encoder.theta
        self.io.enable()        # FaultLatched while a fault (an e-stop) is latched
        fb = self.io.read()
        if fb.fault is not None:
            self.safe_stop(fb.fault)
            return self.encoder.theta
        theta = self.encoder.reset(fb.counts)
        self.estimator.reset(theta)
        self.controller.reset()
        self._last_time = fb.time_s
        self.enabled = True
        return theta.copy()

    def safe_stop(self, fault: Fault | None) -> None:
        """0 V, servo off, learning frozen; the fault is recorded and latched in the ServoIO (until
        :meth:`reset_fault`).  Safe to call more than once."""
        if fault is not None:
            self.faults.append(fault)
            self.io.latch_fault(fault)
        self.learning_frozen = fault is not None or self.learning_frozen
        self.u[:] = 0.0
        self.u_n[:] = 0.0
        try:
            if self.enabled:
                self.io.write(self._zero)
        except Exception as exc:  # the drive may be gone: the disable below still runs
            self.faults.append(Fault(FaultCode.BUS, None, f"0 V write failed: {exc}"))
        finally:
            self.enabled = False
            self.io.disable()

    def request_stop(self, fault: Fault) -> None:
        """Ask the loop to stop at the next tick (signal handlers, e-stop).  Kept until
        :meth:`reset_fault`: ``enable()`` never clears it."""
        if self.stop_requested is None:
            self.stop_requested = fault

    def estop(self, detail: str = "e-stop") -> None:
        """Emergency stop: latched in the ServoIO at once (0 V from its next write on, enable
        refused), and the loop stops at its next tick.  Cleared only by :meth:`reset_fault`."""
        fault = Fault(FaultCode.ESTOP, None, detail)
        self.io.latch_fault(fault)
        self.request_stop(fault)

    def reset_fault(self) -> None:
        """The explicit fault reset (CiA 402 "fault reset", ros2_control's error -> inactive): clears
        the ServoIO's latched fault (and the drive's own) and a pending e-stop or fault stop; the
        servo stays disabled until :meth:`enable`.  A stop requested by a signal is not cleared:
        the process is on its way out."""
        self.io.reset_fault()
        if self.stop_requested is not None and self.stop_requested.code != FaultCode.INTERRUPTED:
            self.stop_requested = None

    def unfreeze_learning(self) -> None:
        """Allow learning again after a fault was understood and cleared (explicit, never automatic)."""
        self.learning_frozen = False

    # ------------------------------------------------------------------ the tick

    def run_segment(self, pos_d: np.ndarray, vel_d: np.ndarray, *, nn_output: bool, learning: bool,
                    pacer: DeadlinePacer | None = None, acc_d: np.ndarray | None = None) -> SegmentResult:
        """Track the desired rows ``pos_d``/``vel_d``/``acc_d`` (ticks × joints, rad, rad/s, rad/s²),
        one row a tick (``acc_d`` defaults to the difference of ``vel_d``).  ``nn_output`` switches
        the controller's u_n on (off: the configured PD alone), ``learning`` its learning."""
        ticks = pos_d.shape[0]
        acc_d, vel_cmp = self.segment_rows(vel_d, acc_d)
        n = self.n
        if not self.enabled:
            return SegmentResult(0, 0.0, Fault(FaultCode.DRIVE_INTERNAL, None, "servo not enabled"),
                                 np.zeros((0, 1 + len(SIGNALS) * n)))
        learning = learning and not self.learning_frozen
        nn_output = nn_output or learning
        if self.fuse and pacer is None and self.tap is None and self.stop_requested is None:
            from stack.batch.engine import fused_segment       # the compiled tick (in-process sim)
            seg = fused_segment(self, pos_d, vel_d, vel_cmp, acc_d, nn_output, learning)
            if seg is not None:
                return seg
        rec = np.zeros((ticks, 1 + len(SIGNALS) * n))
        read, write = self.io.read, self.io.write
        enc_update, est_update = self.encoder.update, self.estimator.update
        command, adapt = self.controller.command, self.controller.adapt
        comp = self.deadzone.apply
        sup = self.safety
        qd, ad, e, u_l, u_n, u_sum, u = self.qd, self.ad, self.e, self.u_l, self.u_n, self.u_sum, self.u
        e_pos, vd_now = e[:n], qd[n:]
        limits, where, budget, volt_limit = sup.limits, sup.where, sup.nn_budget, sup.volt_limit
        last_t = self._last_time
        tap = self.tap
        fault: Fault | None = None
        k = 0
        gc_was_enabled = gc.isenabled()
        paced_from = 0
        if pacer is not None:          # no collector pauses inside a paced segment
            gc.disable()
            pacer.start()
            paced_from = pacer.count
        wall0 = time.perf_counter()
        all_fresh, none_fresh = self._all_fresh, self._none_fresh
        stale0 = self.encoder.stale.copy()
        try:
            for k in range(ticks):
                if self.stop_requested is not None:
                    fault = self.stop_requested
                    break
                if pacer is not None:
                    pacer.wait()
                fb = read()                                                   # read
                if fb.fault is not None:
                    fault = fb.fault
                    break
                t = fb.time_s
                fresh = fb.fresh if fb.fresh is not None else all_fresh
                # the base class judged freshness (its one staleness rule); a time stamp that did
                # not advance is no new sample: every joint keeps its prediction (dt = 0)
                if t > last_t:
                    dt, est_fresh = t - last_t, fresh
                    last_t = t
                else:
                    dt, est_fresh = 0.0, none_fresh
                theta = enc_update(fb.counts, fresh)
                vel = est_update(theta, dt, est_fresh)     # estimate; stale joints: the prediction
                tick_inputs(k, pos_d, vel_d, vel_cmp, acc_d, theta, vel, qd, ad, e)
                command(k, theta, vel, dt, nn_output)                         # control: u_l, u_n
                code = check_state(theta, vel, e_pos, vd_now, u_l, u_n, limits, where)
                if code:
                    fault = Fault(sup.fault_code(code), int(sup.where[0]), "")
                    break
                if learning:
                    if not adapt(k, theta, vel, dt):                          # e.g. eqs. (12)-(27)
                        fault = Fault(FaultCode.NON_FINITE, None, "learned state (network weights) not finite")
                        break
                limit_outputs(u_l, u_n, nn_output, budget, u_sum)            # eq. (8), budget
                comp(u_sum, u)                                                # compensate
                clip_voltage(u, volt_limit)                                   # limit
                write(u)                                                      # write
                if pacer is not None:
                    pacer.done()                                              # compute time
                record_row(rec, k, t, qd, theta, vel, u_l, u_n, u)            # record
                if tap is not None:
                    tap(rec, k)
            else:
                k = ticks
        except Exception as exc:  # a driver (or anything in the tick) raised: safe stop, reported
            code = FaultCode.BUS if isinstance(exc, BusError) else FaultCode.DRIVE_INTERNAL
            fault = Fault(code, None, f"{type(exc).__name__}: {exc}")
        wall = time.perf_counter() - wall0
        if gc_was_enabled:
            gc.enable()
        self._last_time = last_t
        if fault is not None:
            fault = self._describe(fault)
            self.safe_stop(fault)
        return SegmentResult(k, wall, fault, rec[:k], pacer.report(paced_from) if pacer is not None else None,
                             [int(x) for x in self.encoder.stale - stale0])

    def segment_rows(self, vel_d: np.ndarray, acc_d: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """θ̈d (the difference of ``vel_d`` when not given) and the velocity the estimate is compared
        with (θ̇d, or θ̇d delayed by the estimator's lag: ``controller.velocity_error``)."""
        ticks = vel_d.shape[0]
        if acc_d is None:
            acc_d = (np.gradient(vel_d, self.period_s, axis=0) if ticks > 1 else np.zeros_like(vel_d))
        vel_cmp = (delayed(vel_d, acc_d, self.velocity_lag_s, self.period_s)
                   if self.lag_matched and self.velocity_lag_s > 0.0 else vel_d)
        return acc_d, vel_cmp

    def _describe(self, fault: Fault) -> Fault:
        if fault.detail:
            return fault
        j = fault.joint
        detail = ""
        if j is not None and fault.code == FaultCode.FOLLOWING_ERROR:
            detail = f"|θd − θ| = {math.degrees(abs(self.e[j])):.2f}°"
        elif j is not None and fault.code == FaultCode.POSITION_LIMIT:
            detail = f"θ = {math.degrees(self.encoder.theta[j]):.2f}°"
        elif j is not None and fault.code == FaultCode.VELOCITY_LIMIT:
            detail = f"|θ̇| = {math.degrees(abs(self.estimator.velocity[j])):.1f}°/s"
        return Fault(fault.code, j, detail)
