"""Benchmark: the real-time 1 kHz loop on the simulated backend, against an empty paced loop.

Runs, in the same process and one after the other, (1) an empty loop paced by the same
``DeadlinePacer`` and (2) the full control tick (learning on) paced at the robot's period, each for
``--seconds``.  Prints lateness p50 / p99 / max and overruns for both; the targets (DESIGN.md) are
p99 lateness <= 100 µs and overruns no more than twice those of the empty loop.

    python tools/bench_realtime.py [--seconds 60]
"""
from __future__ import annotations

import argparse
import gc
import json
from pathlib import Path

import numpy as np

from drivers.sim import SimServoIO
from stack.config import load_config
from stack.loop import ControlLoop
from stack.pacing import DeadlinePacer
from stack.runner import lead_in
from stack.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]


def empty_loop(period_s: float, ticks: int) -> dict:
    pacer = DeadlinePacer(period_s, ticks)
    gc.collect()
    gc.disable()
    pacer.start()
    for _ in range(ticks):
        pacer.wait()
    gc.enable()
    return pacer.report()


def control_loop(cfg: dict, ticks: int) -> dict:
    io = SimServoIO(cfg["robot"])
    loop = ControlLoop(cfg, io)
    theta0 = loop.start()
    traj = Trajectory(cfg["trajectory"])
    pos, vel, _ = traj.sample(np.arange(ticks) * loop.period_s)
    # warm up (JIT, caches) outside the measured segment: the runner's PD-only lead-in
    lead = int(traj.period_s / loop.period_s)
    loop.run_segment(*lead_in(traj, theta0, lead, loop.period_s), nn_output=False, learning=False)
    seg = loop.run_segment(pos, vel, nn_output=True, learning=True, pacer=DeadlinePacer(loop.period_s, ticks))
    io.close()
    if seg.fault is not None:
        raise SystemExit(f"run faulted: {seg.fault}")
    return seg.pacing


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_simulation.yaml"))
    ap.add_argument("--json", action="store_true", help="print the raw reports as JSON")
    args = ap.parse_args()
    cfg = load_config(args.config, ["trials.lead_in_periods=0"])
    period = cfg["robot"]["period_s"]
    ticks = int(args.seconds / period)
    empty = empty_loop(period, ticks)
    full = control_loop(cfg, ticks)
    if args.json:
        print(json.dumps({"empty": empty, "control": full}, indent=1))
    for name, r in (("empty paced loop", empty), ("control loop (learning on)", full)):
        print(f"{name:28s} {r['ticks']:>7} ticks  lateness p50 {r['lateness_p50_us']:6.1f} us  "
              f"p99 {r['lateness_p99_us']:7.1f} us  max {r['lateness_max_us']:8.1f} us  overruns {r['overruns']}")
    ok_p99 = full["lateness_p99_us"] <= 100.0
    ok_over = full["overruns"] <= 2 * max(empty["overruns"], 0) or full["overruns"] == 0
    print(f"p99 <= 100 us: {'met' if ok_p99 else 'NOT met'}; overruns <= 2x empty loop's "
          f"({full['overruns']} vs {empty['overruns']}): {'met' if ok_over else 'NOT met'}")


if __name__ == "__main__":
    main()
