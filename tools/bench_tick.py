"""Benchmark: the full control tick on the in-process simulated backend, with a per-stage breakdown.

Measures ticks/s of ``ControlLoop.run_segment`` with learning on (plant, encoder, estimator, PID,
network forward + learning, dead zone, safety, recording), as the median of several repeats, and
the cost of each stage called on its own in a tight loop.  Timing on shared machines is noisy:
read the medians and the ratios, not single numbers.

    python tools/bench_tick.py [--ticks 200000] [--repeats 5] [--config configs/paper_simulation.yaml]
                               [--six-axis configs/puma560.yaml | --six-axis none]

With Pinocchio installed (servostack[urdf]) it also measures the 6-axis URDF robot (the PUMA 560 of
``configs/puma560.yaml``): its full tick with the plant on the compiled serial-chain kernels
(parameters read by Pinocchio; target >= 10,000 ticks/s) and with every plant RK4 stage calling
Pinocchio's ABA from Python (``robot.model.dynamics: pinocchio``), side by side.
"""
from __future__ import annotations

import argparse
import gc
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


def full_tick(cfg: dict, ticks: int) -> float:
    io = _servo(cfg)
    loop = ControlLoop(cfg, io)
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
    paper = report(cfg, args.ticks, args.repeats, 50_000, "full tick, simulated backend, learning on")
    if args.six_axis != "none":
        try:
            import pinocchio  # noqa: F401
        except ImportError:
            print("\n6-axis URDF robot: skipped (Pinocchio not installed: pip install 'servostack[urdf]')")
            return
        six = load_config(args.six_axis, args.set)
        ticks = max(2000, args.ticks // 10)
        rate = report(six, ticks, args.repeats, 10_000,
                      f"\n{six['robot']['name']} ({six['robot']['joints']} joints, URDF), full tick, plant on the "
                      f"compiled chain kernels ({six['driver']['options'].get('substeps', 4)} RK4 substeps), "
                      "learning on")
        print(f"ratio to the first config's tick in this run: {rate / paper:.3f} (a loaded machine slows both)")
        pin_cfg = load_config(args.six_axis, args.set + ["robot.model.dynamics=pinocchio"])
        report(pin_cfg, max(500, ticks // 20), 1, None,
               f"\n{six['robot']['name']}, full tick, every plant RK4 stage and the nominal model "
               "calling Pinocchio (ABA, CRBA) from Python", stages_too=False)


def report(cfg: dict, ticks: int, repeats: int, target: float | None, title: str,
           stages_too: bool = True) -> float:
    """Print the median full-tick rate (and the per-stage costs); returns the median."""
    full_tick(cfg, 2000)                                   # compile / warm up
    rates = [full_tick(cfg, ticks) for _ in range(repeats)]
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
