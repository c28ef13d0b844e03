"""Benchmark: the batch engine's robot-ticks/s, on 1 and 2 threads, beside the single-robot paths.

B robots of the paper's simulation (``configs/paper_simulation.yaml``, gains and network seeds
varied per robot) track the trajectory with the network's output and learning on, all in one
compiled call per segment (``stack.batch``): on the lanes kernel (``stack.batch.lanes``, the robots
side by side in SIMD lanes, the default), and robot after robot (``run_batch``, each robot the
single robot's compiled code) for the ratio.  In the same run it measures the single-robot paths
on the same config: the per-call tick (``ControlLoop.run_segment`` with ``fuse = False``: a dozen
compiled calls and the ServoIO methods per tick) and the fused tick (the batch kernel for one
robot), and the reference of ``tools/bench_tick.py``, a bare pure-Python 2-link PD + RK4 loop.
Medians of ``--repeats``; the machine is shared, so read the ratios; the CPU seconds the process
got (all threads) say what the same work costs on cores nobody else uses.

    python tools/bench_batch.py [--robots 256] [--ticks 2000] [--repeats 3] [--threads 1,2]
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from drivers.sim import create
from stack.batch import engine
from stack.batch.engine import run_segments
from stack.config import load_config, load_raw
from stack.loop import ControlLoop
from stack.trajectory import Trajectory

from bench_tick import bare_loop   # tools/ (the script's folder) is on sys.path

ROOT = Path(__file__).resolve().parents[1]
TARGET = 2_000_000


def _loops(path: str, robots: int, sets: list[str]) -> list[ControlLoop]:
    raw = load_raw(path)
    loops = []
    for i in range(robots):
        cfg = load_config(path, sets + [f"controller.pid.kp=[{0.5 + 0.2 * (i % 5) / 4}, 0.1]",
                                        f"controller.network.seed={i}"], raw=raw)
        loops.append(ControlLoop(cfg, create(robot=cfg["robot"], **cfg["driver"]["options"])))
    return loops


def _rows(loop: ControlLoop, cfg: dict, ticks: int) -> tuple:
    pos, vel, acc = Trajectory(cfg["trajectory"]).sample(np.arange(ticks) * loop.period_s)
    acc, vel_cmp = loop.segment_rows(vel, acc)
    return pos, vel, vel_cmp, acc, True, True


def batch_rate(path: str, robots: int, ticks: int, sets: list[str]) -> tuple[float, float]:
    """robot-ticks/s of one batched segment, learning on (fresh robots each time), per wall
    second and per CPU second of this process (all its threads)."""
    cfg = load_config(path, sets)
    loops = _loops(path, robots, sets)
    for L in loops:
        L.start()
    rows = [_rows(L, cfg, ticks) for L in loops]
    t0, c0 = time.perf_counter(), time.process_time()
    segs = run_segments(loops, rows, record=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    done = sum(s.ticks for s in segs)
    faults = [s.fault for s in segs if s.fault is not None]
    if faults:
        raise SystemExit(f"benchmark robots faulted: {faults[0]} ({len(faults)} of {robots})")
    return done / wall, done / cpu


def single_rate(path: str, ticks: int, sets: list[str], fuse: bool) -> float:
    """ticks/s of one robot's segment, learning on: per-call (fuse False) or fused."""
    cfg = load_config(path, sets)
    loop = ControlLoop(cfg, create(robot=cfg["robot"], **cfg["driver"]["options"]))
    loop.fuse = fuse
    loop.start()
    pos, vel, _vc, acc, _o, _l = _rows(loop, cfg, ticks)
    seg = loop.run_segment(pos, vel, nn_output=True, learning=True, acc_d=acc)
    if seg.fault is not None:
        raise SystemExit(f"benchmark run faulted: {seg.fault}")
    return seg.ticks / seg.wall_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_simulation.yaml"))
    ap.add_argument("--robots", type=int, default=256)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    threads = [int(t) for t in args.threads.split(",")]
    batch_rate(args.config, 2, 50, args.set)                      # compile / load the kernels
    single_rate(args.config, 50, args.set, True)
    bare_loop(2000)
    bare = statistics.median(bare_loop(args.ticks * 5) for _ in range(args.repeats))
    per_call = statistics.median(single_rate(args.config, args.ticks, args.set, False) for _ in range(args.repeats))
    fused = statistics.median(single_rate(args.config, args.ticks, args.set, True) for _ in range(args.repeats))
    print(f"machine: {numba.config.NUMBA_NUM_THREADS} cores (shared with other sessions: read the ratios)")
    print(f"reference, bare pure-Python 2-link PD + RK4 loop: median {bare:,.0f} ticks/s")
    print(f"single robot, per-call tick: median {per_call:,.0f} ticks/s ({per_call / bare:.2f}x bare)")
    print(f"single robot, fused tick:    median {fused:,.0f} ticks/s ({fused / per_call:.1f}x per-call, {fused / bare:.2f}x bare)")
    rates, cpu_rates = {}, {}
    for t in threads:
        numba.set_num_threads(min(t, numba.config.NUMBA_NUM_THREADS))
        runs = [batch_rate(args.config, args.robots, args.ticks, args.set) for _ in range(args.repeats)]
        rates[t] = statistics.median(r[0] for r in runs)
        cpu_rates[t] = statistics.median(r[1] for r in runs)
        print(f"batch of {args.robots}, {t} thread(s): median {rates[t]:,.0f} robot-ticks/s "
              f"= {rates[t] / per_call:.1f}x per-call single, {rates[t] / fused:.2f}x fused single, "
              f"{rates[t] / bare:.1f}x bare; {cpu_rates[t]:,.0f} robot-ticks per CPU-second")
    if len(rates) > 1:
        lo, hi = min(rates), max(rates)
        print(f"scaling {lo} -> {hi} threads: {rates[hi] / rates[lo]:.2f}x")
    engine.LANES = False
    batch_rate(args.config, 2, 50, args.set)
    outer = statistics.median(batch_rate(args.config, args.robots, args.ticks, args.set)[0]
                              for _ in range(args.repeats))
    engine.LANES = True
    print(f"batch of {args.robots}, {max(threads)} thread(s), robot after robot (run_batch, no lanes): median "
          f"{outer:,.0f} robot-ticks/s; the lanes kernel is {rates[max(threads)] / outer:.2f}x that")
    best = max(rates.values())
    print(f"target >= {TARGET:,} robot-ticks/s: {'met' if best >= TARGET else 'NOT met'} (best {best:,.0f}); "
          f"CPU-bound on {numba.config.NUMBA_NUM_THREADS} idle cores it would be about "
          f"{max(cpu_rates.values()) * numba.config.NUMBA_NUM_THREADS:,.0f}")


if __name__ == "__main__":
    main()
