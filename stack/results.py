"""Writing a run's results: ``summary.json``, one time-series CSV per trial, weights, figures.

The set is written as a unit (``stack.outdir``): into a new sibling directory, each trial's CSV
as the trial ends (so no trial's record stays in memory), then swapped in whole.

Layout of ``--out DIR``:

* ``summary.json`` - the schema of DESIGN.md ("Command line and results");
* ``trial_<k>.csv`` - t_s, then per joint θd, θ (deg), θ̇d, θ̇ estimated (deg/s), u_l, u_n, u (V);
* ``weights.json`` - the trained network (``stack.weights``), written only by a run that ended
  without a fault, so a failed run never replaces the last good weights (it keeps the folder's;
  another learning controller writes its learned state to ``controller_state.json``);
* ``config.yaml`` - the resolved config (every default filled), which reproduces the run;
* ``fig7_positions.png`` ... ``fig10_inputs_joint2.png`` (one inputs figure per joint),
  ``errors.png``, ``learning_curves.png`` - when matplotlib is installed (``stack.figures``; else
  a warning says how to get them; ``servostack plot DIR`` draws them later from the files).
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from stack.config import config_hash
from stack.errors import WeightsError
from stack.limits import show_path
from stack.loop import SIGNALS
from stack.outdir import ResultsDir
from stack.weights import mismatch, read_json_bounded, unverifiable
from stack.yamlload import dump_yaml

UNITS = {"theta_d": "deg", "theta": "deg", "theta_dot_d": "deg_s", "theta_dot": "deg_s",
         "u_l": "V", "u_n": "V", "u": "V"}


def csv_header(joints: int) -> list[str]:
    return ["t_s"] + [f"{name}_{UNITS[name]}_{j + 1}" for name in SIGNALS for j in range(joints)]


def to_output_units(record: np.ndarray, joints: int) -> np.ndarray:
    """Angles and velocities in degrees; volts unchanged."""
    out = record.copy()
    out[:, 1:1 + 4 * joints] = np.degrees(out[:, 1:1 + 4 * joints])
    return out


def _clean(value):
    """Replace NaN/inf by None so summary.json stays strict JSON."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def write_trial(writer: ResultsDir, cfg: dict, rec, joints: int) -> None:
    """One trial's time series, written into the new results set as soon as the trial ends."""
    if not cfg["output"]["timeseries"]:
        return
    data = to_output_units(rec.record[::cfg["output"]["decimate"]], joints)
    header = ",".join(csv_header(joints))
    writer.write(f"trial_{rec.summary['trial']}.csv",
                 lambda fh: np.savetxt(fh, data, delimiter=",", header=header, comments="", fmt="%.9g"))


def _json(doc) -> Callable:
    return lambda fh: json.dump(doc, fh, indent=1, allow_nan=False, default=str)


def finish_results(writer: ResultsDir, runner, summary: dict, started_ns: int = 0) -> None:
    """Weights, figures, the resolved config and summary.json into the new set, then swap it in.

    The weights are the network of a run that ended without a fault; a run that faulted keeps the
    folder's previous ``weights.json`` (hard-linked into the new set: the last good weights are
    never lost), and says so in ``summary.json`` (``weights_from_previous_run``).  Files the run
    wrote into the existing folder since ``started_ns`` (a CAN log) are carried into the new set.
    """
    cfg, n = runner.cfg, runner.loop.n
    ctl = runner.loop.controller
    if not runner.faults and runner.trials and ctl.learns:
        save = dict(config_hash=config_hash(cfg), trials_learned=runner.trials_learned,
                    meta={"robot": cfg["robot"], "controller": cfg["controller"]})
        guard = runner.guard
        if guard.enabled and guard.best_state is not None:   # resume from the best (regression guard)
            final = ctl.state()
            ctl.load_state(guard.best_state)
            ctl.save(writer.path() / ctl.state_file, **save)
            ctl.load_state(final)
            summary["weights_trial"] = guard.best_trial
        else:
            ctl.save(writer.path() / ctl.state_file, **save)
        writer.adopt(ctl.state_file)
        summary["weights"] = ctl.state_file
    elif ctl.learns and _keep_previous_weights(writer, ctl.state_file):
        summary["weights"] = ctl.state_file
        summary["weights_from_previous_run"] = True
    if cfg["output"]["figures"] and runner.trials:
        from stack.figures import write_figures
        summary["figures"] = write_figures(writer.path(), runner.figure_trials(), n, summary=summary)
        for name in summary["figures"]:
            writer.adopt(name)
    resolved = {k: v for k, v in cfg.items() if not k.startswith("_")}
    writer.write("config.yaml", lambda fh: fh.write(
        "# the resolved config of this run (servostack run config.yaml reproduces it)\n"
        + dump_yaml(resolved)))
    carried = writer.carry_files_written_since(started_ns)
    if carried:
        summary["carried_files"] = carried
    writer.write("summary.json", _json(_clean(summary)))
    writer.commit()


def _keep_previous_weights(writer: ResultsDir, name: str) -> bool:
    old = writer.out / name
    if os.path.islink(old) or not os.path.isfile(old):
        return False
    target = writer.path() / name
    try:
        os.link(old, target, follow_symlinks=False)
    except OSError:
        shutil.copy2(old, target, follow_symlinks=False)
        writer.adopt(name)
    return True


def resume_weights(runner, path: Path | str, accept_mismatch: bool = False) -> str | None:
    """Load a weights (learned state) file into the runner's controller (``servostack run --weights FILE``).

    The file is read bounded first (``stack.limits``: a regular file under the cap, integers of
    bounded length) and compared with the config: refused (WeightsError, one line saying what
    differs) when it was trained with another robot or controller, unless ``accept_mismatch``
    (``--accept-weights-mismatch``); returns the difference that was accepted, or None.
    """
    doc = read_json_bounded(path)
    digest = config_hash(runner.cfg)
    diff = mismatch(doc, runner.cfg, digest) if isinstance(doc, dict) else None
    if diff is not None and not accept_mismatch:
        raise WeightsError(f"{show_path(path)} was trained with another config: {diff} "
                           "(--accept-weights-mismatch loads it anyway)", "--weights")
    runner.trials_learned = runner.loop.controller.load(path)
    warning = unverifiable(doc, digest) if isinstance(doc, dict) else None
    if warning is not None:
        runner.progress(f"--weights: {warning}")
        runner.weights_unverified = warning
    return diff
