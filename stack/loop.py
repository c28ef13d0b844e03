"""The control loop: one tick is read → estimate → control → compensate → limit → write → record.

``ControlLoop`` owns the core's blocks for one ServoIO: encoder decoding, velocity estimation, the
PID term u_l (eq. 9), the network term u_n (eq. 10) and its learning law (eqs. 12-27), dead-zone
compensation, the safety supervisor and the recorder.  ``run_segment`` runs a stretch of a
precomputed desired trajectory with the network's output and learning switched on or off, and
stops at the first fault after driving the servo to its safe state (0 V, disabled, learning
frozen).  Data flows one way through a tick; all buffers are allocated once.
"""
from __future__ import annotations

import copy
import dataclasses
import gc
import math
import time

import numpy as np

from stack.deadzone import DeadZoneCompensator
from stack.encoder import EncoderDecoder
from stack.errors import BusError, DriveError
from stack.jit import njit
from stack.model import NominalModel
from stack.network import NeuralController
from stack.pacing import DeadlinePacer
from stack.pid import PID
from stack.robot import robot_model_from_config
from stack.safety import SafetySupervisor, check_state, clip_voltage, limit_outputs, project_weights
from stack.sensitivity import Sensitivity
from stack.servoio import Fault, FaultCode, ServoIO
from stack.velocity import make_estimator

# consecutive ticks whose feedback time stamp does not advance before it is a DRIVE_TIMEOUT fault
STALE_TICKS_FAULT = 3

# time-series columns: t, then per joint θd, θ, θ̇d, θ̇ (estimated), u_l, u_n, u
SIGNALS = ("theta_d", "theta", "theta_dot_d", "theta_dot", "u_l", "u_n", "u")


@njit
def prepare(k: int, pos_d: np.ndarray, vel_d: np.ndarray, theta: np.ndarray, vel: np.ndarray,
            error_input: bool, qd: np.ndarray, e: np.ndarray, x: np.ndarray) -> None:
    """q_d, e = q_d − q (eq. 11) and the network input: q = [θ, θ̇] (Fig. 4) or e (Fig. 3)."""
    n = theta.shape[0]
    for j in range(n):
        qd[j] = pos_d[k, j]
        qd[n + j] = vel_d[k, j]
        e[j] = qd[j] - theta[j]
        e[n + j] = qd[n + j] - vel[j]
        if error_input:
            x[j] = e[j]
            x[n + j] = e[n + j]
        else:
            x[j] = theta[j]
            x[n + j] = vel[j]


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
        self.pid = PID(ctl["pid"], ctl["gain_units"])
        self.network = NeuralController(ctl["network"], n)
        # the robot's model (stack.robot) and the learning law's nominal one (controller.model_error
        # applied): model-based controllers take ``self.nominal_model`` (a RobotModel) too
        self.robot_model = robot_model_from_config(robot)
        self.model = NominalModel(self.robot_model, ctl["model_error"], ctl["model_coupling"] == "coupled")
        self.nominal_model = self.model.model
        self.sensitivity = Sensitivity(ctl["sensitivity"], self.model, n, self.period_s)
        self.deadzone = DeadZoneCompensator(ctl["deadzone"])
        volt_limit = np.minimum(np.asarray(self.spec.volt_limit, dtype=np.float64),
                                np.asarray(robot["volt_limit_V"], dtype=np.float64))
        self.safety = SafetySupervisor(cfg["safety"], robot, volt_limit)
        self.error_input = ctl["structure"] == "fig3"
        self.qd = np.zeros(2 * n)
        self.e = np.zeros(2 * n)
        self.u_n = self.network.output     # the network writes u_n here; the budget clips it in place
        self.u_sum = np.zeros(n)
        self.u = np.zeros(n)
        self._zero = np.zeros(n)
        self.enabled = False
        self.learning_frozen = False
        self.stop_requested: Fault | None = None
        self.estop_latched = False
        self.faults: list[Fault] = []
        self._last_time = 0.0

    def warm_up(self) -> None:
        """Call every kernel of the tick once on scratch copies, so that compiling or loading the
        compiled code (tens of ms) happens here, not inside the first paced ticks.  For real-time
        runs only: in simulated time the first tick's latency does not matter (and, measured, the
        simulated-time tick rate is a few % higher without it)."""
        n = self.n
        theta, vel = np.zeros(n), np.zeros(n)
        rows = np.zeros((1, n))
        qd, e = np.zeros(2 * n), np.zeros(2 * n)
        copy.deepcopy(self.encoder).update(np.zeros(n, dtype=np.int64))
        copy.deepcopy(self.estimator).update(theta, self.period_s)
        net = copy.deepcopy(self.network)
        prepare(0, rows, rows, theta, vel, self.error_input, qd, e, net.x)
        u_l = copy.deepcopy(self.pid).update(e[:n], e[n:], qd[n:], self.period_s)
        net.forward()
        net.learn(e, copy.deepcopy(self.sensitivity).update(theta, self.period_s))
        sup = self.safety
        check_state(theta, vel, e[:n], qd[n:], u_l, np.zeros(n), sup.limits, np.zeros(1, dtype=np.int64))
        project_weights(net.W, net.V, sup.weight_norm_max)
        u_n, u_sum, u = np.zeros(n), np.zeros(n), np.zeros(n)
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
        Refused (DriveError) while an e-stop is latched: call :meth:`clear_estop` first.
        """
        if self.estop_latched:
            raise DriveError("e-stop is latched: clear it (clear_estop) before enabling")
        self.io.enable()
        fb = self.io.read()
        if fb.fault is not None:
            self.safe_stop(fb.fault)
            return self.encoder.theta
        theta = self.encoder.reset(fb.counts)
        self.estimator.reset(theta)
        self.pid.reset()
        self.sensitivity.reset()
        self._last_time = fb.time_s
        self.enabled = True
        self.stop_requested = None
        return theta.copy()

    def safe_stop(self, fault: Fault | None) -> None:
        """0 V, servo off, learning frozen; the fault is recorded.  Safe to call more than once."""
        if fault is not None:
            self.faults.append(fault)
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
        """Ask the loop to stop at the next tick (signal handlers, e-stop)."""
        self.stop_requested = fault

    def estop(self) -> None:
        """Emergency stop: the next tick faults to the safe state, and enabling is refused until
        :meth:`clear_estop` is called."""
        self.estop_latched = True
        self.request_stop(Fault(FaultCode.ESTOP, None, "e-stop"))

    def clear_estop(self) -> None:
        self.estop_latched = False
        if self.stop_requested is not None and self.stop_requested.code == FaultCode.ESTOP:
            self.stop_requested = None

    def unfreeze_learning(self) -> None:
        """Allow learning again after a fault was understood and cleared (explicit, never automatic)."""
        self.learning_frozen = False

    # ------------------------------------------------------------------ the tick

    def run_segment(self, pos_d: np.ndarray, vel_d: np.ndarray, *, nn_output: bool, learning: bool,
                    pacer: DeadlinePacer | None = None) -> SegmentResult:
        """Track the desired rows ``pos_d``/``vel_d`` (ticks × joints, rad, rad/s), one row a tick."""
        ticks = pos_d.shape[0]
        n = self.n
        rec = np.zeros((ticks, 1 + len(SIGNALS) * n))
        if not self.enabled:
            return SegmentResult(0, 0.0, Fault(FaultCode.DRIVE_INTERNAL, None, "servo not enabled"), rec[:0])
        learning = learning and not self.learning_frozen
        nn_output = nn_output or learning
        read, write = self.io.read, self.io.write
        enc_update, est_update = self.encoder.update, self.estimator.update
        pid_update = self.pid.update
        net = self.network
        fwd, learn = net.forward, net.learn
        sens_update = self.sensitivity.update
        comp = self.deadzone.apply
        sup = self.safety
        qd, e, x, u_n, u_sum, u = self.qd, self.e, net.x, self.u_n, self.u_sum, self.u
        e_pos, e_vel, vd_now = e[:n], e[n:], qd[n:]
        W, V, wmax = net.W, net.V, sup.weight_norm_max
        limits, where, budget, volt_limit = sup.limits, sup.where, sup.nn_budget, sup.volt_limit
        period, error_input = self.period_s, self.error_input
        last_t = self._last_time
        fault: Fault | None = None
        k = 0
        gc_was_enabled = gc.isenabled()
        paced_from = 0
        if pacer is not None:          # no collector pauses inside a paced segment
            gc.disable()
            pacer.start()
            paced_from = pacer.count
        wall0 = time.perf_counter()
        stale = 0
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
                if t > last_t:
                    dt = t - last_t
                    stale = 0
                else:                     # feedback did not advance: stale, tolerated for a tick or two
                    dt = period
                    stale += 1
                    if stale >= STALE_TICKS_FAULT:
                        fault = Fault(FaultCode.DRIVE_TIMEOUT, None,
                                      f"feedback time stamp stuck for {stale} ticks")
                        break
                last_t = t
                theta = enc_update(fb.counts)
                vel = est_update(theta, dt)                                   # estimate
                prepare(k, pos_d, vel_d, theta, vel, error_input, qd, e, x)
                u_l = pid_update(e_pos, e_vel, vd_now, dt)                    # control: eq. (9)
                if nn_output:
                    fwd()                                                     # eq. (10): into u_n
                code = check_state(theta, vel, e_pos, vd_now, u_l, u_n, limits, where)
                if code:
                    fault = Fault(sup.fault_code(code), int(sup.where[0]), "")
                    break
                if learning:
                    learn(e, sens_update(theta, dt))                          # eqs. (12)-(27)
                    if not project_weights(W, V, wmax):
                        fault = Fault(FaultCode.NON_FINITE, None, "network weights not finite")
                        break
                limit_outputs(u_l, u_n, nn_output, budget, u_sum)            # eq. (8), budget
                comp(u_sum, u)                                                # compensate
                clip_voltage(u, volt_limit)                                   # limit
                write(u)                                                      # write
                record_row(rec, k, t, qd, theta, vel, u_l, u_n, u)            # record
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
        return SegmentResult(k, wall, fault, rec[:k], pacer.report(paced_from) if pacer is not None else None)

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
