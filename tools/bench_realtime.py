"""Benchmark: the real-time 1 kHz loop, on the simulated backend or over CAN, against an empty paced loop.

The full control tick (learning on) and an empty loop are paced by the same ``DeadlinePacer`` in
alternating blocks of ``--block`` seconds (``--seconds`` of each in all), so both see the same
host conditions; the machine's own stalls fall on both.  Before each control block the servo is
enabled and led in from where it stands (one trajectory period, paced, not measured); after it,
disabled, so the empty block runs with the servo off (over CAN: the drive DISABLED, its watchdog
not running).

``--driver can`` runs the tick over the CAN driver on python-can's ``virtual`` bus
(``configs/virtual.yaml``) with ``realtime`` on, as ``servostack run --realtime`` does: the simulated
drive runs **on its own thread on the wall clock** (its heartbeats and command watchdog on the wall
clock, its physics one period per SYNC received), so a FEEDBACK frame can really be lost or late:
the driver's ``frames_lost`` and ``frames_late`` over the measured ticks are reported.

Prints, for both loops (``stack.pacing``): the lateness **at wake** p50 / p99 / max (when
``time.sleep`` returned, before the spin to the deadline: the operating system's wake-up latency),
the lateness after the spin (near zero whenever the spin margin suffices, so never the real-time
figure alone), the compute time of the control tick (read to write) p50 / p99 / max, and the
overruns (ticks started more than one period after their deadline), with a warning above 0.1 % of
the ticks.  The targets (DESIGN.md): overruns no more than twice those of the empty loop; the
compute p99 well inside the period.

    python tools/bench_realtime.py [--driver sim|can] [--seconds 60] [--block 5] [--markdown FILE]
"""
from __future__ import annotations

import argparse
import gc
import json
import os
from pathlib import Path

import numpy as np

from stack.config import load_config
from stack.loop import ControlLoop
from stack.pacing import OVERRUN_WARN_FRACTION, DeadlinePacer, lateness_figures
from stack.runner import lead_in
from stack.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"sim": ROOT / "configs" / "paper_simulation.yaml", "can": ROOT / "configs" / "virtual.yaml"}
FRAME_COUNTERS = ("frames_lost", "frames_late", "frames_duplicate", "frames_stale_reply")


def make_io(driver: str, cfg: dict, watchdog_s: float | None = None):
    robot = cfg["robot"]
    if driver == "sim":
        from drivers.sim import SimServoIO
        return SimServoIO(robot)
    import drivers.can
    options = {**cfg["driver"]["options"], "realtime": True,        # what `servostack run --realtime` sets
               "channel": f"bench-realtime-{os.getpid()}"}
    if watchdog_s is not None:          # a loaded machine stalls the process for tens of ms
        options.update(watchdog_s=watchdog_s, watchdog_max_s=max(watchdog_s, options["watchdog_max_s"]))
    return drivers.can.create(robot, **options)


def measure(driver: str, seconds: float, block_s: float, config: str | None = None,
            watchdog_s: float | None = None) -> dict:
    cfg = load_config(config or CONFIGS[driver], ["trials.lead_in_periods=0"])
    period = cfg["robot"]["period_s"]
    block = int(round(block_s / period))
    blocks = max(1, int(round(seconds / block_s)))
    io = make_io(driver, cfg, watchdog_s)
    loop = ControlLoop(cfg, io)
    loop.warm_up()
    traj = Trajectory(cfg["trajectory"])
    lead = int(round(traj.period_s / period))       # one trajectory period, as the runner's lead-in
    late = {"empty": [], "control": []}
    wake = {"empty": [], "control": []}
    compute: list[np.ndarray] = []
    frames = dict.fromkeys(FRAME_COUNTERS, 0)
    own_thread = False
    faults: list[str] = []                 # a faulted block is reset and the next one goes on
    t_traj = 0
    io.open()
    try:
        for _ in range(blocks):
            empty = DeadlinePacer(period, block)
            gc.disable()
            empty.start()
            for _ in range(block):
                empty.wait()
            gc.enable()
            late["empty"].append(empty.lateness_s.copy())
            wake["empty"].append(empty.wake_lateness_s.copy())
            if faults:                                  # after a faulted block: the explicit reset
                loop.reset_fault()
                loop.unfreeze_learning()
            theta0 = loop.enable()
            own_thread = own_thread or getattr(io, "_drive_thread", None) is not None
            pos, vel = lead_in(_shifted(traj, t_traj * period), theta0, lead, period)
            seg = loop.run_segment(pos, vel, nn_output=False, learning=False,       # paced, not measured
                                   pacer=DeadlinePacer(period, lead))
            pos, vel, _ = traj.sample((t_traj + np.arange(block)) * period)
            t_traj += block
            if seg.fault is not None:
                faults.append(f"lead-in: {seg.fault}")
                io.disable()
                continue
            before = _frame_counts(io)
            pacer = DeadlinePacer(period, block)
            seg = loop.run_segment(pos, vel, nn_output=True, learning=True, pacer=pacer)
            if seg.fault is not None:
                faults.append(f"after {pacer.count} ticks: {seg.fault}")
            after = _frame_counts(io)
            for key in frames:
                frames[key] += after[key] - before[key]
            io.disable()
            done = min(pacer.count, block)
            late["control"].append(pacer.lateness_s[:done].copy())
            wake["control"].append(pacer.wake_lateness_s[:done].copy())
            compute.append(pacer.compute_s[:done].copy())
    finally:
        io.disable()
        io.close()
    if not late["control"]:
        raise SystemExit("every block faulted: " + "; ".join(faults))
    res = {k: lateness_figures(np.concatenate(late[k]), period, wake_lateness_s=np.concatenate(wake[k]),
                               compute_s=np.concatenate(compute) if k == "control" else None)
           for k in late}
    res["driver"] = driver
    res["faults"] = faults
    res["watchdog_s"] = getattr(io, "options", {}).get("watchdog_s")
    res["drive_on_own_thread"] = own_thread
    res["frames"] = frames if driver == "can" else None
    res["seconds_each"] = blocks * block * period
    res["period_us"] = period * 1e6
    return res


class _shifted:
    """The trajectory sampled from ``t0`` on (the lead-in's target is where the block starts)."""

    def __init__(self, traj: Trajectory, t0: float) -> None:
        self.traj, self.t0 = traj, t0

    def sample(self, t):
        return self.traj.sample(np.asarray(t) + self.t0)


def _frame_counts(io) -> dict:
    counters = getattr(io, "counters", {})
    return {key: int(counters.get(key, 0)) for key in FRAME_COUNTERS}


def table(res: dict) -> str:
    """The figures as a Markdown table (µs)."""
    rows = ["| loop | ticks | lateness at wake p50 / p99 / max [µs] | after spin p99 [µs] "
            "| compute (read to write) p50 / p99 / max [µs] | overruns | frames lost / late |",
            "|---|---:|---|---:|---|---:|---|"]
    for name, key in (("empty paced loop", "empty"), (f"control tick, learning on ({res['driver']})", "control")):
        r = res[key]
        compute = (f"{r['compute_p50_us']:.1f} / {r['compute_p99_us']:.1f} / {r['compute_max_us']:.1f}"
                   if key == "control" else "-")
        frames = (f"{res['frames']['frames_lost']} / {res['frames']['frames_late']}"
                  if key == "control" and res["frames"] is not None else "-")
        rows.append(f"| {name} | {r['ticks']} | {r['wake_lateness_p50_us']:.1f} / {r['wake_lateness_p99_us']:.1f} / "
                    f"{r['wake_lateness_max_us']:.1f} | {r['lateness_p99_us']:.1f} | {compute} | "
                    f"{r['overruns']} ({100 * r['overrun_fraction']:.3f} %) | {frames} |")
    return "\n".join(rows)


def verdict(res: dict) -> str:
    c, e = res["control"], res["empty"]
    ok_over = c["overruns"] <= 2 * e["overruns"] or c["overruns"] == 0
    ok_compute = c["compute_p99_us"] < 0.5 * float(res.get("period_us", 1000.0))
    line = (f"overruns <= 2x the empty loop's ({c['overruns']} vs {e['overruns']}): {'met' if ok_over else 'NOT met'}; "
            f"compute p99 < half the period: {'met' if ok_compute else 'NOT met'}")
    if c["overrun_warning"]:
        line += f"; WARNING: overruns above {100 * OVERRUN_WARN_FRACTION:g} % of the ticks"
    if res["faults"]:
        line += f"; {len(res['faults'])} block(s) FAULTED (reset, next block): {'; '.join(res['faults'][:3])}"
    if res["driver"] == "can":
        line += (f"; the simulated drive ran on its own thread on the wall clock, command watchdog "
                 f"{res['watchdog_s']:g} s" if res["drive_on_own_thread"]
                 else "; WARNING: the simulated drive did NOT run on its own thread")
    return line


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--driver", choices=sorted(CONFIGS), default="sim")
    ap.add_argument("--seconds", type=float, default=60.0, help="of each loop, in all")
    ap.add_argument("--block", type=float, default=5.0, help="seconds per alternating block")
    ap.add_argument("--config", help="default: configs/paper_simulation.yaml (sim) or configs/virtual.yaml (can)")
    ap.add_argument("--watchdog-s", type=float, help="CAN: the drive's command watchdog (default: the config's)")
    ap.add_argument("--json", action="store_true", help="print the raw figures as JSON")
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    args = ap.parse_args(argv)
    res = measure(args.driver, args.seconds, args.block, args.config, args.watchdog_s)
    if args.json:
        print(json.dumps(res, indent=1))
    text = (f"{table(res)}\n\n{res['seconds_each']:g} s of each loop at 1 kHz in alternating {args.block:g} s blocks "
            f"(the machine is shared: other jobs run beside this one; both loops see the same conditions). "
            f"{verdict(res)}.")
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
