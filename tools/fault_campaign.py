"""Fault campaign: N seeded faulted runs across every fault kind, on the simulated backend and over CAN.

Each run is one ``run_experiment`` (trial 0 PD only + 1 learning trial, 2 s each at 1 ms, lead-in
off) with ONE fault injected at a seeded random tick and with seeded random parameters:

* the kinds of :mod:`stack.testing.faults` (``FaultInjectingServoIO``) on both backends: drop,
  delay, corrupt, duplicate, drive_fault, glitch, bus_error;
* over CAN, two faults injected inside the real CAN driver path as well: ``can_silent`` (the
  simulated drive stops answering: the driver's own deadline must report DRIVE_TIMEOUT) and
  ``can_send_error`` (python-can ``send`` raises from then on: the driver's retries must end in BUS).

Per run it checks: the fault was detected (``summary.json`` names an expected code), ticks from
injection to the safe stop (0 V + disable) within the kind's documented bound, no written |u| above
the limit and no NaN (every write is checked by the wrapper), no non-zero write after the safe stop,
no weights file, and the results intact (``summary.json`` parses and agrees with the run, every
trial CSV has one finite row per tick, the CAN log is non-empty and every line parses).

    python tools/fault_campaign.py --runs 1050 --markdown docs/fault_campaign.md

Prints the table (Markdown) and exits 1 if any run failed a check.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.sim import SimServoIO                                     # noqa: E402
from stack.config import load_config                                  # noqa: E402
from stack.runner import run_experiment                               # noqa: E402
from stack.servoio import FaultCode                                   # noqa: E402
from stack.testing.faults import KINDS, FaultInjectingServoIO, FaultPlan  # noqa: E402

FAST = ["output.figures=false", "trials.lead_in_periods=0"]
TICKS = 4000                                  # two trials of 2 s at 1 ms
MIN_GLITCH_COUNTS = 1456                      # 2 deg at 2^18 counts/rev: smaller jumps look like motion
DRIVE_CODES = (FaultCode.OVER_VOLTAGE, FaultCode.ENCODER, FaultCode.WATCHDOG, FaultCode.DRIVE_INTERNAL,
               FaultCode.ESTOP)
LIMIT_CODES = {FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT, FaultCode.FOLLOWING_ERROR}
NATIVE_CAN = ("can_silent", "can_send_error")


@dataclasses.dataclass
class Outcome:
    backend: str
    kind: str
    seed: int
    injected: bool
    detected: bool
    code: str | None
    ticks_to_safe: int | None
    bound: int
    violations: int
    writes_after_safe: int
    intact: bool
    problem: str = ""

    @property
    def ok(self) -> bool:
        return (self.injected and self.detected and self.ticks_to_safe is not None
                and self.ticks_to_safe <= self.bound
                and self.violations == 0 and self.writes_after_safe == 0 and self.intact)


class NativeCanFault(FaultInjectingServoIO):
    """Marks a fault injected inside the CAN driver (and, for send errors, makes python-can fail)."""

    def __init__(self, io, kind: str, tick: int) -> None:
        super().__init__(io, FaultPlan())
        self.native_kind, self.native_tick = kind, tick

    def read(self):
        if self.reads == self.native_tick:
            self._inject(self.reads, self.native_kind, "native")
            if self.native_kind == "can_send_error":
                import can

                def fail(*_a, **_k):
                    raise can.CanError("injected: transmit buffer full")
                self.io.bus.send = fail
        return super().read()


def plan_for(kind: str, rng: np.random.Generator, start: int, joints: int) -> tuple[FaultPlan, set, int]:
    """A random plan for ``kind`` from ``start``; the codes that count as detection; the tick bound."""
    joint = int(rng.integers(joints))
    single = FaultPlan.single
    if kind == "drop":
        missed = int(rng.integers(1, 4))
        return single("drop", start, missed_ticks_fault=missed), {FaultCode.DRIVE_TIMEOUT}, missed - 1
    if kind == "delay":
        missed = int(rng.integers(1, 4))
        return single("delay", start, delay_ticks=int(rng.integers(1, 20)), missed_ticks_fault=missed), \
            {FaultCode.DRIVE_TIMEOUT}, missed - 1
    if kind == "duplicate":
        return single("duplicate", start), {FaultCode.DRIVE_TIMEOUT}, 1
    if kind == "corrupt":
        return single("corrupt", start, joint=None if rng.random() < 0.5 else joint), \
            LIMIT_CODES | {FaultCode.NON_FINITE}, 0
    if kind == "glitch":
        size = int(np.exp(rng.uniform(np.log(MIN_GLITCH_COUNTS), np.log(2 ** 31 - 1))))
        return single("glitch", start, glitch_counts=size * (1 if rng.random() < 0.5 else -1), joint=joint), \
            LIMIT_CODES, 0
    if kind == "drive_fault":
        code = DRIVE_CODES[int(rng.integers(len(DRIVE_CODES)))]
        return single("drive_fault", start, drive_fault_code=code, joint=joint), {code}, 0
    if kind == "bus_error":
        return single("bus_error", start), {FaultCode.BUS}, 1
    raise ValueError(kind)


def check_results(out: Path, summary: dict, backend: str) -> str:
    """'' if summary.json, the trial CSVs (and the CAN log) are intact, else what is wrong."""
    try:
        doc = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        return f"summary.json unreadable: {exc}"
    if doc["faults"] != json.loads(json.dumps(summary["faults"])) or doc["completed"] is not False:
        return "summary.json disagrees with the run"
    if (out / "weights.json").exists():
        return "weights written by a failed run"
    for trial in doc["trials"]:
        path = out / f"trial_{trial['trial']}.csv"
        try:
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        except (OSError, ValueError) as exc:
            return f"{path.name} unreadable: {exc}"
        if data.shape[0] != trial["ticks"] or not np.isfinite(data).all():
            return f"{path.name}: {data.shape[0]} rows for {trial['ticks']} ticks or non-finite values"
    if backend == "can":
        lines = (out / "bus.log").read_text().splitlines()
        if not lines or not all(len(line.split()) >= 3 and "#" in line.split()[2] for line in lines):
            return "CAN log empty or unparseable"
    return ""


def one_run(backend: str, kind: str, seed: int, cfgs: dict, work: Path) -> Outcome:
    rng = np.random.default_rng(seed)
    cfg = json.loads(json.dumps(cfgs[backend]))
    start = int(rng.integers(20, TICKS - 200))
    out = work / f"{backend}-{kind}-{seed}"
    robot = cfg["robot"]
    if backend == "can":
        import drivers.can
        opts = {**cfg["driver"]["options"], "channel": f"campaign-{os.getpid()}-{seed}",
                "log_file": str(out / "bus.log")}
        out.mkdir(parents=True)
        if kind == "can_silent":
            opts["drive_silent_after_s"] = start * robot["period_s"]
        inner = drivers.can.create(robot, **opts)
    else:
        inner = SimServoIO(robot, noise_counts=float(rng.uniform(0, 2)), seed=seed)
    if kind in NATIVE_CAN:
        # silent: the feedback of tick `start` is the first missing one; DRIVE_TIMEOUT after 2 misses
        io = NativeCanFault(inner, kind, start)
        codes, bound = ({FaultCode.DRIVE_TIMEOUT}, 2) if kind == "can_silent" else ({FaultCode.BUS}, 1)
    else:
        plan, codes, bound = plan_for(kind, rng, start, robot["joints"])
        io = FaultInjectingServoIO(inner, plan, seed=seed)
    summary = run_experiment(cfg, io, trials=1, out_dir=out)
    code = FaultCode[summary["faults"][0]["code"].upper()] if summary["faults"] else None
    problem = check_results(out, summary, backend)
    result = Outcome(backend, kind, seed, injected=io.first_injection_tick is not None, detected=code in codes,
                     code=code.name.lower() if code else None, ticks_to_safe=io.ticks_to_safe_state(),
                     bound=bound, violations=len(io.limit_violations),
                     writes_after_safe=io.nonzero_writes_after_safe, intact=not problem, problem=problem)
    if result.ok:
        shutil.rmtree(out, ignore_errors=True)
    return result


def table(outcomes: list[Outcome]) -> str:
    rows = ["| backend | fault kind | runs | injected | detected | codes seen | ticks to safe state (max / bound) "
            "| \\|u\\| over limit | writes after safe stop | results intact |",
            "|---|---|---:|---:|---:|---|---|---:|---:|---:|"]
    groups: dict[tuple[str, str], list[Outcome]] = {}
    for o in outcomes:
        groups.setdefault((o.backend, o.kind), []).append(o)
    for (backend, kind), group in groups.items():
        ticks = [o.ticks_to_safe for o in group if o.ticks_to_safe is not None]
        codes = sorted({o.code or "none" for o in group})
        rows.append(f"| {backend} | {kind} | {len(group)} | {sum(o.injected for o in group)} | "
                    f"{sum(o.detected for o in group)} | "
                    f"{', '.join(codes)} | {max(ticks) if ticks else 'n/a'} / {max(o.bound for o in group)} | "
                    f"{sum(o.violations for o in group)} | {sum(o.writes_after_safe for o in group)} | "
                    f"{sum(o.intact for o in group)} |")
    total = len(outcomes)
    rows.append(f"| **all** | | **{total}** | {sum(o.injected for o in outcomes)} | "
                f"**{sum(o.detected for o in outcomes)}** | | "
                f"all within bound: {sum(o.ok for o in outcomes) == total} | "
                f"**{sum(o.violations for o in outcomes)}** | {sum(o.writes_after_safe for o in outcomes)} | "
                f"{sum(o.intact for o in outcomes)} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1050, help="total runs (split over backends and kinds)")
    ap.add_argument("--seed", type=int, default=20260101)
    ap.add_argument("--backends", default="sim,can")
    ap.add_argument("--can-share", type=float, default=0.4, help="fraction of the runs over CAN")
    ap.add_argument("--markdown", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    backends = args.backends.split(",")
    cfgs = {"sim": load_config(ROOT / "configs" / "paper_simulation.yaml", FAST)}
    if "can" in backends:
        try:
            import drivers.can  # noqa: F401
        except ImportError as exc:
            print(f"CAN backend skipped: {exc}", file=sys.stderr)
            backends.remove("can")
        else:
            cfgs["can"] = load_config(ROOT / "configs" / "virtual.yaml", FAST)
    n_can = int(round(args.runs * args.can_share)) if "can" in backends else 0
    jobs = [("sim", i) for i in range(args.runs - n_can)] + [("can", i) for i in range(n_can)]
    work = Path(tempfile.mkdtemp(prefix="servostack-campaign-"))
    outcomes: list[Outcome] = []
    wall0 = time.perf_counter()
    for number, (backend, i) in enumerate(jobs):
        kinds = KINDS + (NATIVE_CAN if backend == "can" else ())
        kind = kinds[i % len(kinds)]
        outcome = one_run(backend, kind, args.seed + number, cfgs, work)
        outcomes.append(outcome)
        if not outcome.ok:
            print(f"FAILED {outcome}", file=sys.stderr)
        if (number + 1) % 100 == 0:
            print(f"{number + 1}/{len(jobs)} runs, {time.perf_counter() - wall0:.0f} s", file=sys.stderr)
    wall = time.perf_counter() - wall0
    text = table(outcomes) + (f"\n\n{len(outcomes)} runs in {wall:.0f} s wall (seed {args.seed}); "
                              f"failed runs kept in {work}" if not all(o.ok for o in outcomes) else
                              f"\n\n{len(outcomes)} runs in {wall:.0f} s wall (seed {args.seed}).")
    if all(o.ok for o in outcomes):
        shutil.rmtree(work, ignore_errors=True)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
