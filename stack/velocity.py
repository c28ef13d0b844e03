"""Encoder velocity estimation: every estimator behind one interface.

The network's velocity input and its gradient both see the estimator's noise: a backward
difference of a quantized angle has a noise of Δ/(T√6) RMS (Δ = 2π/counts), about 36 °/s at 4096
counts/rev and 1 ms.  Estimators work on the unwrapped angle from :mod:`stack.encoder` (so counter
wrap-around never reaches them) and take the sample interval ``dt`` from the feedback time stamps;
a sample with ``dt <= 0`` (a repeated or out-of-order time stamp) is ignored.

**Stale joints are predicted, never differentiated.**  ``update(theta, dt, fresh)`` takes the
per-joint freshness of the reading (``Feedback.fresh``): a joint whose counts are not new this tick
is advanced by the estimator's own model over ``dt`` (the Kalman and tracking-loop predict steps;
constant velocity for the difference and window estimators), its velocity is the model's, and its
entry of ``theta`` is overwritten in place with the predicted angle, so that the PID's D term, the
safety checks and the learning law downstream all see the prediction, never a held count.  When
the joint's counts are fresh again, the difference estimators difference over the whole interval
since its last measurement (the joint's ``age``), so the held reading never shows as a velocity
dip and a step.

Kinds (``controller.velocity.kind``); the measured comparison is in ``docs/velocity.md``:

* ``backward_difference`` - (θ_k − θ_{k−1}) / T, no filtering (the reference for benchmarks);
* ``lowpass`` - backward difference through a first-order low-pass at ``cutoff_hz``;
* ``lsq`` - slope of the least-squares line through the last ``window`` samples (lag (n−1)T/2);
* ``pll`` - a type-2 tracking loop (the ODrive encoder estimator): kp = 2·ω, ki = kp²/4 for the
  bandwidth ω = ``bandwidth_rad_s``; stable only for T·kp < 1, which is checked at config load;
* ``kalman`` - a Kalman filter with a constant-acceleration (default) or constant-velocity model:
  white jerk (resp. acceleration) of spectral density ``process_psd``, measurement noise
  ``measurement_noise_counts`` counts RMS; the constant-acceleration model has no lag on a smooth
  trajectory (the default estimator, chosen by measurement: ``docs/velocity.md``);
* ``foaw`` - the end-fit first-order adaptive window of Janabi-Sharifi, Hayward & Chen (2000): the
  longest window (up to ``max_window`` samples) whose end-point line stays within
  ``noise_bound_counts`` counts of every sample inside it.

Every update is one numba kernel over preallocated state (about a microsecond per call).
"""
from __future__ import annotations

import abc
import math
from typing import Any, Sequence

import numpy as np

from stack.config import Choice, Mapping, Number, Tagged
from stack.errors import ConfigError
from stack.jit import njit

_FALLBACK_PERIOD_S = 0.001   # used when the validation context carries no robot.period_s


def _check_pll(bandwidth_rad_s: float, period_s: float, path: str) -> None:
    """Refuse a tracking loop that is unstable at the control period (T·kp >= 1)."""
    kp = 2.0 * bandwidth_rad_s
    if period_s * kp >= 1.0:
        raise ConfigError(
            f"unstable tracking loop: T·kp = {period_s:g} s × {kp:g} 1/s = {period_s * kp:.3g} "
            f"must be < 1 (kp = 2·bandwidth); use a bandwidth below {0.5 / period_s:g} rad/s",
            f"{path}.bandwidth_rad_s" if path else "bandwidth_rad_s")


class _PllMapping(Mapping):
    """The ``pll`` variant: a Mapping whose check needs the control period from the context."""

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        out = super().validate(value, path, ctx)
        _check_pll(out["bandwidth_rad_s"], float(ctx.get("period_s", _FALLBACK_PERIOD_S)), path)
        return out


SCHEMA = Tagged({
    "backward_difference": Mapping({}),
    "lowpass": Mapping({"cutoff_hz": Number(100.0, positive=True)}),
    "lsq": Mapping({"window": Number(5, integer=True, min=2, max=256, doc="samples in the fit")}),
    "pll": _PllMapping({"bandwidth_rad_s": Number(150.0, positive=True,
                                                  doc="ω: kp = 2ω, ki = ω²; needs T·kp < 1")}),
    "kalman": Mapping({
        "model": Choice(["constant_acceleration", "constant_velocity"], "constant_acceleration"),
        "process_psd": Number(10000.0, positive=True,
                              doc="spectral density of the white jerk (rad²/s⁵, constant_acceleration) "
                                  "or white acceleration (rad²/s³, constant_velocity)"),
        "measurement_noise_counts": Number(0.29, positive=True, doc="RMS; 1/√12 for pure quantization"),
    }),
    "foaw": Mapping({
        "max_window": Number(16, integer=True, min=2, max=256, doc="longest window, samples"),
        "noise_bound_counts": Number(1.0, positive=True, doc="d: allowed deviation from the line"),
    }),
}, "kalman")


class VelocityEstimator(abc.ABC):
    """Estimates joint velocities (rad/s) from unwrapped joint angles (rad), one sample a tick."""

    def __init__(self, joints: int, period_s: float) -> None:
        self.period_s = period_s
        self.velocity = np.zeros(joints)
        self._all_fresh = np.ones(joints, dtype=np.bool_)

    @property
    def lag_s(self) -> float:
        """The estimate's own delay on a smooth trajectory at the nominal period (seconds): the
        loop compares θ̇d delayed by this with the estimate (``controller.velocity_error:
        lag_matched``).  0 for estimators without a lag (Kalman, PLL: unbiased on a constant
        acceleration resp. velocity) and for the adaptive window, whose lag is not constant."""
        return 0.0

    def reset(self, theta: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Re-sync to the measured state: the next update starts from ``theta`` (and ``velocity``)."""
        self.velocity[:] = 0.0 if velocity is None else velocity
        self._resync(np.asarray(theta, dtype=np.float64), velocity)

    @abc.abstractmethod
    def _resync(self, theta: np.ndarray, velocity: np.ndarray | None) -> None:
        """Re-sync the estimator's own state (``self.velocity`` is already set)."""

    @abc.abstractmethod
    def update(self, theta: np.ndarray, dt: float, fresh: np.ndarray | None = None) -> np.ndarray:
        """Take the angle sampled ``dt`` seconds after the previous one; returns the velocity estimate.

        ``fresh`` (bool per joint, None = all fresh): a stale joint is predicted by the model and
        its ``theta`` entry is overwritten in place with the predicted angle."""


# ----------------------------------------------------------------------------- backward difference


@njit
def _lowpass_step(theta: np.ndarray, last: np.ndarray, age: np.ndarray, vel: np.ndarray, dt: float,
                  alpha: float, fresh: np.ndarray) -> None:
    # a fresh joint: difference over the whole interval since its last measurement (age + dt);
    # a stale one: constant velocity from the last measurement, predicted angle into theta
    for j in range(theta.shape[0]):
        if fresh[j]:
            if dt <= 0.0:
                continue
            raw = (theta[j] - last[j]) / (age[j] + dt)
            vel[j] += alpha * (raw - vel[j])
            last[j] = theta[j]
            age[j] = 0.0
        else:
            if dt > 0.0:
                age[j] += dt
            theta[j] = last[j] + vel[j] * age[j]


class LowPassDifference(VelocityEstimator):
    """Backward difference through a first-order low-pass (alpha = 1 gives the plain difference)."""

    def __init__(self, joints: int, period_s: float, cutoff_hz: float | None) -> None:
        super().__init__(joints, period_s)
        self.tau = 0.0 if cutoff_hz is None else 1.0 / (2.0 * math.pi * cutoff_hz)
        self._last = np.zeros(joints)
        self._age = np.zeros(joints)        # seconds since each joint's last fresh sample
        self._dt_cached = -1.0
        self._alpha = 1.0

    @property
    def lag_s(self) -> float:
        """T/2 of the backward difference plus the low-pass's DC group delay (1 − α)/α · T."""
        t = self.period_s
        alpha = 1.0 if self.tau == 0.0 else 1.0 - math.exp(-t / self.tau)
        return 0.5 * t + (1.0 - alpha) / alpha * t

    def _resync(self, theta: np.ndarray, velocity: np.ndarray | None) -> None:
        self._last[:] = theta
        self._age[:] = 0.0

    def update(self, theta: np.ndarray, dt: float, fresh: np.ndarray | None = None) -> np.ndarray:
        if dt != self._dt_cached:   # exact discretisation of the first-order low-pass
            self._dt_cached = dt
            self._alpha = 1.0 if self.tau == 0.0 or dt <= 0.0 else 1.0 - math.exp(-dt / self.tau)
        _lowpass_step(theta, self._last, self._age, self.velocity, dt, self._alpha,
                      self._all_fresh if fresh is None else fresh)
        return self.velocity


# ----------------------------------------------------------------------------- sample windows


class _Window:
    """A ring buffer of the last ``n`` angles per joint and their time stamps (relative seconds)."""

    def __init__(self, joints: int, n: int) -> None:
        self.theta = np.zeros((joints, n))
        self.time = np.zeros(n)
        # state[0] = index of the newest sample, state[1] = samples held
        self.state = np.zeros(2, dtype=np.int64)

    def fill(self, theta: np.ndarray, velocity: np.ndarray | None, period_s: float) -> None:
        """Fill the buffer with the line through ``theta`` at ``velocity`` (a consistent history)."""
        n = self.time.shape[0]
        v = np.zeros(theta.shape[0]) if velocity is None else np.asarray(velocity, dtype=np.float64)
        for i in range(n):              # index i holds the sample (n-1-i) periods old
            age = (n - 1 - i) * period_s
            self.time[i] = -age
            self.theta[:, i] = theta - v * age
        self.state[0] = n - 1
        self.state[1] = n


@njit
def _push(theta: np.ndarray, dt: float, buf: np.ndarray, times: np.ndarray, state: np.ndarray,
          fresh: np.ndarray, vel: np.ndarray) -> tuple:
    """Append a sample to the ring buffer; returns (capacity, samples held, index of the newest).

    A stale joint gets the constant-velocity prediction from its newest sample (also written into
    ``theta``), so the window stays on the fitted line and the held count never enters a fit."""
    n = times.shape[0]
    newest = state[0]
    nxt = (newest + 1) % n
    times[nxt] = times[newest] + dt
    for j in range(theta.shape[0]):
        if not fresh[j]:
            theta[j] = buf[j, newest] + vel[j] * dt
        buf[j, nxt] = theta[j]
    state[0] = nxt
    if state[1] < n:
        state[1] += 1
    return n, state[1], nxt


@njit
def _hold_stale(theta: np.ndarray, buf: np.ndarray, state: np.ndarray, fresh: np.ndarray) -> None:
    """No time advance: a stale joint's angle is its newest (predicted or measured) sample."""
    for j in range(theta.shape[0]):
        if not fresh[j]:
            theta[j] = buf[j, state[0]]


@njit
def _lsq_step(theta: np.ndarray, dt: float, buf: np.ndarray, times: np.ndarray, state: np.ndarray,
              vel: np.ndarray, fresh: np.ndarray) -> None:
    if dt <= 0.0:
        _hold_stale(theta, buf, state, fresh)
        return
    n, m, newest = _push(theta, dt, buf, times, state, fresh, vel)
    t0 = times[newest]
    if m < 2:
        return
    tmean = 0.0
    for k in range(m):
        tmean += times[(newest - k) % n] - t0
    tmean /= m
    stt = 0.0
    for k in range(m):
        d = times[(newest - k) % n] - t0 - tmean
        stt += d * d
    for j in range(theta.shape[0]):
        if not fresh[j]:
            continue                  # predicted: the velocity is held (constant-velocity model)
        ref = buf[j, newest]
        sty = 0.0
        for k in range(m):
            i = (newest - k) % n
            sty += (times[i] - t0 - tmean) * (buf[j, i] - ref)
        vel[j] = sty / stt


class _WindowEstimator(VelocityEstimator):
    """An estimator fitting lines through a ring buffer of the last samples."""

    def __init__(self, joints: int, period_s: float, size: int) -> None:
        super().__init__(joints, period_s)
        self._buf = _Window(joints, size)

    def _resync(self, theta: np.ndarray, velocity: np.ndarray | None) -> None:
        self._buf.fill(theta, velocity, self.period_s)


class LeastSquaresFit(_WindowEstimator):
    """Slope of the least-squares line through the last ``window`` samples (lag (n−1)T/2)."""

    def __init__(self, joints: int, period_s: float, window: int) -> None:
        super().__init__(joints, period_s, int(window))
        self.window = int(window)

    @property
    def lag_s(self) -> float:
        return 0.5 * (self.window - 1) * self.period_s

    def update(self, theta: np.ndarray, dt: float, fresh: np.ndarray | None = None) -> np.ndarray:
        b = self._buf
        _lsq_step(theta, dt, b.theta, b.time, b.state, self.velocity,
                  self._all_fresh if fresh is None else fresh)
        return self.velocity


@njit
def _foaw_step(theta: np.ndarray, dt: float, buf: np.ndarray, times: np.ndarray, state: np.ndarray,
               bound: np.ndarray, vel: np.ndarray, fresh: np.ndarray) -> None:
    # end-fit FOAW (Janabi-Sharifi et al. 2000): grow the window while the line through the newest
    # and the oldest sample of the window passes within ±d of every sample between them.
    if dt <= 0.0:
        _hold_stale(theta, buf, state, fresh)
        return
    n, m, newest = _push(theta, dt, buf, times, state, fresh, vel)
    tk = times[newest]
    for j in range(theta.shape[0]):
        if not fresh[j]:
            continue                  # predicted: the velocity is held (constant-velocity model)
        yk = buf[j, newest]
        d = bound[j]
        best = 0.0
        for w in range(1, m):
            i0 = (newest - w) % n
            slope = (yk - buf[j, i0]) / (tk - times[i0])
            ok = True
            for k in range(1, w):
                i = (newest - k) % n
                if abs(yk - slope * (tk - times[i]) - buf[j, i]) > d:
                    ok = False
                    break
            if not ok:
                break
            best = slope
        vel[j] = best


class AdaptiveWindowFit(_WindowEstimator):
    """End-fit first-order adaptive window (FOAW): long windows when slow, short when fast."""

    def __init__(self, joints: int, period_s: float, max_window: int, bound_rad: np.ndarray) -> None:
        super().__init__(joints, period_s, int(max_window) + 1)
        self.bound = np.asarray(bound_rad, dtype=np.float64)

    def update(self, theta: np.ndarray, dt: float, fresh: np.ndarray | None = None) -> np.ndarray:
        b = self._buf
        _foaw_step(theta, dt, b.theta, b.time, b.state, self.bound, self.velocity,
                   self._all_fresh if fresh is None else fresh)
        return self.velocity


# ----------------------------------------------------------------------------- observers


@njit
def _pll_step(theta: np.ndarray, dt: float, pos: np.ndarray, vel: np.ndarray, kp: float,
              ki: float, fresh: np.ndarray) -> None:
    # ODrive's encoder PLL: predict, then correct position and velocity with the position error;
    # a stale joint gets the predict step only
    for j in range(theta.shape[0]):
        if dt <= 0.0:
            if not fresh[j]:
                theta[j] = pos[j]
            continue
        pos[j] += dt * vel[j]
        if not fresh[j]:
            theta[j] = pos[j]
            continue
        err = theta[j] - pos[j]
        pos[j] += dt * kp * err
        vel[j] += dt * ki * err


class TrackingLoop(VelocityEstimator):
    """Type-2 tracking loop (PLL): kp = 2ω, ki = kp²/4; no lag on a constant acceleration."""

    def __init__(self, joints: int, period_s: float, bandwidth_rad_s: float) -> None:
        super().__init__(joints, period_s)
        _check_pll(bandwidth_rad_s, period_s, "controller.velocity")
        self.kp = 2.0 * bandwidth_rad_s
        self.ki = 0.25 * self.kp * self.kp
        self._pos = np.zeros(joints)

    def _resync(self, theta: np.ndarray, velocity: np.ndarray | None) -> None:
        self._pos[:] = theta

    def update(self, theta: np.ndarray, dt: float, fresh: np.ndarray | None = None) -> np.ndarray:
        _pll_step(theta, dt, self._pos, self.velocity, self.kp, self.ki,
                  self._all_fresh if fresh is None else fresh)
        return self.velocity


@njit
def _kalman_matrices(dt: float, q: float, f: np.ndarray, qm: np.ndarray) -> None:
    # x = [θ, θ̇] (constant velocity) or [θ, θ̇, θ̈] (constant acceleration); x_k = F x_{k-1} + w with
    # F the Taylor transition over dt and Q the covariance of white acceleration (resp. jerk) of
    # spectral density q integrated over dt.
    n = f.shape[0]
    for a in range(n):
        for b in range(n):
            f[a, b] = 0.0
    fact = 1.0
    for a in range(n):          # F[a, b] = dt^(b-a) / (b-a)!
        f[a, a] = 1.0
    for d in range(1, n):
        fact *= d
        for a in range(n - d):
            f[a, a + d] = dt ** d / fact
    for a in range(n):          # Q[a, b] = q dt^(2n-1-a-b) / ((2n-1-a-b) (n-1-a)! (n-1-b)!)
        for b in range(n):
            p = 2 * n - 1 - a - b
            fa = 1.0
            for i in range(2, n - a):
                fa *= i
            fb = 1.0
            for i in range(2, n - b):
                fb *= i
            qm[a, b] = q * dt ** p / (p * fa * fb)


@njit
def _kalman_step(theta: np.ndarray, state: np.ndarray, cov: np.ndarray, r: np.ndarray,
                 f: np.ndarray, qm: np.ndarray, tmp: np.ndarray, vel: np.ndarray,
                 fresh: np.ndarray) -> None:
    # one predict/update cycle with the measurement z = θ + v, var(v) = r; a stale joint gets the
    # predict step only (no measurement), and its predicted angle goes into theta
    n = state.shape[1]
    for j in range(theta.shape[0]):
        # predict: x = F x, P = F P Fᵀ + Q
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += f[a, b] * state[j, b]
            tmp[0, a] = s
        for a in range(n):
            state[j, a] = tmp[0, a]
        for a in range(n):
            for b in range(n):
                s = 0.0
                for c in range(n):
                    s += f[a, c] * cov[j, c, b]
                tmp[1 + a, b] = s
        for a in range(n):
            for b in range(n):
                s = qm[a, b]
                for c in range(n):
                    s += tmp[1 + a, c] * f[b, c]
                cov[j, a, b] = s
        if not fresh[j]:
            theta[j] = state[j, 0]
            vel[j] = state[j, 1]
            continue
        # update with the measured angle (H = [1, 0, ...])
        sres = cov[j, 0, 0] + r[j]
        innov = theta[j] - state[j, 0]
        for a in range(n):
            tmp[0, a] = cov[j, a, 0] / sres           # Kalman gain
        for a in range(n):
            state[j, a] += tmp[0, a] * innov
        for b in range(n):
            tmp[1, b] = cov[j, 0, b]
        for a in range(n):                            # P = (I - K H) P
            for b in range(n):
                cov[j, a, b] -= tmp[0, a] * tmp[1, b]
        vel[j] = state[j, 1]


class KalmanFilter(VelocityEstimator):
    """Kalman filter on the quantized angle, constant-velocity or constant-acceleration model.

    The measurement noise is given in encoder counts, so one setting suits any resolution: a finer
    encoder gets a proportionally faster filter.
    """

    def __init__(self, joints: int, period_s: float, model: str, process_psd: float,
                 measurement_noise_rad: np.ndarray) -> None:
        super().__init__(joints, period_s)
        self.order = 3 if model == "constant_acceleration" else 2
        self.q = float(process_psd)
        self.r = np.asarray(measurement_noise_rad, dtype=np.float64) ** 2
        n = self.order
        self._state = np.zeros((joints, n))
        self._cov = np.zeros((joints, n, n))
        self._f = np.zeros((n, n))
        self._qm = np.zeros((n, n))
        self._tmp = np.zeros((n + 1, n))
        self._dt_cached = -1.0

    def _resync(self, theta: np.ndarray, velocity: np.ndarray | None) -> None:
        self._state[:] = 0.0
        self._state[:, 0] = theta
        self._state[:, 1] = self.velocity
        self._cov[:] = 0.0
        t = self.period_s
        for k in range(self.order):     # about one count of uncertainty per derivative and sample
            self._cov[:, k, k] = self.r / t ** (2 * k)

    def update(self, theta: np.ndarray, dt: float, fresh: np.ndarray | None = None) -> np.ndarray:
        mask = self._all_fresh if fresh is None else fresh
        if dt <= 0.0:
            for j in range(mask.shape[0]):
                if not mask[j]:
                    theta[j] = self._state[j, 0]
            return self.velocity
        if dt != self._dt_cached:
            self._dt_cached = dt
            _kalman_matrices(dt, self.q, self._f, self._qm)
        _kalman_step(theta, self._state, self._cov, self.r, self._f, self._qm, self._tmp, self.velocity, mask)
        return self.velocity


# ----------------------------------------------------------------------------- factory


def make_estimator(section: dict, joints: int, period_s: float, *,
                   rad_per_count: Sequence[float] | np.ndarray) -> VelocityEstimator:
    """Build the estimator a validated ``controller.velocity`` section names.

    ``rad_per_count`` is the encoder resolution per joint (``kalman`` and ``foaw`` model their
    noise in counts).
    """
    kind = section["kind"]
    resolution = np.asarray(rad_per_count, dtype=np.float64)
    if kind == "backward_difference":
        return LowPassDifference(joints, period_s, None)
    if kind == "lowpass":
        return LowPassDifference(joints, period_s, section["cutoff_hz"])
    if kind == "lsq":
        return LeastSquaresFit(joints, period_s, section["window"])
    if kind == "pll":
        return TrackingLoop(joints, period_s, section["bandwidth_rad_s"])
    if kind == "kalman":
        return KalmanFilter(joints, period_s, section["model"], section["process_psd"],
                            section["measurement_noise_counts"] * resolution)
    if kind == "foaw":
        return AdaptiveWindowFit(joints, period_s, section["max_window"],
                                 section["noise_bound_counts"] * resolution)
    raise ValueError(f"unknown velocity estimator {kind!r}")  # the schema prevents this
