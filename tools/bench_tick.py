"""Benchmark: the full control tick on the in-process simulated backend, with a per-stage breakdown.

Measures ticks/s of ``ControlLoop.run_segment`` with learning on (plant, encoder, estimator, PID,
network forward + learning, dead zone, safety, recording), as the median of several repeats: the
fused tick (the batch kernel of ``stack.batch`` for one robot: one compiled call a segment) and
the per-call tick (``loop.fuse = False``: the ServoIO methods and a dozen kernels a tick, with the
cost of each stage called on its own in a tight loop), beside the reference measured in the same
run: a bare hand-written pure-Python 2-link PD + RK4 loop (target: fused >= 1.0x of it).  Timing on shared machines is noisy:
read the medians and the ratios, not single numbers.

    python tools/bench_tick.py [--ticks 200000] [--repeats 5] [--config configs/paper_simulation.yaml]
                               [--six-axis configs/puma560.yaml | --six-axis none]

With Pinocchio installed (servostack[urdf]) it also measures the 6-axis URDF robot (the PUMA 560 of
``configs/puma560.yaml``): its full tick with the plant on the compiled serial-chain kernels
(parameters read by Pinocchio; target >= 10,000 ticks/s), fused and per-call, and with every plant RK4 stage calling
Pinocchio's ABA from Python (``robot.model.dynamics: pinocchio``), side by side.
"""
from __future__ import annotations

import argparse
import gc
import math
import statistics
import time
from pathlib import Path

import numpy as np

from drivers.sim import SimServoIO, create
from stack.config import load_config
from stack.loop import ControlLoop, record_row, tick_inputs
from stack.safety import check_state, clip_voltage, limit_outputs
from stack.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]


def _servo(cfg: dict) -> SimServoIO:
    return create(robot=cfg["robot"], **cfg["driver"]["options"])


def bare_loop(ticks: int, period_s: float = 0.001) -> float:
    """The reference: a bare hand-written pure-Python 2-link PD + RK4 loop (the AdeptOne's M(θ),
    Coriolis and viscous terms, PD on errors in degrees, one RK4 step a tick); returns ticks/s."""
    a1, a2, a3, k1, k2, b1, b2 = 7.61, 1.27, 1.62, 15.0, 5.0, 2.0, 0.5
    kp1, kp2, kv1, kv2 = 0.6, 0.1, 0.8, 0.3
    amp1, amp2, w = math.radians(45.0), math.radians(30.0), 2.0 * math.pi / 2.0
    deg = 180.0 / math.pi

    def deriv(q1: float, q2: float, w1: float, w2: float, t1: float, t2: float) -> tuple:
        c2, s2 = math.cos(q2), math.sin(q2)
        m11, m12, m22 = a1 + 2.0 * a3 * c2, a2 + a3 * c2, a2
        r1 = t1 + a3 * s2 * (2.0 * w1 * w2 + w2 * w2) - b1 * w1
        r2 = t2 - a3 * s2 * w1 * w1 - b2 * w2
        det = m11 * m22 - m12 * m12
        return w1, w2, (m22 * r1 - m12 * r2) / det, (-m12 * r1 + m11 * r2) / det

    q1 = q2 = w1 = w2 = 0.0
    h = period_s
    t0 = time.perf_counter()
    for k in range(ticks):
        t = k * h
        s, c = math.sin(w * t), math.cos(w * t)
        u1 = kp1 * (amp1 * s - q1) * deg + kv1 * (amp1 * w * c - w1) * deg
        u2 = kp2 * (amp2 * s - q2) * deg + kv2 * (amp2 * w * c - w2) * deg
        u1 = max(-10.0, min(10.0, u1))
        u2 = max(-10.0, min(10.0, u2))
        t1, t2 = k1 * u1, k2 * u2
        d1 = deriv(q1, q2, w1, w2, t1, t2)
        d2 = deriv(q1 + 0.5 * h * d1[0], q2 + 0.5 * h * d1[1], w1 + 0.5 * h * d1[2], w2 + 0.5 * h * d1[3], t1, t2)
        d3 = deriv(q1 + 0.5 * h * d2[0], q2 + 0.5 * h * d2[1], w1 + 0.5 * h * d2[2], w2 + 0.5 * h * d2[3], t1, t2)
        d4 = deriv(q1 + h * d3[0], q2 + h * d3[1], w1 + h * d3[2], w2 + h * d3[3], t1, t2)
        q1 += h / 6.0 * (d1[0] + 2.0 * d2[0] + 2.0 * d3[0] + d4[0])
        q2 += h / 6.0 * (d1[1] + 2.0 * d2[1] + 2.0 * d3[1] + d4[1])
        w1 += h / 6.0 * (d1[2] + 2.0 * d2[2] + 2.0 * d3[2] + d4[2])
        w2 += h / 6.0 * (d1[3] + 2.0 * d2[3] + 2.0 * d3[3] + d4[3])
    return ticks / (time.perf_counter() - t0)


def full_tick(cfg: dict, ticks: int, fuse: bool = True) -> float:
    """ticks/s of ``ControlLoop.run_segment``, learning on: the fused tick (one compiled call a
    segment, where the loop allows it) or, ``fuse=False``, the per-call tick."""
    io = _servo(cfg)
    loop = ControlLoop(cfg, io)
    loop.fuse = fuse
    loop.start()
    traj = Trajectory(cfg["trajectory"])
    pos, vel, _ = traj.sample(np.arange(ticks) * loop.period_s)
    gc.collect()
    seg = loop.run_segment(pos, vel, nn_output=True, learning=True)
    io.close()
    if seg.fault is not None:
        raise SystemExit(f"benchmark run faulted: {seg.fault}")
    return seg.ticks / seg.wall_s


def stages(cfg: dict, calls: int) -> dict[str, float]:
    """µs per call of each stage of the tick, called on its own."""
    io = _servo(cfg)
    loop = ControlLoop(cfg, io)
    loop.start()
    n = loop.n
    pos = np.full((1, n), 0.1)
    vel = np.full((1, n), 0.2)
    fb = io.read()
    theta = loop.encoder.update(fb.counts)
    v = loop.estimator.update(theta, loop.period_s)
    qd, ad, e, sup, ctl = loop.qd, loop.ad, loop.e, loop.safety, loop.controller
    rec = np.zeros((1, 1 + 7 * n))
    u = np.full(n, 0.5)
    work = {
        "read (sim)": lambda: io.read(),
        "write (sim: D/A + plant RK4)": lambda: io.write(u),
        "encoder decode": lambda: loop.encoder.update(fb.counts),
        "velocity estimate": lambda: loop.estimator.update(theta, loop.period_s),
        "desired row + errors": lambda: tick_inputs(0, pos, vel, vel, pos, theta, v, qd, ad, e),
        f"controller.command ({ctl.kind}: PID + u_n)": lambda: ctl.command(0, theta, v, loop.period_s, True),
        f"controller.adapt ({ctl.kind}: learning)": lambda: ctl.adapt(0, theta, v, loop.period_s),
        "safety checks": lambda: check_state(theta, v, e[:n], qd[n:], loop.pid.output, loop.u_n,
                                             sup.limits, sup.where),
        "budget + dead zone + limit": lambda: (limit_outputs(loop.pid.output, loop.u_n, True, sup.nn_budget,
                                                             loop.u_sum),
                                               loop.deadzone.apply(loop.u_sum, loop.u),
                                               clip_voltage(loop.u, sup.volt_limit)),
        "record": lambda: record_row(rec, 0, 0.0, qd, theta, v, loop.pid.output, loop.u_n, loop.u),
    }
    out = {}
    for name, fn in work.items():
        fn()
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out[name] = (time.perf_counter() - t0) / calls * 1e6
    io.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_simulation.yaml"))
    ap.add_argument("--ticks", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--six-axis", default=str(ROOT / "configs" / "puma560.yaml"),
                    help="6-axis URDF config to measure too ('none' to skip; needs servostack[urdf])")
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    bare_loop(2000)
    bare = statistics.median(bare_loop(args.ticks) for _ in range(args.repeats))
    print(f"reference: bare pure-Python 2-link PD + RK4 loop: median {bare:,.0f} ticks/s")
    paper = report(cfg, args.ticks, args.repeats, bare, "full tick (fused: one compiled call a segment), "
                   "simulated backend, learning on", stages_too=False)
    print(f"fused full tick / bare pure-Python loop: {paper / bare:.2f}x (target >= 1.0x)")
    per_call = report(cfg, max(2000, args.ticks // 10), args.repeats, None,
                      "full tick, per-call (loop.fuse = False: the ServoIO methods and a dozen kernels a tick)",
                      fuse=False)
    print(f"fused / per-call: {paper / per_call:.1f}x; per-call / bare: {per_call / bare:.2f}x")
    if args.six_axis != "none":
        try:
            import pinocchio  # noqa: F401
        except ImportError:
            print("\n6-axis URDF robot: skipped (Pinocchio not installed: pip install 'servostack[urdf]')")
            return
        six = load_config(args.six_axis, args.set)
        ticks = max(2000, args.ticks // 10)
        rate = report(six, ticks, args.repeats, 10_000,
                      f"\n{six['robot']['name']} ({six['robot']['joints']} joints, URDF), full tick (fused: one "
                      f"compiled call a segment), plant on the compiled chain kernels "
                      f"({six['driver']['options'].get('substeps', 4)} RK4 substeps), learning on")
        print(f"ratio to the first config's tick in this run: {rate / paper:.3f} (a loaded machine slows both)")
        six_per_call = report(six, max(1000, ticks // 5), args.repeats, None,
                              f"{six['robot']['name']}, full tick, per-call (loop.fuse = False)",
                              stages_too=False, fuse=False)
        print(f"fused / per-call: {rate / six_per_call:.2f}x")
        pin_cfg = load_config(args.six_axis, args.set + ["robot.model.dynamics=pinocchio"])
        report(pin_cfg, max(500, ticks // 20), 1, None,
               f"\n{six['robot']['name']}, full tick, every plant RK4 stage and the nominal model "
               "calling Pinocchio (ABA, CRBA) from Python", stages_too=False)


def report(cfg: dict, ticks: int, repeats: int, target: float | None, title: str,
           stages_too: bool = True, fuse: bool = True) -> float:
    """Print the median full-tick rate (and the per-stage costs); returns the median."""
    full_tick(cfg, 2000, fuse)                             # compile / warm up
    rates = [full_tick(cfg, ticks, fuse) for _ in range(repeats)]
    med = statistics.median(rates)
    print(f"{title}: median {med:,.0f} ticks/s "
          f"(min {min(rates):,.0f}, max {max(rates):,.0f}; {repeats} x {ticks:,} ticks) "
          f"= {med * cfg['robot']['period_s']:.1f}x real time; {1e6 / med:.2f} us/tick")
    if target is not None:
        print(f"target >= {target:,.0f} ticks/s: {'met' if med >= target else 'NOT met'}")
    if not stages_too:
        return med
    st = stages(cfg, max(2000, ticks // 4))
    total = sum(st.values())
    print(f"per-stage cost, each called alone (sum {total:.2f} us; the loop's Python glue is the rest):")
    for name, us in st.items():
        print(f"  {name:32s} {us:6.2f} us  {100 * us / total:5.1f} %")
    return med


if __name__ == "__main__":
    main()
