"""Desired joint trajectories: each gives θd, θ̇d and θ̈d (radians) at any time, periodically.

The paper's "triangle functions" are trigonometric functions (三角関数): the default is the sine
θd,j(t) = offset_j + A_j sin(2πt/T).  Also offered (``trajectory.kind``):

* ``one_minus_cos``: θd,j = offset_j + A_j (1 − cos(2πt/T)) - starts at rest; the same
  peak-to-peak excursion, velocity and acceleration as the sine;
* ``triangle``: a band-limited triangle wave (odd harmonics up to ``harmonics``),
  θd = A Σ_k (−1)^((k−1)/2) sin(kωt)/k² / Σ_k 1/k², k = 1, 3, 5, ... (the Fourier series of the
  triangle, scaled so that its peak is exactly A_j);
* ``multi_sine``: a sum of sines θd = A Σ_i w_i sin(k_i ωt + φ_i) / P, harmonics k_i, weights w_i
  and phases φ_i of ``multi_sine`` (per joint j the phases are shifted by j·``joint_phase_deg``),
  P the sum's peak over a period, so that its peak is exactly A_j;
* ``point_to_point``: rest-to-rest minimum-jerk moves (Flash & Hogan, J. Neuroscience 5, 1985:
  s(τ) = 10τ³ − 15τ⁴ + 6τ⁵) from offset_j to offset_j + A_j in ``point_to_point.move_s``, a dwell,
  and back in the second half period;
* ``csv``: θd read from a CSV file (``csv.path``; columns ``t_s`` and ``theta_d_deg_<j>``, optional
  ``theta_dot_d_deg_s_<j>``, ``theta_ddot_d_deg_s2_<j>``), one period, repeated.  Missing
  derivatives come from a Savitzky–Golay fit (cubic, window ``csv.smoothing_s``, wrapped around
  the period: Savitzky & Golay, Anal. Chem. 36, 1964); samples between rows are interpolated
  linearly.  The period is the file's last time plus one sample interval.
"""
from __future__ import annotations

import csv as _csv
import io
import math
from pathlib import Path

import numpy as np

from stack import limits
from stack.errors import ConfigError


def minimum_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dτ, d²s/dτ² of the minimum-jerk profile on τ ∈ [0, 1] (clipped outside)."""
    x = np.clip(tau, 0.0, 1.0)
    return (10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5, 30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4,
            60 * x - 180 * x ** 2 + 120 * x ** 3)


class Trajectory:
    """A periodic desired trajectory built from a validated ``trajectory`` config section.

    ``base_dir``: where a relative ``csv.path`` is looked up (the config file's directory)."""

    def __init__(self, section: dict, base_dir: Path | str | None = None) -> None:
        self.kind = section["kind"]
        self.amplitude = np.radians(np.asarray(section["amplitude_deg"], dtype=np.float64))
        self.offset = np.radians(np.asarray(section["offset_deg"], dtype=np.float64))
        self.period_s = float(section["period_s"])
        self.harmonics = int(section["harmonics"])
        joints = self.amplitude.shape[0]
        if self.kind == "multi_sine":
            ms = section["multi_sine"]
            k, w, ph = (np.asarray(ms[key], dtype=np.float64) for key in ("harmonics", "weights", "phases_deg"))
            if not (k.shape == w.shape == ph.shape):
                raise ConfigError(f"harmonics, weights and phases_deg must have the same length, got "
                                  f"{len(k)}, {len(w)}, {len(ph)}", "trajectory.multi_sine")
            self._k, self._w = k, w
            self._phase = np.radians(ph)[None, :] + np.radians(ms["joint_phase_deg"]) * np.arange(joints)[:, None]
            grid = np.linspace(0.0, 2 * math.pi, 4096, endpoint=False)
            self._peak = np.array([np.abs((w[None, :] * np.sin(np.outer(grid, k) + self._phase[j][None, :]))
                                          .sum(axis=1)).max() for j in range(joints)])
            if not (np.isfinite(self._peak).all() and (self._peak > 0.0).all()):
                raise ConfigError(f"the weights give no motion (peak {limits.show(self._peak.tolist())}); "
                                  "expected at least one non-zero weight", "trajectory.multi_sine.weights")
        elif self.kind == "point_to_point":
            self.move_s = float(section["point_to_point"]["move_s"])
            if not 0.0 < self.move_s <= 0.5 * self.period_s:
                raise ConfigError(f"expected 0 < move_s <= period_s / 2 = {0.5 * self.period_s:g}, got "
                                  f"{self.move_s:g}", "trajectory.point_to_point.move_s")
        elif self.kind == "csv":
            self._load_csv(section["csv"], joints, base_dir)
        self.omega = 2.0 * math.pi / self.period_s

    @classmethod
    def from_config(cls, cfg: dict) -> "Trajectory":
        """The trajectory of a validated config (a relative CSV path is the config file's)."""
        src = cfg.get("_source")
        return cls(cfg["trajectory"], Path(src).parent if src else None)

    # ------------------------------------------------------------------ CSV

    def _load_csv(self, sec: dict, joints: int, base_dir: Path | str | None) -> None:
        where = "trajectory.csv.path"
        path = limits.check_path(sec["path"], where)
        if not path.is_absolute() and not path.exists() and base_dir is not None:
            path = Path(base_dir) / path
        raw = limits.read_bounded(path, where, limits.MAX_CSV_BYTES, "CSV file")   # no FIFO, no device
        try:
            rows = [r for r in _csv.reader(io.StringIO(raw.decode("utf-8"), newline="")) if r]
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{limits.show_path(path)}: not UTF-8 text (byte {exc.start})", where) from None
        except _csv.Error as exc:
            raise ConfigError(f"{limits.show_path(path)}: {exc}", where) from None
        if len(rows) < 5:
            raise ConfigError(f"{limits.show_path(path)}: expected a header and at least 4 rows", where)
        header = [h.strip() for h in rows[0]]
        try:
            data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=np.float64)
        except ValueError as exc:
            raise ConfigError(f"{limits.show_path(path)}: {limits.clip(str(exc), 120)}", where) from None
        if data.shape[1] != len(header) or not np.isfinite(data).all():
            raise ConfigError(f"{path}: every row needs {len(header)} finite numbers", where)

        def col(name: str, required: bool) -> np.ndarray | None:
            names = [f"{name}_{j + 1}" for j in range(joints)]
            missing = [n for n in names if n not in header]
            if missing:
                if required:
                    raise ConfigError(f"{path}: missing column {missing[0]!r}", where)
                return None
            return data[:, [header.index(n) for n in names]]

        if "t_s" not in header:
            raise ConfigError(f"{path}: missing column 't_s'", where)
        t = data[:, header.index("t_s")]
        dt = np.diff(t)
        if (dt <= 0).any():
            raise ConfigError(f"{path}: t_s must increase from row to row", where)
        step = float(np.median(dt))
        if np.abs(dt - step).max() > 1e-6 + 1e-3 * step:
            raise ConfigError(f"{path}: rows must be equally spaced in t_s", where)
        pos = np.radians(col("theta_d_deg", True))
        vel = col("theta_dot_d_deg_s", False)
        acc = col("theta_ddot_d_deg_s2", False)
        window = max(5, int(round(float(sec["smoothing_s"]) / step)) | 1)
        if window >= len(t):
            raise ConfigError(f"smoothing window of {window} rows is longer than the file ({len(t)} rows)",
                              "trajectory.csv.smoothing_s")
        from scipy.signal import savgol_filter
        vel = (savgol_filter(pos, window, 3, deriv=1, delta=step, axis=0, mode="wrap") if vel is None
               else np.radians(vel))
        acc = (savgol_filter(pos, window, 3, deriv=2, delta=step, axis=0, mode="wrap") if acc is None
               else np.radians(acc))
        self._csv_t0 = float(t[0])
        self._csv_step = step
        self._csv = (pos, vel, acc)
        self.period_s = float(t[-1] - t[0] + step)
        self.amplitude = np.abs(pos - pos.mean(axis=0)).max(axis=0)

    def _sample_csv(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos, vel, acc = self._csv
        rows = pos.shape[0]
        x = np.mod(t[:, 0] - self._csv_t0, self.period_s) / self._csv_step
        i0 = np.floor(x).astype(np.int64) % rows
        i1 = (i0 + 1) % rows
        f = (x - np.floor(x))[:, None]
        return tuple(a[i0] * (1.0 - f) + a[i1] * f for a in (pos, vel, acc))

    # ------------------------------------------------------------------ sampling

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θd, θ̇d, θ̈d at the times ``t`` (shape (N,)); each result has shape (N, joints)."""
        t = np.asarray(t, dtype=np.float64)[:, None]
        a, w = self.amplitude[None, :], self.omega
        if self.kind == "sine":
            pos = a * np.sin(w * t)
            vel = a * w * np.cos(w * t)
            acc = -a * w * w * np.sin(w * t)
        elif self.kind == "one_minus_cos":
            pos = a * (1.0 - np.cos(w * t))
            vel = a * w * np.sin(w * t)
            acc = a * w * w * np.cos(w * t)
        elif self.kind == "multi_sine":
            pos = np.zeros((t.shape[0], a.shape[1]))
            vel = np.zeros_like(pos)
            acc = np.zeros_like(pos)
            for i, (k, wt) in enumerate(zip(self._k, self._w)):
                arg = k * w * t + self._phase[:, i][None, :]
                c = wt * a / self._peak[None, :]
                pos += c * np.sin(arg)
                vel += c * k * w * np.cos(arg)
                acc -= c * (k * w) ** 2 * np.sin(arg)
        elif self.kind == "point_to_point":
            half = 0.5 * self.period_s
            ph = np.mod(t, self.period_s)
            back = ph >= half
            tau = np.where(back, ph - half, ph) / self.move_s
            s, ds, dds = minimum_jerk(tau)
            sign = np.where(back, -1.0, 1.0)
            pos = a * np.where(back, 1.0 - s, s)
            vel = sign * a * ds / self.move_s
            acc = sign * a * dds / self.move_s ** 2
            moving = (tau >= 0.0) & (tau <= 1.0)
            vel, acc = np.where(moving, vel, 0.0), np.where(moving, acc, 0.0)
        elif self.kind == "csv":
            return self._sample_csv(t)
        else:  # band-limited triangle
            pos = np.zeros((t.shape[0], a.shape[1]))
            vel = np.zeros_like(pos)
            acc = np.zeros_like(pos)
            ks = range(1, self.harmonics + 1, 2)
            peak = sum(1.0 / (k * k) for k in ks)    # the partial sum's value at t = T/4
            for k in ks:
                c = (-1.0) ** ((k - 1) // 2) / (k * k) / peak
                pos += c * a * np.sin(k * w * t)
                vel += c * a * k * w * np.cos(k * w * t)
                acc -= c * a * (k * w) ** 2 * np.sin(k * w * t)
        return pos + self.offset[None, :], vel, acc

    def start(self) -> np.ndarray:
        """θd(0): where a trial starts."""
        return self.sample(np.zeros(1))[0][0]


def delayed(rows: np.ndarray, rate: np.ndarray, delay_s: float, period_s: float) -> np.ndarray:
    """``rows`` (ticks × joints, one row a period) delayed by ``delay_s``: linear interpolation
    between rows, and before the first row a linear extrapolation back along ``rate`` (the
    derivative of ``rows``).  Used for θ̇d delayed by the velocity estimator's lag."""
    ticks = rows.shape[0]
    shift = delay_s / period_s
    idx = np.arange(ticks) - shift
    out = np.empty_like(rows)
    lo = np.floor(idx).astype(np.int64)
    frac = (idx - lo)[:, None]
    a = np.clip(lo, 0, ticks - 1)
    b = np.clip(lo + 1, 0, ticks - 1)
    out[:] = rows[a] * (1.0 - frac) + rows[b] * frac
    before = lo < 0
    if before.any():
        out[before] = rows[0][None, :] + rate[0][None, :] * (idx[before][:, None] * period_s)
    return out


def check_trajectory(cfg: dict) -> Trajectory:
    """Build the trajectory of a validated config once (``load_config``: ``check`` and ``run`` see
    the same errors): a CSV file read and checked, multi-sine weights, a point-to-point move; and the
    run's buffers for the period a CSV file sets (its last time plus a step), which the config's
    ``trajectory.period_s`` does not know."""
    traj = Trajectory.from_config(cfg)
    if traj.kind == "csv":
        limits.check_run_memory(cfg, trajectory_period_s=traj.period_s, trajectory_key="trajectory.csv.path")
    return traj

