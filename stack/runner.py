"""The trial runner: trial 0 with the network's output off, then learning trials 1..N.

The desired trajectory is periodic and the trials run back to back on it, so the arm never has to
be parked and the runner works on any ServoIO (simulated or real).  Before trial 0 a PD-only
lead-in of ``trials.lead_in_periods`` periods blends from the measured position (at rest) into the
trajectory with a quintic envelope, so nothing jumps at enable and trial 0 is measured in periodic
steady state.  Weights are carried from one trial to the next (the paper's "first learning",
"fourth learning"); the sensitivity sum of eq. (27) restarts with each trial.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Callable, Generator, NamedTuple

import numpy as np

from stack.config import config_hash
from stack.errors import ConfigError
from stack.feasibility import check_feasible
from stack.guard import RegressionGuard
from stack.loop import ControlLoop, SegmentResult
from stack.metrics import flattening_trial, trial_metrics
from stack.pacing import DeadlinePacer
from stack.progress import trial_text
from stack.errors import BusError
from stack.servoio import Fault, FaultCode, ServoIO
from stack.trajectory import Trajectory

Progress = Callable[[str], None]
log = logging.getLogger(__name__)


def lead_in(traj: Trajectory, theta0: np.ndarray, ticks: int, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired rows for the lead-in: θ0 + s(x)(θd(τ) − θ0), s the quintic smoothstep, τ ∈ [−L, 0)."""
    length = ticks * period_s
    tau = (np.arange(ticks) - ticks) * period_s
    pos, vel, _ = traj.sample(tau)
    x = ((tau + length) / length)[:, None]
    s = 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5
    ds = (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / length
    delta = pos - theta0[None, :]
    return theta0[None, :] + s * delta, ds * delta + s * vel


class Segment(NamedTuple):
    """One stretch of desired rows for ``ControlLoop.run_segment`` (``acc`` None: from ``vel``)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray | None
    nn_output: bool
    learning: bool
    pacer: DeadlinePacer | None


@dataclasses.dataclass
class TrialRecord:
    """One trial's outcome: its summary entry and its recorded time series (``None`` once it has
    been handed to the sink and is not one of the figures' trials: memory stays flat)."""

    summary: dict
    record: np.ndarray | None


class TrialRunner:
    """Runs the trials of one experiment on one ServoIO and collects their results."""

    def __init__(self, cfg: dict, io: ServoIO, *, realtime: bool = False,
                 progress: Progress | None = None, sink: Callable[[TrialRecord], None] | None = None) -> None:
        self.cfg = cfg
        self.io = io
        self.loop = ControlLoop(cfg, io)
        self.traj = Trajectory.from_config(cfg)
        self.peak_voltage, self.infeasible = check_feasible(cfg, self.loop.robot_model, self.traj,
                                                            self.loop.safety.volt_limit)
        self.period_s = self.loop.period_s
        self.realtime = realtime
        self.progress = progress or (lambda _msg: None)
        ticks = cfg["trials"]["periods_per_trial"] * self.traj.period_s / self.period_s
        self.ticks_per_trial = int(round(ticks))
        if self.ticks_per_trial < 2:
            raise ConfigError("a trial must last at least 2 control periods", "trials.periods_per_trial")
        self.lead_in_ticks = int(round(cfg["trials"]["lead_in_periods"] * self.traj.period_s / self.period_s))
        self.trials: list[TrialRecord] = []
        self.faults: list[Fault] = []
        self.trials_learned = 0
        self.lead_in_pacing: dict | None = None
        self.pacer: DeadlinePacer | None = None
        self.on_trial: Callable[[int, int, dict], None] | None = None   # after each trial: (k, N, summary)
        self.sink = sink                  # called as each trial ends (results.write_trial)
        self.keep_records = False         # True: every trial's record stays in memory (stack.api)
        self.weights_mismatch: str | None = None
        self.weights_unverified: str | None = None
        self.invocation: dict | None = None
        self.guard = RegressionGuard(cfg["controller"]["regression_guard"], self.loop.controller)
        #: callables run after every trial that ended without a fault, with the trial's number
        #: (experiments that change the plant between trials: tools/learning_suite.py's payload)
        self.after_trial: list[Callable[[int], None]] = []
        self.results_written = False       # set by execute(): the results set was swapped in

    def _pacer(self, ticks: int) -> DeadlinePacer | None:
        """The run's one pacer (real time only), sized for the whole run on first use."""
        if not self.realtime:
            return None
        if self.pacer is None:
            self.pacer = DeadlinePacer(self.period_s, ticks)
        return self.pacer

    def run(self, learning_trials: int) -> list[TrialRecord]:
        """Enable, lead in, run trial 0 (PD only) and ``learning_trials`` learning trials."""
        steps = self.steps(learning_trials)
        seg: SegmentResult | None = None
        while True:
            try:
                req = steps.send(seg)
            except StopIteration:
                return self.trials
            seg = self.loop.run_segment(req.pos, req.vel, nn_output=req.nn_output, learning=req.learning,
                                        pacer=req.pacer, acc_d=req.acc)

    def steps(self, learning_trials: int) -> Generator[Segment, SegmentResult, None]:
        """``run`` as a generator: yields each segment to run on the loop and takes its result, so
        that a batch of runners can run their segments together (``stack.batch``)."""
        loop = self.loop
        if self.realtime:
            self._pacer(self.lead_in_ticks + (learning_trials + 1) * self.ticks_per_trial + 1)
            loop.warm_up()
        if self.infeasible:
            self.progress(f"warning: {self.infeasible} (run anyway: --run-infeasible / trajectory.feasibility=warn)")
        theta0 = loop.start()
        if not loop.enabled:
            self.faults.extend(loop.faults)
            return
        if self.lead_in_ticks:
            self.progress(f"lead-in: {self.lead_in_ticks * self.period_s:.2f} s PD-only from the measured position")
            pos, vel = lead_in(self.traj, theta0, self.lead_in_ticks, self.period_s)
            seg = yield Segment(pos, vel, None, False, False, self._pacer(len(pos)))
            self.lead_in_pacing = seg.pacing
            if seg.fault is not None:
                self.faults.append(seg.fault)
                self.progress(f"lead-in stopped on fault: {seg.fault}")
                return
        ctl = loop.controller
        ctl.plan(*self.traj.sample(np.arange(self.ticks_per_trial) * self.period_s))
        guard = self.guard
        for trial in range(learning_trials + 1):
            output = trial > 0
            learning = output and guard.learning
            start = trial * self.ticks_per_trial
            t = (start + np.arange(self.ticks_per_trial)) * self.period_s
            pos, vel, acc = self.traj.sample(t)
            ctl.begin_trial(trial, self.ticks_per_trial, learning)
            guard.before_trial(trial, learning)
            seg = yield Segment(pos, vel, acc, output, learning, self._pacer(len(pos)))
            if learning and seg.ticks:
                self.trials_learned += 1
            rec = self._summarise(trial, learning, seg)
            self._keep(rec)
            log.info("trial %d done: %d ticks in %.3f s wall, rms error %s deg", trial, seg.ticks, seg.wall_s,
                     rec.summary["rms_position_error_deg"])
            if self.on_trial is not None:      # k/N, ETA (stack.progress)
                self.on_trial(trial + 1, learning_trials + 1, rec.summary)
            else:
                self.progress(trial_text(rec.summary))
            s = rec.summary
            if seg.fault is not None:
                self.faults.append(seg.fault)
                break
            note = guard.after_trial(trial, learning, s["rms_position_error_deg"])
            if note:
                s["regression_guard"] = note
                self.progress(note)
            for hook in self.after_trial:
                hook(trial)
            ctl.end_trial(trial < learning_trials and not loop.learning_frozen and guard.learning)

    def _keep(self, rec: TrialRecord) -> None:
        """Hand the trial to the sink; keep its record only while the figures may need it
        (trials 0 and 1, and the latest), so memory stays flat with the number of trials."""
        if self.sink is not None:
            self.sink(rec)
        if len(self.trials) > 2 and not self.keep_records:
            self.trials[-1].record = None
        self.trials.append(rec)

    def figure_trials(self) -> list[TrialRecord]:
        """The trials whose records are kept for the figures: 0, 1 and the last."""
        return [t for t in self.trials if t.record is not None]

    def _summarise(self, trial: int, learning: bool, seg: SegmentResult) -> TrialRecord:
        n = self.loop.n
        summary = {"trial": trial, "learning": learning, "ticks": seg.ticks, "wall_s": seg.wall_s,
                   **trial_metrics(seg.record, n),
                   "learned_norm": self.loop.controller.learned_norm(),
                   "faults": [seg.fault.as_dict()] if seg.fault is not None else []}
        if seg.stale_readings is not None:
            summary["stale_readings"] = seg.stale_readings
        if seg.pacing is not None:
            summary["realtime"] = seg.pacing
        stats = self.io.stats()
        if stats:
            summary["driver_stats"] = stats
        return TrialRecord(summary, seg.record)

    def summary(self) -> dict:
        rms = [t.summary["rms_position_error_deg"] for t in self.trials]
        out = {"config": self.cfg.get("_source", self.cfg.get("name")), "config_name": self.cfg["name"],
               "config_hash": config_hash(self.cfg), "driver": self.cfg["driver"]["name"], "period_s": self.period_s,
               "realtime": self.realtime, "ticks_per_trial": self.ticks_per_trial,
               "trials": [t.summary for t in self.trials],
               "learning_flattens_after_trial": flattening_trial(rms),
               "faults": [f.as_dict() for f in self.faults],
               "completed": not self.faults,
               "controller": self.loop.controller.kind,
               "learned_norm": self.loop.controller.learned_norm(),
               "trajectory_peak_voltage": [float(v) for v in self.peak_voltage],
               "trajectory_feasible": self.infeasible is None}
        if self.guard.enabled:
            out["regression_guard"] = self.guard.summary()
        if self.lead_in_pacing is not None:
            out["lead_in_realtime"] = self.lead_in_pacing
        if self.pacer is not None:
            out["realtime_run"] = self.pacer.report()
        from stack import __version__
        out["servostack_version"] = __version__
        out["driver_options"] = self.cfg["driver"]["options"]
        out["resolved_config"] = {k: v for k, v in self.cfg.items() if not k.startswith("_")}
        if self.invocation is not None:
            out["overrides"] = self.invocation["overrides"]
            out["invocation"] = self.invocation
        if self.weights_mismatch is not None:
            out["weights_mismatch_accepted"] = self.weights_mismatch
        if self.weights_unverified is not None:
            out["weights_unverified"] = self.weights_unverified
        return out


def build_runner(cfg: dict, io: ServoIO | None = None, *, realtime: bool = False,
                 weights: Path | str | None = None, progress: Progress | None = None,
                 accept_weights_mismatch: bool = False) -> TrialRunner:
    """Create the driver (by name, through the registry) and the trial runner; load resumed weights."""
    from drivers.registry import create_driver
    from stack import results

    if io is None:
        io = create_driver(cfg["driver"]["name"], cfg["robot"], dict(cfg["driver"]["options"]))
    try:
        runner = TrialRunner(cfg, io, realtime=realtime, progress=progress)
        if weights is not None:
            runner.weights_mismatch = results.resume_weights(runner, weights, accept_weights_mismatch)
            if runner.weights_mismatch is not None and progress is not None:
                progress(f"--weights: accepted although trained with another config: {runner.weights_mismatch}")
    except BaseException:
        io.close()
        raise
    return runner


def execute(runner: TrialRunner, trials: int | None = None, out_dir: Path | str | None = None,
            invocation: dict | None = None) -> dict:
    """Run the trials; whatever happens, disable and close the servo and write the results.

    Results go to ``out_dir`` as a unit (``stack.outdir``): each trial's CSV as the trial ends, the
    rest at the end, then the whole set swapped in.  A run that recorded no trial (it failed to
    start) never replaces existing results: it writes only into a new (or empty) folder, where its
    summary.json says why; ``runner.results_written`` says whether the set was swapped in.
    """
    from stack import results
    from stack.limits import check_run_memory
    from stack.outdir import ResultsDir

    count = runner.cfg["trials"]["count"] if trials is None else trials
    log.info("run %s: %d learning trials after trial 0, driver %s, %s", runner.cfg["name"], count,
             runner.cfg["driver"]["name"], "real time" if runner.realtime else "simulated time")
    check_run_memory(runner.cfg, count, runner.realtime, trials_key="trials")
    runner.invocation = invocation
    writer = ResultsDir(out_dir) if out_dir is not None else None
    if writer is not None:
        runner.sink = lambda rec: results.write_trial(writer, runner.cfg, rec, runner.loop.n)
    io = runner.io
    wall0 = time.perf_counter()
    started_ns = time.time_ns() - 100_000_000        # file times use a coarser clock
    try:
        runner.run(count)
    except BaseException as exc:       # DriveError at open, a bug: the run did not complete
        runner.faults.append(Fault(FaultCode.BUS if isinstance(exc, BusError) else FaultCode.DRIVE_INTERNAL,
                                   None, f"{type(exc).__name__}: {exc}"))
        raise
    finally:
        try:
            io.disable()
        finally:
            io.close()
        summary = runner.summary()
        summary["run_wall_s"] = time.perf_counter() - wall0
        written = writer is not None and (bool(runner.trials) or writer.fresh())
        if written:
            try:
                results.finish_results(writer, runner, summary, started_ns)
            finally:
                writer.discard()          # after a commit: nothing left to discard
        elif writer is not None:
            writer.discard()
        runner.results_written = written
        if written:
            log.info("results written to %s", out_dir)
    return summary


def run_experiment(cfg: dict, io: ServoIO | None = None, trials: int | None = None,
                   out_dir: Path | str | None = None, *, realtime: bool = False, weights: Path | str | None = None,
                   progress: Progress | None = None) -> dict:
    """Run an experiment end to end and return its summary (written to ``out_dir`` if given)."""
    runner = build_runner(cfg, io, realtime=realtime, weights=weights, progress=progress)
    return execute(runner, trials, out_dir)
