"""Benchmark: the real-time 1 kHz loop on the simulated backend, against an empty paced loop.

The full control tick (learning on) and an empty loop are paced by the same ``DeadlinePacer`` in
alternating blocks of ``--block`` seconds (``--seconds`` of each in all), so both see the same
host conditions; the machine's own stalls (here: one of 1-3 ms every 5.12 s, in both loops) fall
on both.  Prints, for both (``stack.pacing``): the lateness **at wake** p50 / p99 / max (when
``time.sleep`` returned, before the spin to the deadline: the operating system's wake-up latency),
the lateness after the spin (near zero whenever the spin margin suffices, so never the real-time
figure alone), the compute time of the control tick (read to write) p50 / p99 / max, and the
overruns (ticks started more than one period after their deadline).  The targets (DESIGN.md):
overruns no more than twice those of the empty loop; the compute p99 well inside the period.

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
    wake = {"empty": [], "control": []}
    compute: list[np.ndarray] = []
    t_traj = 0
    for _ in range(blocks):
        empty = DeadlinePacer(period, block)
        gc.disable()
        empty.start()
        for _ in range(block):
            empty.wait()
        gc.enable()
        late["empty"].append(empty.lateness_s.copy())
        wake["empty"].append(empty.wake_lateness_s.copy())
        pos, vel, _ = traj.sample((t_traj + np.arange(block)) * period)
        t_traj += block
        pacer = DeadlinePacer(period, block)
        seg = loop.run_segment(pos, vel, nn_output=True, learning=True, pacer=pacer)
        if seg.fault is not None:
            raise SystemExit(f"run faulted: {seg.fault}")
        late["control"].append(pacer.lateness_s.copy())
        wake["control"].append(pacer.wake_lateness_s.copy())
        compute.append(pacer.compute_s.copy())
    io.close()
    res = {k: lateness_figures(np.concatenate(late[k]), period, wake_lateness_s=np.concatenate(wake[k]),
                               compute_s=np.concatenate(compute) if k == "control" else None)
           for k in late}
    if args.json:
        print(json.dumps(res, indent=1))
    print("(the machine is shared: other jobs run beside this one; both loops see the same conditions)")
    for name, key in (("empty paced loop", "empty"), ("control loop (learning on)", "control")):
        r = res[key]
        line = (f"{name:28s} {r['ticks']:>7} ticks  lateness at wake p50 {r['wake_lateness_p50_us']:6.1f} "
                f"p99 {r['wake_lateness_p99_us']:7.1f} max {r['wake_lateness_max_us']:8.1f} us | after spin "
                f"p99 {r['lateness_p99_us']:6.1f} us | overruns {r['overruns']}")
        if key == "control":
            line += (f" | compute p50 {r['compute_p50_us']:6.1f} p99 {r['compute_p99_us']:6.1f} "
                     f"max {r['compute_max_us']:8.1f} us")
        print(line)
    ok_over = res["control"]["overruns"] <= 2 * res["empty"]["overruns"] or res["control"]["overruns"] == 0
    ok_compute = res["control"]["compute_p99_us"] < 0.5 * period * 1e6
    print(f"overruns <= 2x the empty loop's ({res['control']['overruns']} vs {res['empty']['overruns']}): "
          f"{'met' if ok_over else 'NOT met'}; compute p99 < half the period: {'met' if ok_compute else 'NOT met'}"
          + ("; WARNING: overruns above 0.1 % of the ticks" if res["control"]["overrun_warning"] else ""))


if __name__ == "__main__":
    main()
