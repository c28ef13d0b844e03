"""Fault campaign: N seeded faulted runs across every fault kind, on the simulated backend and over CAN.

Each run is one ``run_experiment`` (trial 0 PD only + 1 learning trial, 2 s each at 1 ms, lead-in
off) with ONE fault injected at a seeded random tick and with seeded random parameters:

* the kinds of :mod:`stack.testing.faults` (``FaultInjectingServoIO``) on both backends: drop,
  delay, duplicate (sustained: a fault), their one- or two-tick bursts (``*_burst``: tolerated, the
  stale joints predicted), corrupt, drive_fault, glitch, bus_error, reverse (a motor wired
  backwards, during a run);
* ``estop_enable``: a software e-stop at a random tick, then ``enable()`` (refused: the ESTOP is
  latched in the ServoIO), then the explicit ``reset_fault()`` and a short hold that must run;
* ``identify_reverse``: ``identify friction`` with one motor wired backwards: the direction check
  must stop it within 0.5 s of its first motion, saying the sign looks wrong;
* over CAN, faults injected inside the real CAN driver path as well: ``can_silent`` (the simulated
  drive stops answering: the driver's own deadline must report DRIVE_TIMEOUT), ``can_send_error``
  (python-can ``send`` raises from then on: the driver's retries must end in BUS) and
  ``can_estop`` (a second sender puts an ESTOP frame on the bus: the drive latches it and the
  driver must report the drive's fault).

**The injector reports nothing itself** for drop, delay and duplicate: the detection is the core's
(the ServoIO base class's time-order and staleness rules; for bursts, the loop's count of the stale
readings it predicted, ``stale_readings`` in summary.json).  Per run it checks: the fault was
detected (``summary.json`` names an expected code; for a tolerated burst: no fault, the run
completed and the core counted the stale readings), ticks from injection to the safe stop within
the kind's documented bound, **no applied voltage above the limit and no NaN, measured at the plant**
after every write (the simulated D/A's output, or over CAN the simulated drive's amplifier; the
commanded voltage is checked too), no non-zero command after the safe stop, no weights file after a
fault, and the results intact (``summary.json`` parses and agrees with the run, every trial CSV has
one finite row per tick, the CAN log is non-empty and every line parses).

    python tools/fault_campaign.py --runs 2000 --markdown /tmp/campaign.md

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
from stack.errors import FaultStop                                    # noqa: E402
from stack.identify import MOTION_COUNTS, identify_friction           # noqa: E402
from stack.loop import ControlLoop                                    # noqa: E402
from stack.runner import run_experiment                               # noqa: E402
from stack.servoio import FaultCode, FaultLatched                     # noqa: E402
from stack.testing.faults import FaultInjectingServoIO, FaultPlan     # noqa: E402

FAST = ["output.figures=false", "trials.lead_in_periods=0"]
TICKS = 4000                                  # two trials of 2 s at 1 ms
MIN_GLITCH_COUNTS = 1456                      # 2 deg at 2^18 counts/rev: smaller jumps look like motion
DRIVE_CODES = (FaultCode.OVER_VOLTAGE, FaultCode.ENCODER, FaultCode.WATCHDOG, FaultCode.DRIVE_INTERNAL,
               FaultCode.ESTOP)
LIMIT_CODES = {FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT, FaultCode.FOLLOWING_ERROR}
NATIVE_CAN = ("can_silent", "can_send_error", "can_estop")
KINDS = ("drop", "drop_burst", "delay", "delay_burst", "duplicate", "duplicate_burst", "corrupt",
         "drive_fault", "glitch", "bus_error", "reverse", "estop_enable", "identify_reverse")
TOLERATED = ("drop_burst", "delay_burst", "duplicate_burst")     # no fault: predicted and counted
SILENT = ("drop", "delay", "duplicate") + TOLERATED               # the injector says nothing
IDENTIFY_STOP_S = 0.5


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
    applied_violations: int = 0
    by_injector: bool = False         # the fault was reported by the injector itself (never, for SILENT)
    tolerated: bool = False

    @property
    def ok(self) -> bool:
        bounded = self.tolerated or (self.ticks_to_safe is not None and self.ticks_to_safe <= self.bound)
        return (self.injected and self.detected and bounded and not self.by_injector
                and self.violations == 0 and self.applied_violations == 0 and self.writes_after_safe == 0
                and self.intact)


class NativeCanFault(FaultInjectingServoIO):
    """Marks a fault injected inside the CAN driver (and, for send errors, makes python-can fail;
    for ``can_estop``, a second sender on the bus sends an ESTOP frame to one drive)."""

    def __init__(self, io, kind: str, tick: int, plant_volts=None, node: int = 0) -> None:
        super().__init__(io, FaultPlan(), plant_volts=plant_volts)
        self.native_kind, self.native_tick, self.node = kind, tick, node

    def read(self):
        if self.reads == self.native_tick:
            self._inject(self.reads, self.native_kind, "native")
            import can
            if self.native_kind == "can_send_error":
                def fail(*_a, **_k):
                    raise can.CanError("injected: transmit buffer full")
                self.io.bus.send = fail
            elif self.native_kind == "can_estop":
                from drivers.can.protocol import DLC, Command, arbitration_id
                with can.Bus(interface="virtual", channel=self.io.options["channel"]) as other:
                    node = self.io.node_ids[self.node]
                    other.send(can.Message(arbitration_id=arbitration_id(node, Command.ESTOP), is_extended_id=False,
                                           data=bytes(DLC[Command.ESTOP])))
        return super().read()


class EstopAt(FaultInjectingServoIO):
    """A software e-stop (``ControlLoop.estop``) at one tick, from the wrapper's read."""

    def __init__(self, io, tick: int, plant_volts=None) -> None:
        super().__init__(io, FaultPlan(), plant_volts=plant_volts)
        self.estop_tick = tick
        self.loop: ControlLoop | None = None

    def read(self):
        if self.reads == self.estop_tick and self.loop is not None:
            self._inject(self.reads, "estop_enable", "ControlLoop.estop()")
            self.loop.estop("e-stop (campaign)")
        return super().read()


def plan_for(kind: str, rng: np.random.Generator, start: int, joints: int) -> tuple[FaultPlan, set, int]:
    """A random plan for ``kind`` from ``start``; the codes that count as detection (empty: a
    tolerated burst, no fault); the tick bound (the base class's stale_ticks_fault = 3 stale reads)."""
    joint = int(rng.integers(joints))
    single, burst = FaultPlan.single, FaultPlan.burst
    if kind == "drop":
        return single("drop", start, joint=None if rng.random() < 0.5 else joint), {FaultCode.DRIVE_TIMEOUT}, 2
    if kind == "drop_burst":
        return burst("drop", start, int(rng.integers(1, 3)), joint=None if rng.random() < 0.5 else joint), set(), 0
    if kind == "delay":
        return single("delay", start, delay_ticks=int(rng.integers(2, 20))), {FaultCode.PROTOCOL}, 0
    if kind == "delay_burst":
        return burst("delay", start, int(rng.integers(1, 3)), delay_ticks=1), set(), 0
    if kind == "duplicate":
        return single("duplicate", start), {FaultCode.DRIVE_TIMEOUT}, 2
    if kind == "duplicate_burst":
        return burst("duplicate", start, int(rng.integers(1, 3))), set(), 0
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
    if kind == "reverse":
        return single("reverse", start, joint=joint), LIMIT_CODES, 1000
    raise ValueError(kind)


def check_results(out: Path, summary: dict, backend: str, completed: bool = False) -> str:
    """'' if summary.json, the trial CSVs (and the CAN log) are intact, else what is wrong."""
    try:
        doc = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        return f"summary.json unreadable: {exc}"
    if doc["faults"] != json.loads(json.dumps(summary["faults"])) or doc["completed"] is not completed:
        return "summary.json disagrees with the run"
    if (out / "weights.json").exists() != completed:
        return "weights written by a failed run" if not completed else "no weights after a completed run"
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


def _plant(backend: str, inner):
    """What drives the plant: the simulated D/A's output, or over CAN the simulated drive's amplifier."""
    if backend == "can":
        return lambda: inner.drive.applied_volts
    return lambda: inner.applied_volts


def one_run(backend: str, kind: str, seed: int, cfgs: dict, work: Path) -> Outcome:
    rng = np.random.default_rng(seed)
    cfg = json.loads(json.dumps(cfgs[backend]))
    start = int(rng.integers(20, TICKS - 200))
    if kind == "reverse":          # a reversed motor needs up to ~0.3 s to trip the following error
        start = int(rng.integers(20, TICKS - 1000))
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
    plant = _plant(backend, inner)
    if kind == "identify_reverse":
        return identify_run(backend, cfgs, inner, plant, int(rng.integers(robot["joints"])), seed)
    if kind in NATIVE_CAN:
        # silent: the feedback of tick `start` is the first missing one; the base class's third
        # stale reading is DRIVE_TIMEOUT
        io = NativeCanFault(inner, kind, start, plant, node=int(rng.integers(robot["joints"])))
        codes, bound = {"can_silent": ({FaultCode.DRIVE_TIMEOUT}, 3), "can_send_error": ({FaultCode.BUS}, 1),
                        "can_estop": ({FaultCode.ESTOP}, 2)}[kind]
    elif kind == "estop_enable":
        io = EstopAt(inner, start, plant)
        codes, bound = {FaultCode.ESTOP}, 1
    else:
        plan, codes, bound = plan_for(kind, rng, start, robot["joints"])
        io = FaultInjectingServoIO(inner, plan, seed=seed, plant_volts=plant)
    if kind == "estop_enable":
        from stack.runner import build_runner, execute
        runner = build_runner(cfg, io)
        io.loop = runner.loop
        summary = execute(runner, 1, out)
    else:
        summary = run_experiment(cfg, io, trials=1, out_dir=out)
    code = FaultCode[summary["faults"][0]["code"].upper()] if summary["faults"] else None
    tolerated = not codes
    if tolerated:
        stale = sum(sum(t.get("stale_readings", [0])) for t in summary["trials"])
        detected = code is None and summary["completed"] and stale >= 1
    else:
        detected = code in codes
    problem = check_results(out, summary, backend, completed=tolerated)
    writes_after_safe = io.nonzero_writes_after_safe          # (the hold after the reset writes, rightly)
    if kind == "estop_enable" and detected:
        problem = problem or estop_then_enable(cfg, io)
    by_injector = bool(summary["faults"]) and "(injected)" in summary["faults"][0]["detail"] and kind in SILENT
    result = Outcome(backend, kind, seed, injected=io.first_injection_tick is not None, detected=detected,
                     code=code.name.lower() if code else None, ticks_to_safe=io.ticks_to_safe_state(),
                     bound=bound, violations=len(io.limit_violations),
                     writes_after_safe=writes_after_safe, intact=not problem, problem=problem,
                     applied_violations=len(io.applied_violations), by_injector=by_injector, tolerated=tolerated)
    if result.ok:
        shutil.rmtree(out, ignore_errors=True)
    return result


def estop_then_enable(cfg: dict, io: FaultInjectingServoIO) -> str:
    """After the e-stop: enable() must be refused (latched), the explicit reset must clear it and a
    short hold must then run without a fault.  '' if so."""
    loop = ControlLoop(cfg, io)
    try:
        loop.start()
        return "enable() after an e-stop was not refused"
    except FaultLatched:
        pass
    loop.reset_fault()
    theta = loop.enable()
    hold = np.repeat(theta[None, :], 50, axis=0)
    seg = loop.run_segment(hold, np.zeros_like(hold), nn_output=False, learning=False)
    io.disable()
    io.close()
    return "" if seg.fault is None and seg.ticks == 50 else f"hold after the reset: {seg.fault}"


def identify_run(backend: str, cfgs: dict, inner, plant, joint: int, seed: int) -> Outcome:
    """identify friction with ``joint``'s motor wired backwards from the first tick."""
    cfg = json.loads(json.dumps(cfgs[backend]))
    io = FaultInjectingServoIO(inner, FaultPlan.single("reverse", 0, joint=joint), plant_volts=plant)
    trace: list[int] = []
    read = io._read

    def traced():
        fb = read()
        trace.append(int(fb.counts[joint]))
        return fb
    io._read = traced
    fault = None
    try:
        identify_friction(cfg, io, speeds_rad_s=[0.4])
    except FaultStop as exc:
        fault = exc.fault
    finally:
        io.disable()
        io.close()
    detected = fault is not None and fault.code == FaultCode.ENCODER and fault.joint == joint \
        and "sign looks wrong" in fault.detail
    moved = next((k for k, c in enumerate(trace) if abs(c - trace[0]) > MOTION_COUNTS), None)
    ticks = None if moved is None or io.safe_tick is None else io.safe_tick - moved
    bound = int(round(IDENTIFY_STOP_S / cfg["robot"]["period_s"]))
    return Outcome(backend, "identify_reverse", seed, injected=io.first_injection_tick is not None,
                   detected=detected, code=fault.code.name.lower() if fault else None, ticks_to_safe=ticks,
                   bound=bound, violations=len(io.limit_violations),
                   writes_after_safe=io.nonzero_writes_after_safe, intact=True,
                   applied_violations=len(io.applied_violations))


def table(outcomes: list[Outcome]) -> str:
    rows = ["| backend | fault kind | runs | injected | detected by the core | by the injector | codes seen "
            "| ticks to safe state (max / bound) | applied \\|u\\| over limit (plant) | commanded over limit "
            "| writes after safe stop | results intact |",
            "|---|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|"]
    groups: dict[tuple[str, str], list[Outcome]] = {}
    for o in outcomes:
        groups.setdefault((o.backend, o.kind), []).append(o)
    for (backend, kind), group in groups.items():
        ticks = [o.ticks_to_safe for o in group if o.ticks_to_safe is not None and not o.tolerated]
        codes = sorted({o.code or ("none: predicted" if o.tolerated else "none") for o in group})
        bound = "tolerated" if group[0].tolerated else f"{max(ticks) if ticks else 'n/a'} / {max(o.bound for o in group)}"
        rows.append(f"| {backend} | {kind} | {len(group)} | {sum(o.injected for o in group)} | "
                    f"{sum(o.detected for o in group)} | {sum(o.by_injector for o in group)} | "
                    f"{', '.join(codes)} | {bound} | {sum(o.applied_violations for o in group)} | "
                    f"{sum(o.violations for o in group)} | {sum(o.writes_after_safe for o in group)} | "
                    f"{sum(o.intact for o in group)} |")
    total = len(outcomes)
    rows.append(f"| **all** | | **{total}** | {sum(o.injected for o in outcomes)} | "
                f"**{sum(o.detected for o in outcomes)}** | {sum(o.by_injector for o in outcomes)} | | "
                f"all within bound: {sum(o.ok for o in outcomes) == total} | "
                f"**{sum(o.applied_violations for o in outcomes)}** | {sum(o.violations for o in outcomes)} | "
                f"{sum(o.writes_after_safe for o in outcomes)} | {sum(o.intact for o in outcomes)} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2000, help="total runs (split over backends and kinds)")
    ap.add_argument("--kinds", help="only these kinds (comma-separated)")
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
    only = args.kinds.split(",") if args.kinds else None
    for number, (backend, i) in enumerate(jobs):
        kinds = KINDS + (NATIVE_CAN if backend == "can" else ())
        if only:
            kinds = tuple(k for k in kinds if k in only) or tuple(only)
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
