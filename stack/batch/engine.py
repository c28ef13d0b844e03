"""Run segments of many control loops in one compiled call, and trial runners as a batch.

``run_segments(loops, segments)`` is ``ControlLoop.run_segment`` for B loops at once: their state is
gathered into struct-of-arrays (``stack.batch.pack``), the kernel (``stack.batch.kernel``) runs
every robot's ticks (in parallel over robots for B > 1), the state goes back into each loop, and
each robot that faulted is driven to its safe state by its own loop (``ControlLoop.safe_stop``:
0 V, disabled, learning frozen, the fault latched) while the others go on.  ``fused_segment`` is
the same for one loop: the fused single-robot tick behind ``ControlLoop.run_segment``.

``run_trials(runners, N)`` drives B :class:`stack.runner.TrialRunner` s through their trials
(``TrialRunner.steps``) in lockstep: each round, every runner still going hands over its next
segment and all of them run in one call.  Runners whose loop the kernel does not cover run their
segments on the per-call path in the same round, so a batch gives the same results whatever it
holds.  The robots the lanes kernel covers (``stack.batch.lanes``) run there, robot-inner; the rest
robot after robot on the single robot's kernel.  Each runner's results are those of a single run with
its config, bit for bit, whatever batch it is in (tests/test_batch.py, tests/test_lanes.py).

``wall_s`` of a batched trial is the robot's share of the batch's wall time (the batch's wall time
× its ticks / all robots' ticks).
"""
from __future__ import annotations

import os
import time
from typing import Sequence

import numba
import numpy as np

from stack.batch import kernel as K
from stack.batch import lanes
from stack.batch.pack import gather, kernel_args, ready, robot_args, scatter, signature, unfusable
from stack.loop import ControlLoop, SegmentResult
from stack.servoio import Fault, FaultCode

Rows = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, bool]
#: batches the lanes kernel covers run robot-inner (``stack.batch.lanes``); False: robot after robot
LANES = os.environ.get("SERVOSTACK_LANES", "1") != "0"


def _fault(loop: ControlLoop, number: int, joint: int) -> Fault:
    if number == K.LEARNED_NOT_FINITE:
        return Fault(FaultCode.NON_FINITE, None, "learned state (network weights) not finite")
    if number == K.COMMAND_NOT_FINITE:
        return Fault(FaultCode.NON_FINITE, None, "non-finite command written")
    return loop._describe(Fault(loop.safety.fault_code(number), int(joint), ""))


def run_segments(loops: Sequence[ControlLoop], segments: Sequence[Rows], *, parallel: bool | None = None,
                 record: bool = True, batch: bool = True) -> list[SegmentResult]:
    """One segment per loop - ``(pos, vel, vel_cmp, acc, nn_output, learning)``, the inputs
    ``ControlLoop.run_segment`` prepares - on the kernel; every loop must be fusable (``unfusable``).
    ``parallel``: threads over robots (default: when there is more than one).  ``batch``: the
    robots the lanes kernel covers run there (``stack.batch.lanes``, even one alone, so a robot's
    results never depend on the batch it is in); False: the single robot's kernel for every robot
    (the fused tick of ``servostack run``)."""
    loops = list(loops)
    stale0 = [L.encoder.stale.copy() for L in loops]
    args = gather(loops, list(segments), record)
    threaded = len(loops) > 1 if parallel is None else parallel
    wall0 = time.perf_counter()
    on_lanes, rest = lanes.groups(args) if batch and LANES else ([], np.arange(len(loops)))
    if threaded and rest.size:
        args["active"][:] = False
        args["active"][rest] = True
        K.run_batch(*kernel_args(args))
    else:
        for r in rest:
            K.robot_segment(*robot_args(args, int(r)))
    for rows in on_lanes:
        for r in lanes.run(args, rows, numba.get_num_threads() if threaded else 1):
            K.robot_segment(*robot_args(args, int(r)))     # a robot that faulted: again, exactly
    wall = time.perf_counter() - wall0
    scatter(loops, args)
    status = args["status"]
    total = max(1, int(status[:, K.ST_TICKS].sum()))
    out = []
    for r, L in enumerate(loops):
        done, number, joint = (int(v) for v in status[r])
        fault = None
        if number:
            fault = _fault(L, number, joint)
            L.safe_stop(fault)
        rec = args["rec"][r, :done] if record else args["rec"][r]
        out.append(SegmentResult(done, wall * done / total, fault, rec, None,
                                 [int(v) for v in L.encoder.stale - stale0[r]]))
    return out


def fused_segment(loop: ControlLoop, pos_d: np.ndarray, vel_d: np.ndarray, vel_cmp: np.ndarray,
                  acc_d: np.ndarray, nn_output: bool, learning: bool) -> SegmentResult | None:
    """The segment in one compiled call, or None if the loop is not one the kernel covers."""
    if not ready(loop) or unfusable(loop) is not None:
        return None
    return run_segments([loop], [(pos_d, vel_d, vel_cmp, acc_d, nn_output, learning)], batch=False)[0]


def run_trials(runners: Sequence, learning_trials: int | Sequence[int], *, parallel: bool | None = None) -> None:
    """Run every runner's trials (``TrialRunner.run``), their segments batched (module docstring);
    ``learning_trials``: one count for all, or each runner's own."""
    counts = [learning_trials] * len(runners) if isinstance(learning_trials, int) else list(learning_trials)
    if len(counts) != len(runners):
        raise ValueError(f"{len(counts)} trial counts for {len(runners)} runners")
    steps = [r.steps(n) for r, n in zip(runners, counts)]
    pending: dict[int, object] = {}
    for i, gen in enumerate(steps):
        try:
            pending[i] = next(gen)
        except StopIteration:
            pass
    while pending:
        batch, single = [], []
        for i, req in pending.items():
            loop = runners[i].loop
            fusable = req.pacer is None and ready(loop) and unfusable(loop) is None
            (batch if fusable else single).append(i)
        results: dict[int, SegmentResult] = {}
        for i in single:
            req = pending[i]
            results[i] = runners[i].loop.run_segment(req.pos, req.vel, nn_output=req.nn_output,
                                                     learning=req.learning, pacer=req.pacer, acc_d=req.acc)
        groups: dict[tuple, list[int]] = {}
        for i in batch:                       # one kernel call per shape of state (network, window)
            groups.setdefault(signature(runners[i].loop), []).append(i)
        for group in groups.values():
            rows = []
            for i in group:
                loop, req = runners[i].loop, pending[i]
                learning = req.learning and not loop.learning_frozen
                acc, vel_cmp = loop.segment_rows(req.vel, req.acc)
                rows.append((req.pos, req.vel, vel_cmp, acc, req.nn_output or learning, learning))
            for i, seg in zip(group, run_segments([runners[i].loop for i in group], rows, parallel=parallel)):
                results[i] = seg
        for i, seg in results.items():
            try:
                pending[i] = steps[i].send(seg)
            except StopIteration:
                del pending[i]
