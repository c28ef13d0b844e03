"""Benchmark: lockstep CiA 402 throughput (Cia402ServoIO + the emulated drive in process on the virtual bus).

Measures read()+write() cycles per second through the CiA 402 driver and, in the same run, through
servostack's own CAN driver (``can``, the reference), as medians of interleaved runs; with ``--full``
also the whole control tick of a trial (ticks / wall_s of the trial runner, learning on); and the bus
load of 2 and 6 joints at 1 kHz.  The machine is shared: read the ratio, not the absolute figure.

    python tools/bench_cia402.py [--ticks 5000] [--runs 5] [--full]
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.can import create as create_can  # noqa: E402
from drivers.cia402 import create as create_cia402  # noqa: E402
from drivers.cia402.busload import cyclic_load  # noqa: E402
from stack.config import load_config  # noqa: E402
from stack.servoio import ServoIO  # noqa: E402

TARGET = 2000.0          # ticks/s, DESIGN.md (CiA 402 over virtual, lockstep)


def cycles_per_s(io: ServoIO, ticks: int, seed: int) -> float:
    """read()+write() cycles per second with a seeded random voltage sequence."""
    volts = np.random.default_rng(seed).uniform(-5.0, 5.0, size=(ticks, io.spec.joints))
    with io:
        io.enable()
        for u in volts[:200]:                       # warm-up (numba, caches)
            io.read()
            io.write(u)
        start = time.perf_counter()
        for u in volts:
            fb = io.read()
            if fb.fault is not None:
                raise RuntimeError(f"fault during the benchmark: {fb.fault}")
            io.write(u)
        return len(volts) / (time.perf_counter() - start)


def full_tick(cfg: dict) -> float:
    from stack.runner import run_experiment
    summary = run_experiment(cfg, trials=1)
    trial = summary["trials"][-1]
    return trial["ticks"] / trial["wall_s"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--full", action="store_true", help="also the whole control tick of a trial")
    args = parser.parse_args()
    cfg = load_config(ROOT / "configs/paper_simulation.yaml")
    robot = cfg["robot"]
    cia, ref = [], []
    for run in range(args.runs):                    # interleaved: both see the same machine load
        cia.append(cycles_per_s(create_cia402(robot, channel=f"bench-cia402-{run}"), args.ticks, run))
        ref.append(cycles_per_s(create_can(robot, channel=f"bench-can-{run}"), args.ticks, run))
    c, r = statistics.median(cia), statistics.median(ref)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"lockstep read+write over virtual, {args.ticks} ticks x {args.runs} runs (load average {load:.1f} "
          f"on {os.cpu_count()} cores: a shared machine)")
    print(f"  cia402 (python-canopen + emulated drive): median {c:8.0f} ticks/s  (runs: "
          f"{', '.join(f'{x:.0f}' for x in cia)})")
    print(f"  can    (servostack protocol, reference):  median {r:8.0f} ticks/s  (runs: "
          f"{', '.join(f'{x:.0f}' for x in ref)})")
    print(f"  ratio cia402 / can: {c / r:.2f};  target >= {TARGET:.0f} ticks/s: "
          f"{'met' if c >= TARGET else 'NOT met on this machine now'}")
    if args.full:
        cfg_cia = copy.deepcopy(cfg)
        cfg_cia["driver"] = {"name": "cia402", "options": {"channel": "bench-cia402-full"}}
        cfg_can = copy.deepcopy(cfg)
        cfg_can["driver"] = {"name": "can", "options": {"channel": "bench-can-full"}}
        fc, fr = full_tick(cfg_cia), full_tick(cfg_can)
        print(f"  full control tick, learning on: cia402 {fc:.0f} ticks/s, can {fr:.0f} ticks/s, ratio {fc / fr:.2f}")
    print("bus load at 1 kHz, 1 Mbit/s, worst-case stuffing (velocity actual every 10th SYNC / every SYNC):")
    for joints in (2, 6):
        a = cyclic_load(joints, 0.001, 1_000_000, velocity_every=10)
        b = cyclic_load(joints, 0.001, 1_000_000, velocity_every=1)
        print(f"  {joints} joints: {a.load_pct:6.1f} % / {b.load_pct:6.1f} %"
              + ("   (over 100 %: does not fit one bus)" if a.load_pct > 100 else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
