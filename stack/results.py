"""Writing a run's results: ``summary.json``, one time-series CSV per trial, weights, figures.

Layout of ``--out DIR``:

* ``summary.json`` - the schema of DESIGN.md ("Command line and results");
* ``trial_<k>.csv`` - t_s, then per joint θd, θ (deg), θ̇d, θ̇ estimated (deg/s), u_l, u_n, u (V);
* ``weights.json`` - the trained network (``stack.weights``), written only by a run that ended
  without a fault, so a failed run never replaces the last good weights (another learning
  controller writes its learned state to ``controller_state.json``);
* ``fig7_positions.png`` ... ``fig10_inputs_joint2.png`` (one inputs figure per joint),
  ``errors.png``, ``learning_curves.png`` - when matplotlib is installed (``stack.figures``; else
  a warning says how to get them; ``servostack plot DIR`` draws them later from the files).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from stack.atomic import write_json_atomic
from stack.config import config_hash
from stack.loop import SIGNALS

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


def write_results(out: Path, runner, summary: dict) -> None:
    """Write everything a run produced into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    cfg, n = runner.cfg, runner.loop.n
    decimate = cfg["output"]["decimate"]
    if cfg["output"]["timeseries"]:
        header = ",".join(csv_header(n))
        for rec in runner.trials:
            data = to_output_units(rec.record[::decimate], n)
            np.savetxt(out / f"trial_{rec.summary['trial']}.csv", data, delimiter=",", header=header,
                       comments="", fmt="%.9g")
    ctl = runner.loop.controller
    if not runner.faults and runner.trials and ctl.learns:
        guard = runner.guard
        if guard.enabled and guard.best_state is not None:   # resume from the best (regression guard)
            final = ctl.state()
            ctl.load_state(guard.best_state)
            ctl.save(out / ctl.state_file, config_hash=config_hash(cfg), trials_learned=runner.trials_learned)
            ctl.load_state(final)
            summary["weights_trial"] = guard.best_trial
        else:
            ctl.save(out / ctl.state_file, config_hash=config_hash(cfg), trials_learned=runner.trials_learned)
        summary["weights"] = ctl.state_file
    if cfg["output"]["figures"] and runner.trials:
        from stack.figures import write_figures
        summary["figures"] = write_figures(out, runner.trials, n, summary=summary)
    write_json_atomic(out / "summary.json", _clean(summary), indent=1, allow_nan=False, default=str)


def resume_weights(runner, path: Path | str) -> None:
    """Load a weights (learned state) file into the runner's controller (``servostack run --weights FILE``)."""
    runner.trials_learned = runner.loop.controller.load(path)
