"""Fault campaign: N seeded faulted runs across every fault kind, on the simulated backend and over CAN.

Each run is one ``run_experiment`` (trial 0 PD only + 1 learning trial at 1 ms, lead-in off) with ONE
fault injected at a seeded random tick and with seeded random parameters.  The runs are short
(``--trial-s``, default 0.6 s per trial: the paper trajectory's period shortened, its amplitude
scaled by (0.6 / 2)^2 so the peak acceleration stays the paper's) and run in ``--workers``
processes (default: one per core), so thousands of runs fit on a loaded machine.  Kinds:

* the kinds of :mod:`stack.testing.faults` (``FaultInjectingServoIO``) on both backends: drop,
  delay, duplicate (sustained: a fault), their one- or two-tick bursts (``*_burst``: single drops,
  delays and repeats, tolerated: the stale joints predicted), corrupt, drive_fault, glitch,
  bus_error, reverse (a motor wired backwards, during a run);
* ``estop_enable``: a software e-stop at a random tick, then ``enable()`` (refused: the ESTOP is
  latched in the ServoIO), then the explicit ``reset_fault()`` and a short hold that must run;
* ``identify_reverse``: ``identify friction`` with one motor wired backwards: the direction check
  must stop it within 0.5 s of its first motion, saying the sign looks wrong;
* over CAN, faults inside the real CAN driver path and on the bus (:class:`NativeCanFault`):
  ``can_silent`` (the simulated drive stops answering: DRIVE_TIMEOUT), ``can_drop_burst`` (the
  drive sends no FEEDBACK for 1-2 ticks: tolerated, predicted, ``frames_lost`` counted),
  ``can_drop`` (3-11 ticks: DRIVE_TIMEOUT), ``can_send_error`` (python-can ``send`` raises: the
  driver's retries end in BUS), ``can_estop`` (a second sender puts an ESTOP frame of any length,
  to one node or broadcast, on the bus: the drive latches it, the driver reports ESTOP; then
  ``enable()`` is refused until ``reset_fault()``), ``can_duplicate`` (a second sender answers SYNC
  with a FEEDBACK for the right tick before the drive: PROTOCOL), ``can_spoof_command`` /
  ``can_spoof_disable`` / ``can_spoof_watchdog`` (a COMMAND of any D/A count with the sniffed owner
  token, a DISABLE, a SET_WATCHDOG of any value from a second sender: PROTOCOL or, for a command
  the drive clipped, OVER_VOLTAGE; the plant never sees more than the limit).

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

    python tools/fault_campaign.py --runs 2000 --workers 2 --markdown /tmp/campaign.md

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
TRIAL_S = 0.6                                 # default trial length (short runs: --trial-s)
PAPER_TRIAL_S = 2.0                           # the paper simulation's trajectory period
REVERSE_MARGIN_TICKS = 1000                   # a reversed motor is injected at least 1 s before the end
MIN_GLITCH_COUNTS = 1456                      # 2 deg at 2^18 counts/rev: smaller jumps look like motion
DRIVE_CODES = (FaultCode.OVER_VOLTAGE, FaultCode.ENCODER, FaultCode.WATCHDOG, FaultCode.DRIVE_INTERNAL,
               FaultCode.ESTOP)
LIMIT_CODES = {FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT, FaultCode.FOLLOWING_ERROR}
NATIVE_CAN = ("can_silent", "can_send_error", "can_estop", "can_drop_burst", "can_drop", "can_duplicate",
              "can_spoof_command", "can_spoof_disable", "can_spoof_watchdog")
NATIVE_TOLERATED = ("can_drop_burst",)
SPOOFS = {"can_duplicate": ({FaultCode.PROTOCOL}, 2),                       # codes, tick bound
          "can_spoof_command": ({FaultCode.PROTOCOL, FaultCode.OVER_VOLTAGE}, 2),
          "can_spoof_disable": ({FaultCode.PROTOCOL}, 2),
          "can_spoof_watchdog": ({FaultCode.PROTOCOL}, 2)}
KINDS = ("drop", "drop_burst", "delay", "delay_burst", "duplicate", "duplicate_burst", "corrupt",
         "drive_fault", "glitch", "bus_error", "reverse", "estop_enable", "identify_reverse")
TOLERATED = ("drop_burst", "delay_burst", "duplicate_burst")     # no fault: predicted and counted
SILENT = ("drop", "delay", "duplicate") + TOLERATED + NATIVE_CAN  # the injector says nothing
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
    """Marks a fault injected inside the CAN driver path or on the bus (the wrapper itself hands the
    driver's readings through unchanged and reports nothing):

    * ``can_send_error``: python-can's ``send`` raises from then on;
    * ``can_estop``: a second sender puts an ESTOP frame for one node (of a random length) on the bus;
    * ``can_duplicate``: a second sender that sniffs SYNC answers with a FEEDBACK for the right tick
      before the drive does (plausible counts: the drive's own, a few counts off);
    * ``can_spoof_command`` / ``can_spoof_disable`` / ``can_spoof_watchdog``: a second sender sends a
      COMMAND (any D/A count, the sniffed owner token), a DISABLE (sniffed or random token) or a
      SET_WATCHDOG (any value) to one node;
    * ``can_silent``, ``can_drop``, ``can_drop_burst``: set up in the drive's options (it falls silent,
      or drops its FEEDBACK frames of a few ticks); only marked here.
    """

    def __init__(self, io, kind: str, tick: int, plant_volts=None, node: int = 0,
                 rng: np.random.Generator | None = None) -> None:
        super().__init__(io, FaultPlan(), plant_volts=plant_volts)
        self.native_kind, self.native_tick, self.node = kind, tick, node
        self.native_rng = rng or np.random.default_rng(0)
        self.rogue = None

    def _rogue_send(self, command, node: int, **signals: int) -> None:
        import can
        from drivers.can import codec
        frame_id, data = codec.encode(command, node, **signals)
        self.rogue.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def read(self):
        if self.reads == self.native_tick:
            import can
            from drivers.can import codec
            from drivers.can.protocol import Command, DriveState, arbitration_id, status_byte
            kind, rng, io = self.native_kind, self.native_rng, self.io
            node = io.node_ids[self.node]
            detail = f"node {node}"
            if kind in ("can_estop", "can_duplicate") or kind in SPOOFS:
                self.rogue = can.Bus(interface="virtual", channel=io.options["channel"], ignore_config=True)
            if kind == "can_send_error":
                def fail(*_a, **_k):
                    raise can.CanError("injected: transmit buffer full")
                io.bus.send = fail
            elif kind == "can_estop":
                length = int(rng.integers(0, 9))
                target = 0 if rng.random() < 0.25 else node            # node 0: the broadcast ESTOP
                detail = f"ESTOP to node {target}, {length} bytes"
                self.rogue.send(can.Message(arbitration_id=arbitration_id(target, Command.ESTOP),
                                            is_extended_id=False, data=bytes(length)))
            elif kind == "can_duplicate":
                joint, offset = self.node, int(rng.integers(-500, 501))

                def spoof(tick: int) -> None:   # called by the drive before it answers SYNC, its counts read
                    counts = int(io.drive._counts[joint]) + offset
                    data = codec.FEEDBACK_RAW.pack(counts & 0xFFFFFFFF, tick,
                                                   status_byte(DriveState.ENABLED, False, True))
                    self.rogue.send(can.Message(arbitration_id=arbitration_id(node, Command.FEEDBACK),
                                                data=data, is_extended_id=False))
                io.drive.before_feedback = spoof
                detail = f"node {node}, {offset:+d} counts"
            elif kind == "can_spoof_command":
                counts = int(rng.integers(-2048, 2048))
                self._rogue_send(Command.COMMAND, node, DacCounts=counts, Owner=io.owner)
                detail = f"node {node}, {counts} D/A counts, the sniffed owner token"
            elif kind == "can_spoof_disable":
                owner = io.owner if rng.random() < 0.5 else int(rng.integers(1, 256))
                self._rogue_send(Command.DISABLE, node, Owner=owner)
                detail = f"node {node}, owner token {owner}"
            elif kind == "can_spoof_watchdog":
                ms = int(rng.integers(1, 65536))
                self._rogue_send(Command.SET_WATCHDOG, node, WatchdogMs=ms, Seq=int(rng.integers(0, 256)))
                detail = f"node {node}, {ms} ms"
            self._inject(self.reads, kind, detail)
        return super().read()

    def shut_rogue(self) -> None:
        if self.rogue is not None:
            self.rogue.shutdown()
            self.rogue = None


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


def run_ticks(cfg: dict) -> int:
    """Ticks of one run: trial 0 and one learning trial."""
    per_trial = cfg["trajectory"]["period_s"] * cfg["trials"]["periods_per_trial"] / cfg["robot"]["period_s"]
    return 2 * int(round(per_trial))


def one_run(backend: str, kind: str, seed: int, cfgs: dict, work: Path) -> Outcome:
    rng = np.random.default_rng(seed)
    cfg = json.loads(json.dumps(cfgs[backend]))
    ticks = run_ticks(cfg)
    start = int(rng.integers(20, ticks - 200))
    if kind == "reverse":          # a reversed motor needs up to ~0.3 s to trip the following error
        start = int(rng.integers(20, max(21, ticks - REVERSE_MARGIN_TICKS)))
    out = work / f"{backend}-{kind}-{seed}"
    robot = cfg["robot"]
    drops = 0
    if backend == "can":
        import drivers.can
        opts = {**cfg["driver"]["options"], "channel": f"campaign-{os.getpid()}-{seed}",
                "log_file": str(out / "bus.log")}
        out.mkdir(parents=True)
        if kind == "can_silent":
            opts["drive_silent_after_s"] = start * robot["period_s"]
        elif kind in ("can_drop", "can_drop_burst"):      # the drive sends no FEEDBACK for these ticks
            drops = int(rng.integers(1, 3)) if kind == "can_drop_burst" else int(rng.integers(3, 12))
            opts["drive_drop_feedback_ticks"] = list(range(start, start + drops))
        inner = drivers.can.create(robot, **opts)
    else:
        inner = SimServoIO(robot, noise_counts=float(rng.uniform(0, 2)), seed=seed)
    plant = _plant(backend, inner)
    if kind == "identify_reverse":
        return identify_run(backend, cfgs, inner, plant, int(rng.integers(robot["joints"])), seed)
    if kind in NATIVE_CAN:
        # silent / drop: the feedback of tick `start` is the first missing one; the base class's
        # third stale reading is DRIVE_TIMEOUT
        io = NativeCanFault(inner, kind, start, plant, node=int(rng.integers(robot["joints"])), rng=rng)
        codes, bound = {"can_silent": ({FaultCode.DRIVE_TIMEOUT}, 3), "can_send_error": ({FaultCode.BUS}, 1),
                        "can_estop": ({FaultCode.ESTOP}, 2), "can_drop": ({FaultCode.DRIVE_TIMEOUT}, 3),
                        "can_drop_burst": (set(), 0), **SPOOFS}[kind]
    elif kind == "estop_enable":
        io = EstopAt(inner, start, plant)
        codes, bound = {FaultCode.ESTOP}, 1
    else:
        plan, codes, bound = plan_for(kind, rng, start, robot["joints"])
        io = FaultInjectingServoIO(inner, plan, seed=seed, plant_volts=plant)
    try:
        if kind == "estop_enable":
            from stack.runner import build_runner, execute
            runner = build_runner(cfg, io)
            io.loop = runner.loop
            summary = execute(runner, 1, out)
        else:
            summary = run_experiment(cfg, io, trials=1, out_dir=out)
    finally:
        if isinstance(io, NativeCanFault):
            io.shut_rogue()
    code = FaultCode[summary["faults"][0]["code"].upper()] if summary["faults"] else None
    tolerated = not codes
    if tolerated:
        stale = sum(sum(t.get("stale_readings", [0])) for t in summary["trials"])
        detected = code is None and summary["completed"] and stale >= 1
        if kind == "can_drop_burst":                   # the driver counted the frames it missed
            detected = detected and inner.counters["frames_lost"] >= 1
    else:
        detected = code in codes
    problem = check_results(out, summary, backend, completed=tolerated)
    writes_after_safe = io.nonzero_writes_after_safe          # (the hold after the reset writes, rightly)
    if kind in ("estop_enable", "can_estop") and detected:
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


_CFGS: dict = {}
_WORK: Path | None = None


def _init_worker(cfgs: dict, work: Path) -> None:
    global _CFGS, _WORK
    _CFGS, _WORK = cfgs, work


def _job(job: tuple[str, str, int]) -> Outcome:
    backend, kind, seed = job
    try:
        return one_run(backend, kind, seed, _CFGS, _WORK)
    except Exception as exc:                     # a crash of the run itself is a failed run, reported
        return Outcome(backend, kind, seed, injected=False, detected=False, code=None, ticks_to_safe=None,
                       bound=0, violations=0, writes_after_safe=0, intact=False,
                       problem=f"the run raised {type(exc).__name__}: {exc}")


def campaign_configs(backends: list[str], trial_s: float) -> dict:
    """The configs of the runs: trials of ``trial_s`` seconds (the paper's trajectory period is 2 s;
    the amplitude is scaled by (trial_s / 2)^2 so the peak acceleration stays the paper's)."""
    scale = (trial_s / PAPER_TRIAL_S) ** 2
    base = load_config(ROOT / "configs" / "paper_simulation.yaml", FAST)
    amplitude = [a * scale for a in base["trajectory"]["amplitude_deg"]]
    short = [*FAST, f"trajectory.period_s={trial_s}", f"trajectory.amplitude_deg={json.dumps(amplitude)}"]
    cfgs = {"sim": load_config(ROOT / "configs" / "paper_simulation.yaml", short)}
    if "can" in backends:
        cfgs["can"] = load_config(ROOT / "configs" / "virtual.yaml", short)
    return cfgs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2000, help="total runs (split over backends and kinds)")
    ap.add_argument("--kinds", help="only these kinds (comma-separated)")
    ap.add_argument("--seed", type=int, default=20260101)
    ap.add_argument("--backends", default="sim,can")
    ap.add_argument("--can-share", type=float, default=0.4, help="fraction of the runs over CAN")
    ap.add_argument("--trial-s", type=float, default=TRIAL_S,
                    help="length of each of the run's two trials (s); at least 0.52 s leaves room for 'reverse'")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes running runs at once (default: one per core)")
    ap.add_argument("--markdown", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    backends = args.backends.split(",")
    if "can" in backends:
        try:
            import drivers.can  # noqa: F401
        except ImportError as exc:
            print(f"CAN backend skipped: {exc}", file=sys.stderr)
            backends.remove("can")
    cfgs = campaign_configs(backends, args.trial_s)
    n_can = int(round(args.runs * args.can_share)) if "can" in backends else 0
    only = args.kinds.split(",") if args.kinds else None
    jobs = []
    for number, (backend, i) in enumerate([("sim", i) for i in range(args.runs - n_can)]
                                          + [("can", i) for i in range(n_can)]):
        kinds = KINDS + (NATIVE_CAN if backend == "can" else ())
        if only:
            kinds = tuple(k for k in kinds if k in only) or tuple(only)
        jobs.append((backend, kinds[i % len(kinds)], args.seed + number))
    work = Path(tempfile.mkdtemp(prefix="servostack-campaign-"))
    outcomes: list[Outcome] = []
    wall0 = time.perf_counter()
    workers = max(1, min(args.workers, len(jobs)))
    if workers == 1:
        _init_worker(cfgs, work)
        results = map(_job, jobs)
        pool = None
    else:
        import multiprocessing
        pool = multiprocessing.get_context("fork").Pool(workers, _init_worker, (cfgs, work), maxtasksperchild=200)
        results = pool.imap_unordered(_job, jobs, chunksize=1)
    try:
        for outcome in results:
            outcomes.append(outcome)
            if not outcome.ok:
                print(f"FAILED {outcome}", file=sys.stderr, flush=True)
            if len(outcomes) % 100 == 0:
                print(f"{len(outcomes)}/{len(jobs)} runs, {time.perf_counter() - wall0:.0f} s", file=sys.stderr,
                      flush=True)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    wall = time.perf_counter() - wall0
    outcomes.sort(key=lambda o: (o.backend != "sim", o.seed))
    ticks = run_ticks(cfgs["sim"])
    text = table(outcomes) + (f"\n\n{len(outcomes)} runs ({ticks} ticks each: two trials of {args.trial_s:g} s) "
                              f"in {wall:.0f} s wall with {workers} worker process(es) (seed {args.seed})")
    text += (f"; failed runs kept in {work}." if not all(o.ok for o in outcomes) else ".")
    if all(o.ok for o in outcomes):
        shutil.rmtree(work, ignore_errors=True)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
