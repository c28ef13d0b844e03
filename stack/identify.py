"""Identification of the amplifier dead band and the joint friction on any ServoIO.

Only the ServoIO contract is used (open, enable, read, write, disable), so the same code runs on
the simulated servo, over CAN, or on a real drive.  Three experiments per joint, each at several
positions and repeated (the other joint is held by a PD loop, moves between tests are PD moves
written here):

1. **Break-away ramps** (``identify_deadzone``): from rest, a slow open-loop voltage ramp at
   ``ramp_V_per_s`` in each direction until the joint moves.  What is seen is the *total*
   break-away voltage at the amplifier input, dead-band edge + (Coulomb + stiction)/slope.  The
   joint counts as moving when, in the same direction as the ramp, it has moved at least
   ``MOTION_COUNTS`` counts from where it started AND its velocity (slope of a least-squares line
   over the last ``MOTION_WINDOW_S``) exceeds ``MOTION_RAD_S`` (or ``MOTION_QUANTUM_FACTOR`` counts
   per window on a coarse encoder, where one count stepping reads as speed): 0.02 rad/s (1.1 °/s) is about ten
   times the creep speed a smoothed friction model (or a real drive's micro-slip) allows under the
   break-away force, and 2 counts excludes a single quantization step.  The detection comes late by
   about sqrt(2·MOTION_RAD_S·r·L̄) volts (L̄ = inertia/torque constant, r the ramp rate), which is
   why the ramp rate is reported beside the result.
2. **Moving band test** (``identify_deadzone``): the dead band itself, separated from friction.
   With the joint moving at a steady speed, a test voltage u_t is held for ``BAND_WINDOW_S`` (shorter
   for a light joint, ``band_window``, so that it neither stops nor reverses inside it) and the
   acceleration measured (quadratic fit).  Friction depends on the sign of the velocity, the
   amplifier's dead band on the sign of the voltage, so while moving the acceleration is
   a(u_t) = c_s + s_r·max(u_t − b_r, 0) + s_l·min(u_t − b_l, 0): flat inside the band, linear
   outside it.  A hinge fit over test voltages in both directions of motion gives b_r and b_l:
   exactly what the inverse dead-zone compensator (``stack.deadzone``) needs.
3. **Steady-velocity tests** (``identify_friction``): PD tracking of constant-velocity ramps in
   both directions; the mean command over the steady part is fitted (least squares) by
   u = u_0 + d_c sign(ω) + f_v ω.  With the band from (2), the Coulomb part is c_right − b_r.

   The command's mean inertial share over the steady part, (M Δθ̇)_j / (K r Δt), is taken off
   first (``_inertial_volts``): what is left of the PD's transient.

**Gravity** (``carries_gravity``): on an arm whose joints carry their weight the robot model's
g(θ)/(K r) is fed forward in every PD move and hold, each ramp starts from the voltage that held the
joint at rest (its weight carried, the joint stuck in its friction), the band test spans ±w around
0 V (w the larger distance of a break-away from the weight's voltage, ``_band_span``) at a speed
the weight cannot stop inside the test (``band_speed``), the friction fit takes the feed-forward
off the command, and the direction check compares the motion with the net voltage u − g(θ)/(K r)
beyond ``GRAVITY_BAND_ALLOWANCE_V`` (a PD hold passes its feed-forward through the dead band).

``write_fragment`` writes a YAML fragment a config can ``extends:`` (``controller.deadzone``).

**Supervision.**  Every tick of every experiment is checked (``_Bench.tick``) before the next
command is computed, and the first violation raises :class:`~stack.errors.FaultStop` after the
safe stop (0 V, servo disabled, the fault latched in the ServoIO; the CLI exits 1):

* the soft position limits and the velocity limit of the ``safety`` section (as in a run);
* the following error of every joint under PD (moves, holds, band and friction tests), with the
  run's speed-dependent bound (``safety.following_error``);
* a direction check: a joint that speeds up *against* its voltage (|θ̇| above
  ``DIRECTION_RAD_S`` and rising, θ̇·u < 0, |u| above ``DIRECTION_MIN_V``) for ``DIRECTION_S`` is
  a motor (or encoder) wired backwards: a correct motor only moves against its voltage while it
  is braked by it.  Both the joint's velocity and its own motion (M θ̇)_j / M_jj must do so: the
  velocity alone is also dragged by the other joints' accelerations (a weakly held joint beside a
  tested one looked reversed), the momentum over the joint's own inertia only by its own torque.  At the first motion of an open-loop ramp the sign of the motion must be the
  ramp's.  Either way the message says the sign looks wrong;
* a time limit on the whole experiment (``TIME_LIMIT_S`` of servo time).
"""
from __future__ import annotations

import datetime
import math
from pathlib import Path
from typing import Callable

import numpy as np

from stack.errors import ConfigError, FaultStop
from stack.loop import ControlLoop
from stack.safety import FE_MIN, FE_PER_SPEED, POS_HI, POS_LO, VEL_MAX
from stack.servoio import Fault, FaultCode, ServoIO
from stack.velocity import LeastSquaresFit

MOTION_COUNTS = 2            # break-away: at least this many counts moved ...
MOTION_RAD_S = 0.02          # ... and this speed (rad/s) in the ramp's direction
MOTION_WINDOW_S = 0.02       # least-squares velocity window for the detection
MOTION_QUANTUM_FACTOR = 2.0  # the speed threshold is at least this many counts per window
REST_S = 0.2                 # rest before each break-away ramp (tested joint at 0 V) ...
REST_LOADED_S = 0.5          # ... or, under gravity, held by PD + feed-forward until it settles
BAND_SPEED_RAD_S = 0.8       # joint speed during the band test
BAND_RAMP_S = 0.1            # ramp-up of the band test's speed ...
BAND_SETTLE_S = 0.15         # steady PD tracking before each test voltage
BAND_SKIP_S = 0.01           # skip after switching to the test voltage (electrical lag)
BAND_WINDOW_S = 0.06         # test voltage held this long (at most; see ``band_window``)
BAND_MIN_WINDOW_S = 0.015    # ... and at least this long
BAND_SPEED_CHANGE = 0.5      # the largest test voltage may change the speed by this fraction of it
BAND_SPEED_MAX_FRACTION = 0.6   # under gravity a band test may go up to this share of the velocity limit
BAND_LIMIT_MARGIN_DEG = 5.0  # ... and its travel ends at least this far inside the soft limit
BAND_RESOLUTION_WARN_V = 0.05   # warn when one band-test point resolves the voltage no better than this
BAND_POINTS = 8              # test voltages per direction of motion
MAX_RAMP_V = 5.0             # a ramp that reaches this without motion is reported as a failure
DIRECTION_RAD_S = 0.05       # direction check: speeding up against the voltage above this speed ...
DIRECTION_MIN_V = 0.3        # ... with at least this voltage ...
DIRECTION_S = 0.05           # ... for this long is a motor (or encoder) wired backwards
GRAVITY_BAND_ALLOWANCE_V = 1.0   # gravity-loaded arm: the dead band may eat this much of the net voltage
GRAVITY_PROBE_V = 1e-3       # a joint needing more than this of gravity at a probe pose is loaded
TIME_LIMIT_S = 3600.0        # servo time one identification may take at most

Progress = Callable[[str], None] | None


class _Bench:
    """One ServoIO driven tick by tick: decoded angles, a velocity estimate, PD moves and holds."""

    def __init__(self, cfg: dict, io: ServoIO) -> None:
        self.io = io
        # the control loop's own blocks for this robot and driver: decoder, the configured estimator
        # (for the PD moves), the PD gains and the voltage limit
        loop = ControlLoop(cfg, io)
        self.n = loop.n
        self.period = loop.period_s
        self.decoder = loop.encoder
        self.rad_per_count = loop.encoder.rad_per_count
        self.pd_estimator = loop.estimator
        self.kp = loop.pid.kp * loop.pid.scale       # V/rad
        self.kv = loop.pid.kv * loop.pid.scale       # V/(rad/s)
        self.limit = loop.safety.volt_limit
        # break-away detection uses a slower least-squares fit
        self.estimator = LeastSquaresFit(self.n, self.period, max(2, round(MOTION_WINDOW_S / self.period)))
        # ... and a speed threshold above what one count stepping inside its window reads as: on a
        # coarse encoder (2^14 counts/rev) a joint creeping under gravity by a count looked like motion
        self.motion_rad_s = np.maximum(MOTION_RAD_S, MOTION_QUANTUM_FACTOR * self.rad_per_count / MOTION_WINDOW_S)
        self.model = loop.robot_model                  # M(θ) for the coupling of the held joints
        # gravity feed-forward g(θ)/(K r) (the robot model's, eq. (1)) on every PD move and hold
        self.loaded = carries_gravity(self.model)
        self.gravity_v = np.zeros(self.n)
        self._zero = np.zeros(self.n)
        self.k = self.model.actuators.joint_torque_per_volt     # K r per joint, N·m/V
        # the direction check's voltage threshold: under gravity the net voltage u − g/(K r) passes
        # through the dead band being identified, which may eat up to GRAVITY_BAND_ALLOWANCE_V of it
        self.direction_min_v = DIRECTION_MIN_V + (GRAVITY_BAND_ALLOWANCE_V if self.loaded else 0.0)
        self.theta = np.zeros(self.n)
        self.velocity = self.estimator.velocity        # detection estimate (slow, smooth), in place
        self.pd_velocity = self.pd_estimator.velocity  # PD estimate (the configured estimator), in place
        self.time = 0.0
        self.u = np.zeros(self.n)
        self.hold = np.zeros(self.n)       # PD targets of the joints not under test
        # supervision: the run's limits, the PD references of this tick, the direction check
        self.limits = loop.safety.limits
        self.ref = np.zeros(self.n)
        self.ref_vel = np.zeros(self.n)
        self.tracking = np.zeros(self.n, dtype=bool)
        self.against = np.zeros(self.n, dtype=np.int64)
        self._last_speed = np.zeros(self.n)
        self._own = np.zeros(self.n)                   # (M θ̇)_j / M_jj per joint
        self._last_own = np.zeros(self.n)
        self._mass = np.zeros((self.n, self.n))
        self._direction_ticks = max(1, round(DIRECTION_S / self.period))
        self.time_limit_s = TIME_LIMIT_S
        self.elapsed_s = 0.0

    def start(self) -> None:
        self.io.open()
        self.io.enable()
        fb = self.io.read()
        self._check(fb)
        self.theta[:] = self.decoder.reset(fb.counts)
        self._update_gravity()
        self.estimator.reset(self.theta)
        self.pd_estimator.reset(self.theta)
        self.time = fb.time_s
        self.hold[:] = self.theta

    def _update_gravity(self) -> None:
        if self.loaded:
            self.model.bias(self.theta, self._zero, self.gravity_v)
            self.gravity_v /= self.k

    def stop(self) -> None:
        try:
            self.u[:] = 0.0
            self.io.write(self.u)
        finally:
            self.io.disable()

    def _check(self, fb: object) -> None:
        fault = getattr(fb, "fault", None)
        if fault is not None:
            raise FaultStop(fault)

    def _trip(self, code: FaultCode, joint: int | None, detail: str) -> None:
        """Safe stop now (0 V, disabled, latched in the ServoIO), then raise FaultStop."""
        fault = Fault(code, joint, detail)
        self.io.latch_fault(fault)
        self.stop()
        raise FaultStop(fault)

    def supervise(self) -> None:
        """The checks of the module docstring, on this tick's angles, velocities and command."""
        lim = self.limits
        # the direction check asks both the joint's velocity and its own motion, (M θ̇)_j / M_jj (its
        # momentum of eq. (1) over its own inertia, which only its own torque changes), to speed up
        # against its voltage: the velocity alone is also dragged along by the other joints'
        # accelerations (a held joint beside a tested one, a tested one beside a runaway held one)
        m = self.model.mass_matrix(self.theta, self._mass)
        np.matmul(m, self.velocity, out=self._own)
        self._own /= np.diagonal(m)
        for j in range(self.n):
            th, w = self.theta[j], self.pd_velocity[j]
            if not (lim[POS_LO, j] <= th <= lim[POS_HI, j]):
                self._trip(FaultCode.POSITION_LIMIT, j, f"θ = {math.degrees(th):.2f}° (identify)")
            if abs(w) > lim[VEL_MAX, j]:
                self._trip(FaultCode.VELOCITY_LIMIT, j, f"|θ̇| = {math.degrees(abs(w)):.1f}°/s (identify)")
            if self.tracking[j]:
                err = self.ref[j] - th
                if abs(err) > lim[FE_MIN, j] + lim[FE_PER_SPEED, j] * abs(self.ref_vel[j]):
                    self._trip(FaultCode.FOLLOWING_ERROR, j, f"|θd − θ| = {math.degrees(abs(err)):.2f}° (identify)")
            # the net voltage: what is left of the command beyond holding the joint's weight
            speed, own, u = self.velocity[j], self._own[j], self.u[j] - self.gravity_v[j]
            if (abs(u) > self.direction_min_v and self._speeding_against(speed, self._last_speed[j], u)
                    and self._speeding_against(own, self._last_own[j], u)):
                self.against[j] += 1
                if self.against[j] >= self._direction_ticks:
                    self.wrong_sign(j, f"it sped up to {speed:+.2f} rad/s against {u:+.2f} V "
                                       f"for {self.against[j] * self.period * 1e3:.0f} ms")
            else:
                self.against[j] = 0
            self._last_speed[j] = abs(speed)
            self._last_own[j] = abs(own)
        self.tracking[:] = False
        if self.elapsed_s > self.time_limit_s:
            self._trip(FaultCode.DRIVE_INTERNAL, None,
                       f"identify exceeded its time limit of {self.time_limit_s:g} s of servo time")

    @staticmethod
    def _speeding_against(speed: float, last_speed: float, u: float) -> bool:
        return abs(speed) > DIRECTION_RAD_S and abs(speed) > last_speed and speed * u < 0.0

    def wrong_sign(self, joint: int, how: str) -> None:
        self._trip(FaultCode.ENCODER, joint,
                   f"the sign looks wrong: joint {joint + 1} moves against its voltage ({how}); "
                   "is the motor (or the encoder) wired backwards?")

    def tick(self) -> None:
        """Write ``self.u`` (clipped to the limits), then read the next sample."""
        np.clip(self.u, -self.limit, self.limit, out=self.u)
        self.io.write(self.u)
        fb = self.io.read()
        self._check(fb)
        dt = fb.time_s - self.time
        self.time = fb.time_s
        self.theta[:] = self.decoder.update(fb.counts)
        self._update_gravity()
        dt = dt if dt > 0 else self.period
        self.elapsed_s += dt
        self.estimator.update(self.theta, dt)          # updates self.velocity in place
        self.pd_estimator.update(self.theta, dt)       # updates self.pd_velocity in place
        self.supervise()

    def coupling(self, joint: int) -> np.ndarray:
        """M_jk / M_jj (k = 0..n-1; 1 at k = j) of the robot model at the present angles."""
        m = self.model.mass_matrix(self.theta)
        return m[joint] / m[joint, joint]

    def pd(self, j: int, target: float, target_vel: float) -> float:
        self.ref[j], self.ref_vel[j], self.tracking[j] = target, target_vel, True    # supervised
        return (self.kp[j] * (target - self.theta[j]) + self.kv[j] * (target_vel - self.pd_velocity[j])
                + self.gravity_v[j])

    def hold_others(self, joint: int) -> None:
        for k in range(self.n):
            if k != joint:
                self.u[k] = self.pd(k, self.hold[k], 0.0)

    def move(self, joint: int, target: float, speed: float = 0.5, settle_s: float = 0.3) -> None:
        """PD move of ``joint`` to ``target`` (rad) on a 1 − cos profile, then settle there."""
        start = self.theta[joint]
        dist = target - start
        duration = max(0.2, 2.0 * abs(dist) / speed)
        steps = int(duration / self.period)
        for k in range(steps + int(settle_s / self.period)):
            s = min(1.0, (k + 1) / steps) if steps else 1.0
            ref = start + dist * 0.5 * (1.0 - math.cos(math.pi * s))
            vref = 0.0 if s >= 1.0 else dist * 0.5 * math.pi * math.sin(math.pi * s) / duration
            self.hold_others(joint)
            self.u[joint] = self.pd(joint, ref, vref)
            self.tick()

    def rest(self, joint: int, seconds: float) -> None:
        """Hold every joint where it is for ``seconds``: the tested joint at 0 V, or, on a
        gravity-loaded arm, by PD with the gravity feed-forward and then, for ``REST_S``, open loop
        at the PD's mean command over the second half of its hold (the ramp starts from there: the
        weight carried, the joint at rest in its friction).  A PD hold on a coarse encoder hunts by
        a count: a joint still creeping when its ramp began looked wired backwards."""
        where = self.theta[joint]
        ticks = int(seconds / self.period)
        held, samples = 0.0, 0
        for k in range(ticks):
            self.hold_others(joint)
            self.u[joint] = self.pd(joint, where, 0.0) if self.loaded else 0.0
            self.tick()
            if self.loaded and (2 * k >= ticks or k == ticks - 1):    # its second half (a 1-tick hold: that tick)
                held += self.u[joint]
                samples += 1
        if not self.loaded:
            return
        held /= samples
        for _ in range(int(REST_S / self.period)):
            self.hold_others(joint)
            self.u[joint] = held
            self.tick()


def _stats(samples: list[float]) -> dict:
    arr = np.asarray(samples, dtype=np.float64)
    ok = arr[np.isfinite(arr)]
    return {"mean": float(ok.mean()) if ok.size else math.nan,
            "std": float(ok.std(ddof=1)) if ok.size > 1 else 0.0,
            "samples": [float(x) for x in arr]}


def _ramp(bench: _Bench, joint: int, direction: int, rate: float) -> float:
    """Open-loop ramp from rest until break-away; returns the voltage at detection (nan if none).

    The ramp starts from the joint's last command: 0 V after ``rest`` on a horizontal arm, the
    voltage that held it on a gravity-loaded one; it gives up ``MAX_RAMP_V`` beyond that."""
    start = bench.theta[joint]
    min_move = MOTION_COUNTS * bench.rad_per_count[joint]
    u0 = float(bench.u[joint])
    u = u0
    while abs(u - u0) < MAX_RAMP_V:
        u += direction * rate * bench.period
        bench.hold_others(joint)
        bench.u[joint] = u
        bench.tick()
        moved = direction * (bench.theta[joint] - start)
        if moved >= min_move and direction * bench.velocity[joint] >= bench.motion_rad_s[joint]:
            return u
        if moved <= -min_move and direction * bench.velocity[joint] <= -bench.motion_rad_s[joint]:
            bench.wrong_sign(joint, f"its first motion under a {u:+.2f} V ramp went the other way")
    return math.nan


def _acceleration(times: np.ndarray, angles: np.ndarray) -> tuple[float, float]:
    """Acceleration and mean velocity of a quadratic least-squares fit θ(t) = c0 + c1 t + c2 t²."""
    t = times - times.mean()
    c2, c1, _ = np.polyfit(t, angles - angles.mean(), 2)
    return 2.0 * c2, c1


def band_window(bench: _Bench, joint: int, u_max: float) -> float:
    """The band test's window for ``joint``: ``BAND_WINDOW_S``, shortened (to no less than
    ``BAND_MIN_WINDOW_S``) so that the largest test voltage, at the robot model's K r / M_jj (eq. 22's
    L̄⁻¹ without the band), changes the joint's speed by at most ``BAND_SPEED_CHANGE`` of it: a light
    joint that stops or reverses inside the window turns its friction over and breaks the hinge
    model (on a 3-joint arm the distal joints' bands came out 18 % and 51 % off)."""
    m = bench.model.mass_matrix(bench.theta)[joint, joint]
    # under gravity the joint's weight, g_j/(K r) volts, may add to the largest test voltage
    accel = bench.k[joint] * (abs(u_max) + abs(bench.gravity_v[joint])) / m
    limit = BAND_SPEED_CHANGE * BAND_SPEED_RAD_S / accel if accel > 0.0 else BAND_WINDOW_S
    return float(min(BAND_WINDOW_S, max(BAND_MIN_WINDOW_S, limit)))


def band_speed(bench: _Bench, joint: int, direction: int, u_test: float, window_s: float,
               target: float) -> float:
    """The speed (rad/s) of the band tests in one direction: ``BAND_SPEED_RAD_S``, or, on a
    gravity-loaded arm whose weight and friction brake the joint at the test voltage ``u_test`` (the
    band's far edge: one speed for all of a direction's tests keeps the friction of eq. (3) one
    constant per direction in the hinge fit), fast enough that it still moves at
    ``(1 − BAND_SPEED_CHANGE/2)·BAND_SPEED_RAD_S`` at the end of the skip and the window (a test
    that ends below ``(1 − BAND_SPEED_CHANGE)·BAND_SPEED_RAD_S`` is rejected), up to
    ``BAND_SPEED_MAX_FRACTION`` of the joint's velocity limit and no faster than the test's travel
    from ``target`` stays ``BAND_LIMIT_MARGIN_DEG`` inside the soft limit.  The robot model predicts the
    deceleration a(s) = (M⁻¹)_jj K r (u − g/(K r) + d_c + (f_v + b_v/(K r)) s) (eqs. (1)-(3), dead
    band aside), linear in the speed s, so s = (s_min + τ a(0)) / (1 − τ a'(s)) over the test's
    duration τ.  Under a 28 rad/s² weight the distal joint of the vertical 3-link arm stopped
    inside the band test at 0.8 rad/s and reversed."""
    if not bench.loaded:
        return BAND_SPEED_RAD_S
    a = bench.model.actuators
    k = bench.k[joint]
    # (M⁻¹)_jj K r, not K r / M_jj: over tens of ms the PD-held joints give way, and the tested one
    # accelerates as if they were free (the vertical arm's joint 2 lost 60 % more speed than K r / M_jj)
    per_volt = bench.model.inverse_inertia(bench.theta)[joint, joint]
    brake_v = -direction * (u_test - bench.gravity_v[joint]) + a.coulomb_V[joint]   # volts braking the motion
    per_speed = per_volt * (a.back_emf_V_s_per_rad[joint] + a.viscous_Nms_per_rad[joint] / k)
    tau = BAND_SKIP_S + window_s
    s_min = (1.0 - 0.5 * BAND_SPEED_CHANGE) * BAND_SPEED_RAD_S   # the target, with a margin over the rejection
    room = (bench.limits[POS_HI, joint] - target if direction > 0 else target - bench.limits[POS_LO, joint]) \
        - math.radians(BAND_LIMIT_MARGIN_DEG)
    travel_s = 0.5 * BAND_RAMP_S + BAND_SETTLE_S + tau           # at the test's speed, ramp-up included
    cap = max(BAND_SPEED_RAD_S, min(BAND_SPEED_MAX_FRACTION * bench.limits[VEL_MAX, joint], room / travel_s))
    if tau * per_speed >= 1.0:
        return cap
    need = (s_min + tau * per_volt * brake_v) / (1.0 - tau * per_speed)
    return float(min(max(BAND_SPEED_RAD_S, need), cap))


def _band_test(bench: _Bench, joint: int, direction: int, u_test: float, home: float,
               window_s: float = BAND_WINDOW_S, speed: float = BAND_SPEED_RAD_S) -> float:
    """Accelerate to ``speed``, hold ``u_test`` for ``window_s``; returns the acceleration (nan
    when the joint stopped or reversed inside the window, or, on a loaded arm, ended slower than
    ``(1 − BAND_SPEED_CHANGE)·BAND_SPEED_RAD_S``: its friction turning over breaks the hinge model)."""
    speed = direction * speed
    p = bench.period
    ramp_up = int(BAND_RAMP_S / p)
    start = bench.theta[joint]
    ref, vref = start, 0.0
    for k in range(ramp_up + int(BAND_SETTLE_S / p)):
        vref = speed * min(1.0, (k + 1) / ramp_up)
        ref += vref * p
        bench.hold_others(joint)
        bench.u[joint] = bench.pd(joint, ref, vref)
        bench.tick()
    times, angles = [], []
    for k in range(int((BAND_SKIP_S + window_s) / p)):
        bench.hold_others(joint)
        bench.u[joint] = u_test
        bench.tick()
        if k * p >= BAND_SKIP_S:
            times.append(bench.time)
            angles.append(bench.theta.copy())
    t = np.asarray(times)
    q = np.asarray(angles)
    raw, vel = _acceleration(t, q[:, joint])
    acc = raw
    if bench.n > 1:
        # the held joints are not rigid: add their accelerations through the inertia coupling, so
        # that acc = (M θ̈)_j / M_jj, which is what the joint's voltage and friction act on (eq. (1))
        coupling = bench.coupling(joint)
        for other in range(bench.n):
            if other != joint:
                acc_other, _ = _acceleration(t, q[:, other])
                acc += coupling[other] * acc_other
    # under gravity the joint's weight adds −g_j(θ)/M_jj (eq. (1)); every test of a direction passes
    # the same pose at the same speed, so the hinge fit's constant per direction takes it up
    bench.move(joint, home, settle_s=0.2)
    if direction * vel <= 0.0:       # stopped or reversed inside the window: not a valid point
        return math.nan
    if bench.loaded:
        slowest = direction * vel - abs(raw) * 0.5 * (t[-1] - t[0])    # the window's slower end
        if slowest < (1.0 - BAND_SPEED_CHANGE) * BAND_SPEED_RAD_S:
            return math.nan
    return acc


def band_resolution(bench: _Bench, joint: int, window_s: float) -> float:
    """The voltage one band-test point resolves on this encoder: the standard deviation of a
    quadratic fit's acceleration over N samples spanning T under the encoder's quantization
    (σ = q/√12: σ_a = 2σ·√(180/N)/T², least squares on evenly spaced samples), over the joint's
    K r / M_jj.  A 2^14 counts/rev joint encoder on the vertical 3-link arm gives 0.2 V, and its
    bands came out 39-133 % off; the shipped 2^18 counts/rev give 0.013 V."""
    samples = max(3, int(window_s / bench.period))
    sigma = bench.rad_per_count[joint] / math.sqrt(12.0)
    accel = 2.0 * sigma * math.sqrt(180.0 / samples) / window_s ** 2
    per_volt = bench.k[joint] / bench.model.mass_matrix(bench.theta)[joint, joint]
    return float(accel / per_volt)


def _band_span(bench: _Bench, right: float, left: float, hold: float, joint: int) -> tuple[float, float]:
    """Where the band test looks for the band: (right_max, left_min) volts.

    On a horizontal arm the break-away voltages themselves (band edge + friction, each side).  Under
    gravity a ramp breaks away where the amplifier's output carries the weight ± friction, which
    may leave the band on one side only; the larger distance w of a break-away from the weight's
    voltage g_j/(K r) bounds a band edge plus friction, and the test spans ±w."""
    right = right if math.isfinite(right) else hold + MAX_RAMP_V
    left = left if math.isfinite(left) else hold - MAX_RAMP_V
    if not bench.loaded:
        return right, left
    w = max(abs(right - bench.gravity_v[joint]), abs(left - bench.gravity_v[joint]))
    return w, -w


def _hinge_fit(u: np.ndarray, s: np.ndarray, a: np.ndarray, right_max: float,
               left_min: float) -> tuple[float, float]:
    """Fit a = c_s + s_r·max(u − b_r, 0) + s_l·min(u − b_l, 0) (c_s per direction of motion)."""
    def residual(br: float, bl: float) -> float:
        x = np.column_stack([(s > 0), (s < 0), np.maximum(u - br, 0.0), np.minimum(u - bl, 0.0)])
        coef, *_ = np.linalg.lstsq(x.astype(np.float64), a, rcond=None)
        return float(np.sum((x @ coef - a) ** 2))

    best = (math.inf, 0.0, 0.0)
    grid_r = np.linspace(0.0, right_max, 61)
    grid_l = np.linspace(left_min, 0.0, 61)
    for br in grid_r:
        for bl in grid_l:
            r = residual(br, bl)
            if r < best[0]:
                best = (r, br, bl)
    step_r, step_l = grid_r[1] - grid_r[0], grid_l[1] - grid_l[0]
    for _ in range(3):                   # refine around the best point on finer grids
        _, br0, bl0 = best
        for br in np.linspace(br0 - step_r, br0 + step_r, 21):
            for bl in np.linspace(bl0 - step_l, bl0 + step_l, 21):
                if br < 0.0 or bl > 0.0:
                    continue
                r = residual(br, bl)
                if r < best[0]:
                    best = (r, br, bl)
        step_r, step_l = step_r / 10.0, step_l / 10.0
    return best[1], best[2]


def carries_gravity(model: object) -> bool:
    """Whether gravity loads any joint of ``model``: its g(q)/(K r) exceeds ``GRAVITY_PROBE_V`` at
    the zero pose or with any one joint at ±45°.  A loaded arm gets the gravity feed-forward in
    every PD move and hold, ramps from the voltage that held it, and the direction check's
    allowance for the dead band (``_Bench``)."""
    n = model.joints
    k = model.actuators.joint_torque_per_volt
    poses = [np.zeros(n)]
    for j in range(n):
        for angle in (-45.0, 45.0):
            q = np.zeros(n)
            q[j] = math.radians(angle)
            poses.append(q)
    return any(float(np.max(np.abs(model.gravity(q) / k))) > GRAVITY_PROBE_V for q in poses)


def _check_args(cfg: dict, io: ServoIO, positions_deg: list, repeats: int, ramp: float) -> None:
    if io.spec.joints != cfg["robot"]["joints"]:
        raise ConfigError(f"the driver has {io.spec.joints} joints, the config {cfg['robot']['joints']}",
                          "robot.joints")
    if not ramp > 0:
        raise ConfigError(f"expected a positive ramp rate, got {ramp}", "--ramp")
    if repeats < 1:
        raise ConfigError(f"expected at least 1 repeat, got {repeats}", "--repeats")
    limits = cfg["robot"]["kinematics"]["joint_limits_deg"]
    for p in positions_deg:
        for j, (lo, hi) in enumerate(limits):
            if not lo + 30.0 <= p <= hi - 30.0:
                raise ConfigError(f"position {p}° is within 30° of joint {j + 1}'s limits {lo}..{hi}",
                                  "--positions")


def identify_deadzone(cfg: dict, io: ServoIO, *, ramp_V_per_s: float = 0.2,
                      positions_deg: list | None = None, repeats: int = 3,
                      progress: Progress = None, band_test: bool = True) -> dict:
    """Break-away ramps and moving band tests per joint and direction; returns the result dict.

    ``result["deadzone"]`` holds ``right_V`` / ``left_V`` per joint: the band edges from the band
    test (what the compensator needs), or the break-away voltages when ``band_test`` is False.
    """
    positions = [0.0] if not positions_deg else [float(p) for p in positions_deg]
    _check_args(cfg, io, positions, repeats, ramp_V_per_s)
    say = progress or (lambda message: None)
    bench = _Bench(cfg, io)
    joints: list[dict] = []
    try:
        bench.start()
        home = bench.theta.copy()
        windows = [BAND_WINDOW_S] * bench.n
        top_speeds = [BAND_SPEED_RAD_S] * bench.n
        resolution = [0.0] * bench.n
        for j in range(bench.n):
            ba = {1: [], -1: []}
            holds: list[float] = []          # the voltage each ramp started from
            band = {"right": [], "left": []}
            for pos in positions:
                target = math.radians(pos)
                for rep in range(repeats):
                    bench.move(j, target)
                    for direction in (1, -1):
                        bench.rest(j, REST_S if not bench.loaded else REST_LOADED_S)
                        holds.append(float(bench.u[j]))
                        ba[direction].append(_ramp(bench, j, direction, ramp_V_per_s))
                        bench.rest(j, 0.1)
                        bench.move(j, target)
                    say(f"joint {j + 1} at {pos:g}° run {rep + 1}: break-away "
                        f"{ba[1][-1]:+.3f} V / {ba[-1][-1]:+.3f} V")
                    if band_test:
                        right_max, left_min = _band_span(bench, ba[1][-1], ba[-1][-1], holds[-1], j)
                        tests = np.linspace(left_min - 0.6 * abs(left_min) - 0.3,
                                            right_max + 0.6 * right_max + 0.3, BAND_POINTS)
                        us, ss, acc = [], [], []
                        window = band_window(bench, j, float(np.abs(tests).max()))
                        windows[j] = window
                        resolution[j] = band_resolution(bench, j, window)
                        if resolution[j] > BAND_RESOLUTION_WARN_V:
                            say(f"warning: joint {j + 1}'s band test resolves only ±{resolution[j]:.2f} V per "
                                f"point (encoder quantization over its {window * 1e3:.0f} ms window): the band "
                                "found may be off by as much; a finer encoder (or the motor's) resolves it")
                        speeds = {d: band_speed(bench, j, d, -d * right_max, window, target) for d in (1, -1)}
                        top_speeds[j] = max(top_speeds[j], *speeds.values())
                        for u_t in tests:
                            for direction in (1, -1):
                                us.append(u_t)
                                ss.append(direction)
                                acc.append(_band_test(bench, j, direction, float(u_t), target, window,
                                                      speeds[direction]))
                        a = np.asarray(acc)
                        ok = np.isfinite(a)
                        # the fit's grid: the break-away edges, or under gravity the whole span tested
                        grid_r, grid_l = (float(tests.max()), float(tests.min())) if bench.loaded \
                            else (right_max, left_min)
                        br, bl = _hinge_fit(np.asarray(us)[ok], np.asarray(ss)[ok], a[ok], grid_r, grid_l)
                        band["right"].append(br)
                        band["left"].append(bl)
                        say(f"joint {j + 1} at {pos:g}° run {rep + 1}: dead band {bl:+.3f} .. {br:+.3f} V")
            joints.append({
                "breakaway_right_V": _stats(ba[1]), "breakaway_left_V": _stats(ba[-1]),
                **({"hold_V": _stats(holds)} if bench.loaded else {}),
                **({"band_right_V": _stats(band["right"]), "band_left_V": _stats(band["left"])}
                   if band_test else {}),
            })
            bench.move(j, home[j])
    finally:
        bench.stop()
    key_r, key_l = ("band_right_V", "band_left_V") if band_test else ("breakaway_right_V", "breakaway_left_V")
    return {
        "experiment": "deadzone",
        "ramp_V_per_s": float(ramp_V_per_s),
        "positions_deg": positions,
        "repeats": int(repeats),
        "gravity_feed_forward": bench.loaded,
        "detection": {"counts": MOTION_COUNTS, "velocity_rad_s": [float(v) for v in bench.motion_rad_s],
                      "window_s": MOTION_WINDOW_S},
        "band_test": {"enabled": band_test, "speed_rad_s": top_speeds, "resolution_V": resolution,
                      "window_s": windows, "points_per_direction": BAND_POINTS},
        "joints": joints,
        "deadzone": {"right_V": [max(0.0, jr[key_r]["mean"]) for jr in joints],
                     "left_V": [min(0.0, jr[key_l]["mean"]) for jr in joints]},
    }


def identify_friction(cfg: dict, io: ServoIO, *, speeds_rad_s: list | None = None,
                      positions_deg: list | None = None, distance_deg: float = 30.0,
                      progress: Progress = None) -> dict:
    """Steady-velocity tests; least-squares fit of u = u_0 + d_c sign(ω) + f_v ω per joint."""
    speeds = [0.2, 0.4, 0.7, 1.0] if not speeds_rad_s else [abs(float(s)) for s in speeds_rad_s]
    positions = [0.0] if not positions_deg else [float(p) for p in positions_deg]
    _check_args(cfg, io, positions, 1, 1.0)
    say = progress or (lambda message: None)
    bench = _Bench(cfg, io)
    half = 0.5 * math.radians(distance_deg)
    w_first = np.zeros(bench.n)
    joints: list[dict] = []
    try:
        bench.start()
        home = bench.theta.copy()
        for j in range(bench.n):
            omegas, volts, positive = [], [], []
            for pos in positions:
                centre = math.radians(pos)
                for speed in speeds:
                    for direction in (1, -1):
                        start = centre - direction * half
                        bench.move(j, start)
                        duration = 2.0 * half / speed
                        steps = int(duration / bench.period)
                        ref = start
                        u_sum, w_sum, count, t_first, above = 0.0, 0.0, 0, 0.0, 0
                        for k in range(steps):
                            vref = direction * speed
                            ref += vref * bench.period
                            bench.hold_others(j)
                            bench.u[j] = bench.pd(j, ref, vref)
                            weight = float(bench.gravity_v[j])    # the feed-forward in this command
                            bench.tick()                          # clips u to the limits, writes
                            u_applied = float(bench.u[j]) - weight   # what moves the joint, its weight off
                            if k >= steps // 3:       # the steady part: the last two thirds
                                if count == 0:
                                    w_first[:], t_first = bench.velocity, bench.time
                                u_sum += u_applied
                                w_sum += bench.velocity[j]
                                above += bench.u[j] > 0.0
                                count += 1
                        omegas.append(w_sum / count)
                        positive.append(above / count)
                        volts.append(u_sum / count - _inertial_volts(bench, j, w_first, t_first))
                    say(f"joint {j + 1} at {pos:g}°: ±{speed:g} rad/s -> "
                        f"{volts[-2]:+.3f} V / {volts[-1]:+.3f} V")
            joints.append(_friction_fit(np.asarray(omegas), np.asarray(volts), np.asarray(positive)))
            bench.move(j, home[j])
    finally:
        bench.stop()
    return {"experiment": "friction", "speeds_rad_s": speeds, "positions_deg": positions,
            "distance_deg": float(distance_deg), "joints": joints}


def _friction_fit(w: np.ndarray, u: np.ndarray, positive: np.ndarray) -> dict:
    """Least squares u = u_0 + d_c sign(ω) + f_v ω (+ δ p) over the steady-velocity tests.

    The dead band shifts a command by its edge on the side of the command's sign, b_r or b_l.  On a
    horizontal arm that is the sign of the motion, and the shift sits in u_0 and d_c (intercepts
    b_r + d_c and b_l − d_c).  Under gravity the total command may change sign between the speeds
    of one direction; then the share p of each test's samples with a positive command is a regressor
    and δ = b_r − b_l the band's width (``band_width_V``), u_0 the shift of a negative command (b_l).
    On the PUMA 560's joint 2 the fit without it left 0.19 V rms and Coulomb 0.21 V (true 0.43)."""
    columns = [np.ones_like(w), np.sign(w), w]
    varies = any(np.ptp(positive[np.sign(w) == d]) > 0.05 for d in (1.0, -1.0) if np.any(np.sign(w) == d))
    if varies:
        columns.append(positive)
    x = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(x, u, rcond=None)
    u0, dc, fv = (float(c) for c in coef[:3])
    resid = u - x @ coef
    return {"offset_V": u0, "coulomb_V": dc, "viscous_V_s_per_rad": fv,
            "intercept_right_V": u0 + dc, "intercept_left_V": u0 - dc,
            **({"band_width_V": float(coef[3])} if varies else {}),
            "rms_residual_V": float(np.sqrt(np.mean(resid ** 2))),
            "velocity_rad_s": [float(v) for v in w], "voltage_V": [float(v) for v in u],
            "positive_command_share": [float(v) for v in positive]}


def _inertial_volts(bench: _Bench, joint: int, w_first: np.ndarray, t_first: float) -> float:
    """The mean inertial share of a steady-velocity test's command, (M Δθ̇)_j / (K r Δt) volts (eq. (1)
    averaged over the steady part, M at its end): what is left of the PD's transient.  The heavy
    joint 1 of the vertical 3-link arm still slowed from its overshoot at 1 rad/s, which took 0.2 V
    off the mean command, 60 % of its Coulomb friction."""
    span = bench.time - t_first
    if span <= 0.0:
        return 0.0
    m = bench.model.mass_matrix(bench.theta)
    return float(m[joint] @ (bench.velocity - w_first)) / (bench.k[joint] * span)


def write_fragment(result: dict, path: str | Path, *, source: str = "") -> Path:
    """Write the YAML fragment that sets ``controller.deadzone`` from an identification result."""
    import yaml

    dz = result["deadzone"]
    fragment = {"controller": {"deadzone": {"enabled": True,
                                            "right_V": [round(v, 4) for v in dz["right_V"]],
                                            "left_V": [round(v, 4) for v in dz["left_V"]]}}}
    lines = [f"# written by servostack identify deadzone, {datetime.date.today().isoformat()}"]
    if source:
        lines.append(f"# from: {source}")
    lines.append(f"# ramp {result['ramp_V_per_s']:g} V/s, positions {result['positions_deg']} deg, "
                 f"{result['repeats']} repeats; band test: {result['band_test']['enabled']}")
    for j, jr in enumerate(result["joints"]):
        parts = [f"{name} {jr[name]['mean']:+.4f} ± {jr[name]['std']:.4f} V" for name in jr]
        lines.append(f"# joint {j + 1}: " + "; ".join(parts))
    text = "\n".join(lines) + "\n" + yaml.safe_dump(fragment, default_flow_style=None, sort_keys=False)
    out = Path(path)
    from stack.atomic import write_text_atomic
    write_text_atomic(out, lambda fh: fh.write(text))      # the old fragment or the new, never half
    return out
