"""Benchmark of the encoder velocity estimators (``stack.velocity``) on quantized trajectories.

For each estimator and encoder resolution (4096 and 2^18 counts/rev, 1 ms samples) it reports

* RMS error against the true velocity at low speed (a 1.5° sine, |θ̇| < 5 °/s) and high speed
  (the paper's 45° sine, up to 141 °/s), the first 0.2 s of settling excluded;
* lag: the delay τ that minimises RMS(v̂(t) − θ̇(t − τ)) on the high-speed trajectory;
* cost per sample: median over repeats of the time of one ``update`` call (Python call included);
* with ``--closed-loop``: the trial RMS position errors of the paper simulation run with each
  estimator (needs ``stack.runner``).

    python tools/bench_velocity.py [--closed-loop] [--repeats 5] [--markdown]
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from stack.velocity import SCHEMA, make_estimator

PERIOD_S = 0.001
DURATION_S = 4.0
SETTLE_S = 0.2

# (label, controller.velocity section)
ESTIMATORS: list[tuple[str, dict]] = [
    ("backward_difference", {"kind": "backward_difference"}),
    ("lowpass 100 Hz", {"kind": "lowpass", "cutoff_hz": 100.0}),
    ("lowpass 30 Hz", {"kind": "lowpass", "cutoff_hz": 30.0}),
    ("lsq n=5", {"kind": "lsq", "window": 5}),
    ("lsq n=9", {"kind": "lsq", "window": 9}),
    ("pll 150 rad/s", {"kind": "pll", "bandwidth_rad_s": 150.0}),
    ("pll 60 rad/s", {"kind": "pll", "bandwidth_rad_s": 60.0}),
    ("kalman CV q=5", {"kind": "kalman", "model": "constant_velocity", "process_psd": 5.0}),
    ("kalman CV q=50", {"kind": "kalman", "model": "constant_velocity", "process_psd": 50.0}),
    ("kalman CA q=1e3", {"kind": "kalman", "model": "constant_acceleration", "process_psd": 1e3}),
    ("kalman CA q=1e4 (default)", {"kind": "kalman", "model": "constant_acceleration", "process_psd": 1e4}),
    ("kalman CA q=1e5", {"kind": "kalman", "model": "constant_acceleration", "process_psd": 1e5}),
    ("foaw N=16", {"kind": "foaw", "max_window": 16, "noise_bound_counts": 1.0}),
    ("foaw N=32", {"kind": "foaw", "max_window": 32, "noise_bound_counts": 1.0}),
]


def trajectory(amplitude_deg: float, period_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """True angle and velocity (rad, rad/s) of a sine sampled at 1 ms."""
    t = np.arange(int(DURATION_S / PERIOD_S)) * PERIOD_S
    w = 2.0 * math.pi / period_s
    a = math.radians(amplitude_deg)
    return a * np.sin(w * t), a * w * np.cos(w * t)


def quantize(theta: np.ndarray, counts_per_rev: int, phase: float) -> np.ndarray:
    """What the decoder hands the estimator: floor-quantized angles (``phase`` in counts)."""
    step = 2.0 * math.pi / counts_per_rev
    return np.floor(theta / step + phase) * step


def resolved(section: dict, joints: int) -> dict:
    """The section with every default filled, as the config loader would give it."""
    return SCHEMA.validate(section, "controller.velocity", {"joints": joints, "period_s": PERIOD_S})


def run_estimator(section: dict, measured: np.ndarray, counts_per_rev: int,
                  true_v0: float) -> np.ndarray:
    est = make_estimator(resolved(section, 1), 1, PERIOD_S, rad_per_count=[2.0 * math.pi / counts_per_rev])
    out = np.empty(measured.shape[0])
    sample = np.zeros(1)
    sample[0] = measured[0]
    est.reset(sample, np.array([true_v0]))
    out[0] = true_v0
    for k in range(1, measured.shape[0]):
        sample[0] = measured[k]
        out[k] = est.update(sample, PERIOD_S)[0]
    return out


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def lag_s(estimate: np.ndarray, true_v: np.ndarray) -> float:
    """Delay τ (s) minimising RMS(v̂(t) − v(t − τ)), searched on a 0.05 ms grid up to 25 ms."""
    t = np.arange(true_v.shape[0]) * PERIOD_S
    k0 = int(SETTLE_S / PERIOD_S)
    best, best_tau = math.inf, 0.0
    for tau in np.arange(-0.002, 0.025, 0.00005):
        shifted = np.interp(t - tau, t, true_v)
        err = rms(estimate[k0:] - shifted[k0:])
        if err < best:
            best, best_tau = err, float(tau)
    return best_tau


def cost_ns(section: dict, repeats: int) -> float:
    est = make_estimator(resolved(section, 2), 2, PERIOD_S, rad_per_count=[2.0 * math.pi / 4096] * 2)
    theta = np.zeros(2)
    est.reset(theta)
    n = 20000
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(n):
            theta[0] = k * 1e-4
            est.update(theta, PERIOD_S)
        samples.append((time.perf_counter() - start) / n * 1e9)
    return float(np.median(samples))


def accuracy(section: dict, counts_per_rev: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    phase = float(rng.uniform())
    k0 = int(SETTLE_S / PERIOD_S)
    out: dict[str, float] = {}
    for label, amp in (("low", 1.5), ("high", 45.0)):
        theta, vel = trajectory(amp)
        est = run_estimator(section, quantize(theta, counts_per_rev, phase), counts_per_rev, vel[0])
        out[f"rms_{label}_deg_s"] = math.degrees(rms(est[k0:] - vel[k0:]))
        if label == "high":
            out["lag_ms"] = lag_s(est, vel) * 1e3
    return out


def closed_loop(section: dict, counts_per_rev: int) -> list[float] | None:
    """Last-trial RMS position error (deg, per joint) of the paper simulation with this estimator."""
    try:
        from stack.config import load_config
        from stack.runner import run_experiment
    except ImportError:
        return None
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    sets = ["controller.velocity={kind: backward_difference}",   # clears paper_simulation's keys
            f"robot.encoder.counts_per_rev=[{counts_per_rev}, {counts_per_rev}]",
            "output.timeseries=false", "output.figures=false"]
    raw_cfg = load_config(root / "configs" / "paper_simulation.yaml", sets)
    raw_cfg["controller"]["velocity"] = resolved(section, 2)
    summary = run_experiment(raw_cfg)
    trials = summary["trials"]
    if len(trials) < raw_cfg["trials"]["count"] + 1:
        return [math.nan, math.nan]                      # stopped on a fault
    return list(trials[-1]["rms_position_error_deg"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--closed-loop", action="store_true")
    parser.add_argument("--only", default=None, help="comma-separated labels to run")
    args = parser.parse_args(argv)
    rows = ESTIMATORS if not args.only else [e for e in ESTIMATORS if e[0] in args.only.split(",")]
    head = ("| estimator | 4096: low °/s | 4096: high °/s | 4096: lag ms | 2^18: low °/s | "
            "2^18: high °/s | 2^18: lag ms | ns/update (2 joints) |")
    if args.closed_loop:
        head += " closed loop 2^18: trial-4 RMS ° | closed loop 4096: trial-4 RMS ° |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for label, section in rows:
        lo = accuracy(section, 4096)
        hi = accuracy(section, 262144)
        cost = cost_ns(section, args.repeats)
        line = (f"| {label} | {lo['rms_low_deg_s']:.2f} | {lo['rms_high_deg_s']:.2f} | {lo['lag_ms']:.2f} | "
                f"{hi['rms_low_deg_s']:.3f} | {hi['rms_high_deg_s']:.3f} | {hi['lag_ms']:.2f} | {cost:.0f} |")
        if args.closed_loop:
            for cpr in (262144, 4096):
                cl = closed_loop(section, cpr)
                line += " n/a |" if cl is None else f" {cl[0]:.3f}, {cl[1]:.3f} |"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
