"""Does the live view disturb the paced loop?  Lateness p99 with and without it, same run.

    python tools/bench_live.py [--seconds 10] [--rounds 3]

Each round runs the paper simulation paced at 1 kHz (``--realtime``) for ``--seconds``, once
without the view and once with it (``stack.live``: the ring written every tick, the view's
process serving it, and a client process polling ``data.json`` five times a second as the page
does), in alternating order.  Reported: the wake-up lateness p50/p99 and overruns of every run,
the medians per mode and the ratio of the p99 medians (with / without).  Target: ≤ 1.10.
Timing on a shared machine is noisy: read the ratio, and say how loaded the machine was.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

POLLER = """
import sys, time, urllib.request
url = sys.argv[1] + "data.json?window=4&points=600"
while True:
    try:
        urllib.request.urlopen(url, timeout=2).read()
    except Exception:
        pass
    time.sleep(0.2)
"""


def one_run(seconds: int, live: bool) -> dict:
    from stack.config import load_config
    from stack.runner import build_runner, execute

    cfg = load_config("paper_simulation", ["output.figures=false", "output.timeseries=false",
                                           "trials.lead_in_periods=0", "trajectory.period_s=1.0",
                                           "trajectory.amplitude_deg=[5, 4]"])
    runner = build_runner(cfg, realtime=True)
    view = poller = None
    if live:
        from stack.live import attach
        view = attach(runner)
        poller = subprocess.Popen([sys.executable, "-c", POLLER, view.url])
    try:
        summary = execute(runner, seconds - 1)
    finally:
        if poller is not None:
            poller.terminate()
            poller.wait()
        if view is not None:
            view.close()
    return summary["realtime_run"]


def tap_cost(ticks: int = 20000) -> tuple[float, float]:
    """Simulated-time tick rate without and with the ring tap (CPU cost only, no pacing), ticks/s,
    both on the per-call tick (a tap turns the fused segment kernel off, as a pacer does)."""
    import time
    from stack.config import load_config
    from stack.live.ring import Ring
    from stack.live.session import Tap
    from stack.runner import build_runner
    import numpy as np

    cfg = load_config("paper_simulation", ["output.figures=false", "trials.lead_in_periods=0"])
    rates = {False: [], True: []}
    for rep in range(3):
        for tapped in (False, True):
            runner = build_runner(cfg)
            runner.loop.fuse = False          # a tap needs the per-call tick: compare like with like
            ring = Ring.create(runner.loop.n, 8192) if tapped else None
            if ring is not None:
                runner.loop.tap = Tap(ring, runner)
            runner.loop.start()
            t = np.arange(ticks) * runner.period_s
            pos, vel, _ = runner.traj.sample(t)
            t0 = time.perf_counter()
            runner.loop.run_segment(pos, vel, nn_output=True, learning=True)
            rates[tapped].append(ticks / (time.perf_counter() - t0))
            runner.io.disable()
            runner.io.close()
            if ring is not None:
                ring.close()
    return statistics.median(rates[False][1:]), statistics.median(rates[True][1:])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    runs: dict[bool, list[dict]] = {False: [], True: []}
    load0 = os.getloadavg()[0]
    bare, tapped = tap_cost()
    print(f"tick rate in simulated time: {bare:,.0f} ticks/s without the tap, {tapped:,.0f} with it "
          f"(cost of the tap: {100 * (bare / tapped - 1):.1f} % of a tick)", flush=True)
    one_run(2, True)                                  # warm-up: compile, start-up, page cache
    for r in range(args.rounds):
        for live in ((False, True) if r % 2 == 0 else (True, False)):
            rt = one_run(args.seconds, live)
            runs[live].append(rt)
            print(f"round {r} {'with' if live else 'without'} view: p50 {rt['lateness_p50_us']:8.1f} µs  "
                  f"p99 {rt['lateness_p99_us']:9.1f} µs  max {rt['lateness_max_us']:9.1f} µs  "
                  f"overruns {rt['overruns']}/{rt['ticks']}", flush=True)
    med = {k: statistics.median(r["lateness_p99_us"] for r in v) for k, v in runs.items()}
    over = {k: statistics.median(r["overruns"] for r in v) for k, v in runs.items()}
    ratio = med[True] / med[False] if med[False] > 0 else float("inf")
    print(f"median p99 without view {med[False]:.1f} µs, with view {med[True]:.1f} µs: ratio {ratio:.3f} "
          f"(target <= 1.10); median overruns {over[False]:.0f} vs {over[True]:.0f}; "
          f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
