"""Benchmark: lockstep CAN throughput (CanServoIO + in-process simulated drive on the virtual bus).

Measures read()+write() cycles per second over CAN against the in-process ``SimServoIO`` (median of
several runs), the bus-load figure of the set-up, and with ``--full`` the whole control tick (the
trial runner's ticks / wall_s) over both drivers.

    python tools/bench_can.py [--ticks 20000] [--runs 5] [--full]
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
from drivers.can.busload import cyclic_load  # noqa: E402
from drivers.sim import create as create_sim  # noqa: E402
from stack.config import load_config  # noqa: E402
from stack.servoio import ServoIO  # noqa: E402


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
            io.read()
            io.write(u)
        elapsed = time.perf_counter() - start
    return ticks / elapsed


def full_ticks_per_s(cfg: dict, driver: str) -> float:
    from stack.runner import run_experiment
    cfg = copy.deepcopy(cfg)
    cfg["driver"] = {"name": driver, "options": {}}
    summary = run_experiment(cfg, trials=1)
    ticks = sum(t["ticks"] for t in summary["trials"])
    return ticks / sum(t["wall_s"] for t in summary["trials"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--full", action="store_true", help="also time whole control ticks (trial runner)")
    args = parser.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_simulation.yaml")
    robot = cfg["robot"]
    can_rates, sim_rates = [], []
    for run in range(args.runs):
        can_rates.append(cycles_per_s(create_can(robot, channel=f"bench-{os.getpid()}-{run}"), args.ticks, run))
        sim_rates.append(cycles_per_s(create_sim(robot), args.ticks, run))
    can_median, sim_median = statistics.median(can_rates), statistics.median(sim_rates)
    load = cyclic_load(robot["joints"], robot["period_s"], 1_000_000)
    print(f"machine: {os.cpu_count()} cores; {args.runs} runs x {args.ticks} ticks")
    print(f"lockstep CAN read+write : median {can_median:9.0f} ticks/s  "
          f"(runs: {', '.join(f'{r:.0f}' for r in can_rates)})  target >= 5000")
    print(f"SimServoIO read+write   : median {sim_median:9.0f} ticks/s")
    print(f"ratio CAN / sim         : {can_median / sim_median:.3f}  "
          f"({1e6 / can_median:.1f} us vs {1e6 / sim_median:.1f} us per tick)")
    print(load.describe())
    if args.full:
        print(f"full control tick, can  : {full_ticks_per_s(cfg, 'can'):9.0f} ticks/s (trial runner, lockstep)")
        print(f"full control tick, sim  : {full_ticks_per_s(cfg, 'sim'):9.0f} ticks/s")
    return 0 if can_median >= 5000 else 1


if __name__ == "__main__":
    sys.exit(main())
