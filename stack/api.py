"""The Python API for notebooks and scripts: load a config, run it, get the traces back as arrays.

    from stack import api
    cfg = api.load("paper_simulation", {"trials.count": 2, "trajectory.period_s": 1.0})
    res = api.run(cfg)                       # or api.run("paper_simulation", trials=4, out="results/p")
    res.trials[-1].error[:, 0]               # θd − θ of joint 1 in the last trial [deg]
    res.rms_position_error_deg               # trials × joints
    api.open_results("results/p")            # the same RunResult, read back from a results folder

Everything ``servostack run`` does happens here too (same runner, same files when ``out`` is
given); nothing is printed unless ``progress=True``.  Units are those of the trial CSVs: angles in
deg, velocities in deg/s, voltages in V, time in s from the start of the trial.  Errors are the
stack's own exceptions (``stack.errors``): ``ConfigError`` for a bad key, ``DriveError`` for a
drive that does not answer.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from stack.loop import SIGNALS
from stack.servoio import ServoIO

__all__ = ["load", "run", "open_results", "RunResult", "TrialTrace", "SIGNALS"]

Overrides = Iterable[str] | Mapping[str, Any] | None


def _override_strings(overrides: Overrides) -> list[str]:
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):     # values are data: JSON is YAML, so --set reads them back
        return [f"{key}={json.dumps(value)}" for key, value in overrides.items()]
    if isinstance(overrides, str):
        return [overrides]
    return list(overrides)


def load(config: str | os.PathLike = "paper_simulation", overrides: Overrides = None,
         *, driver: str | None = None) -> dict:
    """A validated config: a file or a shipped config's name, with overrides (``{"a.b": value}`` or
    ``["a.b=VALUE", ...]`` as ``--set``); ``driver`` switches the driver (its options start empty)."""
    from stack.config import load_config
    sets = _override_strings(overrides)
    cfg = load_config(config, sets)
    if driver and driver != cfg["driver"]["name"]:
        cfg = load_config(config, [f"driver.name={driver}", "driver.options={}", *sets])
    return cfg


@dataclasses.dataclass
class TrialTrace:
    """One trial: its ``summary.json`` entry and its time series (ticks, or ticks × joints)."""

    trial: int
    learning: bool
    summary: dict
    t: np.ndarray
    theta_d: np.ndarray
    theta: np.ndarray
    theta_dot_d: np.ndarray
    theta_dot: np.ndarray
    u_l: np.ndarray
    u_n: np.ndarray
    u: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """Position error θd − θ [deg] (eq. 11's e, in degrees)."""
        return self.theta_d - self.theta

    @property
    def joints(self) -> int:
        return self.theta.shape[1]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"t": self.t, **{name: getattr(self, name) for name in SIGNALS}}


def _trace(table: np.ndarray, joints: int, entry: dict) -> TrialTrace:
    t = table[:, 0] - table[0, 0] if len(table) else table[:, 0]
    blocks = {name: table[:, 1 + i * joints:1 + (i + 1) * joints] for i, name in enumerate(SIGNALS)}
    return TrialTrace(int(entry["trial"]), bool(entry["learning"]), entry, t, **blocks)


@dataclasses.dataclass
class RunResult:
    """A run: ``summary`` (the ``summary.json`` document), one :class:`TrialTrace` per trial,
    ``out`` (the results folder, if any) and the network's weights ``W``, ``V`` (None if unknown)."""

    summary: dict
    trials: list[TrialTrace]
    out: Path | None = None
    W: np.ndarray | None = None
    V: np.ndarray | None = None

    @property
    def completed(self) -> bool:
        return bool(self.summary.get("completed", not self.summary.get("faults")))

    @property
    def faults(self) -> list[dict]:
        return list(self.summary.get("faults", []))

    def trial(self, k: int) -> TrialTrace:
        for tr in self.trials:
            if tr.trial == k:
                return tr
        raise KeyError(f"no trial {k} (trials: {[tr.trial for tr in self.trials]})")

    def _per_trial(self, key: str) -> np.ndarray:
        return np.array([[np.nan if v is None else v for v in tr.summary[key]] for tr in self.trials], dtype=float)

    @property
    def rms_position_error_deg(self) -> np.ndarray:
        """trials × joints: the learning curve."""
        return self._per_trial("rms_position_error_deg")

    @property
    def nn_effort_share(self) -> np.ndarray:
        """trials × joints: RMS(u_n) / (RMS(u_l) + RMS(u_n))."""
        return self._per_trial("nn_effort_share")


def run(config: str | os.PathLike | dict = "paper_simulation", overrides: Overrides = None, *,
        trials: int | None = None, out: str | os.PathLike | None = None, driver: str | None = None,
        realtime: bool = False, weights: str | os.PathLike | None = None, io: ServoIO | None = None,
        progress: bool = False) -> RunResult:
    """Run an experiment (trial 0 PD only, then ``trials`` learning trials; default the config's
    ``trials.count``) and return its :class:`RunResult`; the files are written to ``out`` if given.

    ``config`` is a validated config (:func:`load`) or a file / shipped name loaded with
    ``overrides``.  ``io`` runs on a ServoIO you built (a wrapped or your own driver) instead of
    the config's driver.  A run that stops on a fault returns normally: see ``result.faults``."""
    from stack.runner import build_runner, execute
    from stack.results import _clean, to_output_units

    cfg = config if isinstance(config, dict) else load(config, overrides, driver=driver)
    say = (lambda msg: print(msg, flush=True)) if progress else None
    runner = build_runner(cfg, io, realtime=realtime, weights=weights, progress=say)
    runner.keep_records = True         # the traces are returned: keep every trial's record
    summary = _clean(execute(runner, trials, out))
    n = runner.loop.n
    traces = [_trace(to_output_units(rec.record, n), n, rec.summary) for rec in runner.trials]
    net = runner.loop.network          # None for a controller without the paper's network
    W, V = (net.W.copy(), net.V.copy()) if net is not None else (None, None)
    return RunResult(summary, traces, Path(out) if out is not None else None, W, V)


def open_results(folder: str | os.PathLike) -> RunResult:
    """Read a results folder (``summary.json``, ``trial_<k>.csv``, ``weights.json``) back."""
    from stack.figures import open_results as _open, read_trial_csv
    res = _open(folder)
    traces = []
    for entry in res.summary["trials"]:
        csv = res.path / f"trial_{entry['trial']}.csv"
        if csv.is_file():
            td = read_trial_csv(csv, entry["trial"], entry["learning"])
            traces.append(TrialTrace(int(entry["trial"]), bool(entry["learning"]), entry, td.t,
                                     **{name: td.cols[name] for name in SIGNALS}))
    W = V = None
    wfile = res.path / "weights.json"
    if wfile.is_file():
        doc = json.loads(wfile.read_text(encoding="utf-8"))
        W, V = (np.asarray(doc[k], dtype=float) if k in doc else None for k in ("W", "V"))
    return RunResult(res.summary, traces, res.path, W, V)
