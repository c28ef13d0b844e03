"""Benchmark: the real-time 1 kHz loop on the simulated backend, against an empty paced loop.

The full control tick (learning on) and an empty loop are paced by the same ``DeadlinePacer`` in
alternating blocks of ``--block`` seconds (``--seconds`` of each in all), so both see the same
host conditions; the machine's own stalls (here: one of 1-3 ms every 5.12 s, in both loops) fall
on both.  Prints lateness p50 / p99 / max and overruns (``stack.pacing.lateness_figures``:
wake-ups more than one period late) for both; the targets (DESIGN.md) are p99 lateness <= 100 µs
and overruns no more than twice those of the empty loop.

    python tools/bench_realtime.py [--seconds 60] [--block 5]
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
from stack.pacing import DeadlinePacer, lateness_figures
from stack.runner import lead_in
from stack.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="of each loop, in all")
    ap.add_argument("--block", type=float, default=5.0, help="seconds per alternating block")
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_simulation.yaml"))
    ap.add_argument("--json", action="store_true", help="print the raw figures as JSON")
    args = ap.parse_args()
    cfg = load_config(args.config, ["trials.lead_in_periods=0"])
    period = cfg["robot"]["period_s"]
    block = int(args.block / period)
    blocks = max(1, int(round(args.seconds / args.block)))
    io = SimServoIO(cfg["robot"])
    loop = ControlLoop(cfg, io)
    loop.warm_up()
    theta0 = loop.start()
    traj = Trajectory(cfg["trajectory"])
    lead = int(traj.period_s / period)       # the runner's PD-only lead-in, unpaced: warms up too
    loop.run_segment(*lead_in(traj, theta0, lead, period), nn_output=False, learning=False)
    late = {"empty": [], "control": []}
    t_traj = 0
    for _ in range(blocks):
        empty = DeadlinePacer(period, block)
        gc.disable()
        empty.start()
        for _ in range(block):
            empty.wait()
        gc.enable()
        late["empty"].append(empty.lateness_s.copy())
        pos, vel, _ = traj.sample((t_traj + np.arange(block)) * period)
        t_traj += block
        pacer = DeadlinePacer(period, block)
        seg = loop.run_segment(pos, vel, nn_output=True, learning=True, pacer=pacer)
        if seg.fault is not None:
            raise SystemExit(f"run faulted: {seg.fault}")
        late["control"].append(pacer.lateness_s.copy())
    io.close()
    res = {k: lateness_figures(np.concatenate(v), period) for k, v in late.items()}
    if args.json:
        print(json.dumps(res, indent=1))
    for name, key in (("empty paced loop", "empty"), ("control loop (learning on)", "control")):
        r = res[key]
        print(f"{name:28s} {r['ticks']:>7} ticks  lateness p50 {r['lateness_p50_us']:6.1f} us  "
              f"p99 {r['lateness_p99_us']:7.1f} us  max {r['lateness_max_us']:8.1f} us  overruns {r['overruns']}")
    ok_p99 = res["control"]["lateness_p99_us"] <= 100.0
    ok_over = res["control"]["overruns"] <= 2 * res["empty"]["overruns"] or res["control"]["overruns"] == 0
    print(f"p99 <= 100 us: {'met' if ok_p99 else 'NOT met'}; overruns <= 2x the empty loop's "
          f"({res['control']['overruns']} vs {res['empty']['overruns']}): {'met' if ok_over else 'NOT met'}")


if __name__ == "__main__":
    main()
