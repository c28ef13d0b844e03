"""Lost feedback at the worst moment of the paper trajectory: the largest one-tick voltage change.

The paper simulation (``configs/paper_simulation.yaml``: lead-in, trial 0 PD only, trial 1 learning)
runs once undisturbed and then once per scenario with one or two consecutive readings lost at the
moment the joints move fastest (where a held count would look like the largest velocity drop),
and at a few ticks around it.  A lost reading is injected by
:class:`stack.testing.faults.FaultInjectingServoIO` reporting nothing itself: the whole reading
(the last one delivered again, time stamp and counts unchanged: the ServoIO base class marks every
joint stale) or one joint's frame (its counts held and flagged stale, as the CAN driver flags a
missing node).  Printed: the largest |u_k − u_{k−1}| over the run, undisturbed and per scenario,
and the ratio (the target, DESIGN.md: at most 2).

    python tools/lost_feedback.py [--around 6]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.sim import SimServoIO                           # noqa: E402
from stack.config import load_config                        # noqa: E402
from stack.loop import SIGNALS                              # noqa: E402
from stack.runner import TrialRunner                        # noqa: E402
from stack.testing.faults import FaultInjectingServoIO, FaultPlan  # noqa: E402


def largest_step(cfg: dict, plan: FaultPlan | None) -> tuple[float, int, bool]:
    """(largest one-tick change of u over both trials, the tick where it was, completed)."""
    io = FaultInjectingServoIO(SimServoIO(cfg["robot"]), plan)
    runner = TrialRunner(cfg, io)
    runner.run(1)
    n = runner.loop.n
    rec = np.concatenate([t.record for t in runner.trials])
    col = 1 + SIGNALS.index("u") * n
    du = np.abs(np.diff(rec[:, col:col + n], axis=0)).max(axis=1)
    return float(du.max()), int(du.argmax()), not runner.faults


def worst_tick(cfg: dict) -> int:
    """The injector's tick (reads since enable) at which joint 1's desired speed peaks in trial 0's
    second half: tick 0 is enable's read, then the lead-in, then trial 0."""
    runner = TrialRunner(cfg, SimServoIO(cfg["robot"]))
    period = runner.period_s
    t = np.arange(runner.ticks_per_trial) * period
    _, vel, _ = runner.traj.sample(t)
    half = runner.ticks_per_trial // 2
    k = half + int(np.argmax(np.abs(vel[half:, 0])))
    return 1 + runner.lead_in_ticks + k


def scenarios(at: int, around: int) -> list[tuple[str, FaultPlan]]:
    out = []
    for k in range(at - around, at + around + 1):
        for lost in (1, 2):
            out.append((f"reading lost x{lost} at tick {k}", FaultPlan.burst("drop", k, lost)))
            for j in (0, 1):
                out.append((f"joint {j + 1} frame lost x{lost} at tick {k}", FaultPlan.burst("drop", k, lost, joint=j)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_simulation.yaml"))
    ap.add_argument("--around", type=int, default=6, help="also this many ticks either side")
    args = ap.parse_args(argv)
    cfg = load_config(args.config, ["output.figures=false"])
    base, base_at, _ = largest_step(cfg, None)
    at = worst_tick(cfg)
    worst = (0.0, "", 0)
    for name, plan in scenarios(at, args.around):
        step, where, completed = largest_step(cfg, plan)
        if not completed:
            print(f"{name}: the run faulted", file=sys.stderr)
            return 1
        if step > worst[0]:
            worst = (step, name, where)
    print(f"undisturbed: largest one-tick change of u {base:.3f} V (record row {base_at})")
    print(f"worst of {len(scenarios(at, args.around))} lost-feedback runs around tick {at}: {worst[0]:.3f} V "
          f"({worst[1]}, record row {worst[2]})")
    ratio = worst[0] / base
    print(f"ratio {ratio:.2f} (target <= 2): {'met' if ratio <= 2.0 else 'NOT met'}")
    return 0 if ratio <= 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
