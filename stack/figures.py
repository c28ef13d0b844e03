"""Figures of one run or of several: the paper's Figs. 7-10, an error panel and learning curves.

Every figure is drawn from :class:`TrialData` - one trial's time series in output units (deg,
deg/s, V; the columns of ``trial_<k>.csv``) - so the same code plots a run that just finished
(``stack.results``) and a results folder read back from its files (``servostack plot``):

* ``fig7_positions``: per joint, the planned trajectory θd (black dashed, drawn on top so no
  trace hides it) and θ of each chosen trial (paper Fig. 7);
* ``fig8_velocities``: the same for θ̇d and the estimated θ̇ (Fig. 8);
* ``errors``: the position error θd − θ per joint (the 0.1° errors are invisible at ±45°);
* ``fig9_inputs_joint1``, ``fig10_inputs_joint2``, ... one per joint, any number of joints:
  (a) u = u_l + u_n (eq. 8), (b) u_l (PD, eq. 9), (c) u_n (network, eq. 10) (Figs. 9, 10);
* ``learning_curves``: RMS position error and the network's share of the voltage per trial, from
  ``summary.json`` (one line per folder when comparing).

One panel per joint; legends sit outside the axes, below the panels.  matplotlib is the ``plots``
extra: :func:`require_matplotlib` says so in one line when it is missing.
"""
from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from stack import limits
from stack.errors import ConfigError, ServostackError

log = logging.getLogger(__name__)

FORMATS = ("png", "svg", "pdf")
SIGNALS = ("theta_d", "theta", "theta_dot_d", "theta_dot", "u_l", "u_n", "u")   # = stack.loop.SIGNALS
MISSING = "matplotlib is not installed: pip install 'servostack[plots]' (or pip install matplotlib)"


class MissingExtra(ServostackError):
    """An optional dependency a command needs is not installed (exit 1, one line)."""


@dataclasses.dataclass
class TrialData:
    """One trial's time series in output units: ``cols[name]`` is ticks × joints (deg, deg/s, V)."""

    run: str                 # the run's label (results folder name), '' for a single run
    trial: int
    learning: bool
    t: np.ndarray            # time in trial [s], starting at 0
    cols: dict[str, np.ndarray]

    @property
    def joints(self) -> int:
        return self.cols["theta"].shape[1]

    @property
    def label(self) -> str:
        what = "PD only" if not self.learning else "learning"
        return f"{self.run + ': ' if self.run else ''}trial {self.trial} ({what})"


def from_record(record: np.ndarray, joints: int, trial: int, learning: bool, run: str = "") -> TrialData:
    """A recorded segment (``stack.loop`` record: rad, rad/s, V) as TrialData."""
    from stack.results import to_output_units
    out = to_output_units(record, joints)
    return _split(out, joints, trial, learning, run)


def _split(table: np.ndarray, joints: int, trial: int, learning: bool, run: str) -> TrialData:
    table = np.atleast_2d(table)
    t = table[:, 0] - table[0, 0] if len(table) else table[:, 0]
    cols = {name: table[:, 1 + i * joints:1 + (i + 1) * joints] for i, name in enumerate(SIGNALS)}
    return TrialData(run, trial, learning, t, cols)


def read_trial_csv(path: Path, trial: int, learning: bool, run: str = "") -> TrialData:
    """``trial_<k>.csv`` (header: t_s, then per joint θd, θ, θ̇d, θ̇, u_l, u_n, u) as TrialData."""
    header = path.read_text(encoding="utf-8").split("\n", 1)[0].split(",")
    if not header or header[0] != "t_s" or (len(header) - 1) % len(SIGNALS):
        raise ConfigError(f"{path}: not a servostack trial file (header {','.join(header[:3])}...)", "RESULTS")
    joints = (len(header) - 1) // len(SIGNALS)
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:                   # truncated, a ragged row, a cell that is no number
        raise ConfigError(f"{path}: damaged trial file ({limits.clip(str(exc), 100)})", "RESULTS") from None
    if table.size == 0:
        table = np.zeros((0, len(header)))          # a trial stopped before its first tick
    elif table.shape[1] != len(header):
        raise ConfigError(f"{path}: damaged trial file ({table.shape[0]} rows of {table.shape[1]} columns, "
                          f"the header has {len(header)})", "RESULTS")
    return _split(table, joints, trial, learning, run)


@dataclasses.dataclass
class ResultsFolder:
    """A results folder (``servostack run --out``): its summary and where its trial files are."""

    path: Path
    summary: dict

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def trial_numbers(self) -> list[int]:
        return [t["trial"] for t in self.summary.get("trials", [])]

    def trial(self, k: int, run: str = "") -> TrialData:
        entry = next((t for t in self.summary["trials"] if t["trial"] == k), None)
        if entry is None:
            raise ConfigError(f"{self.path}: no trial {k} (trials: {self.trial_numbers})", "--trials")
        csv = self.path / f"trial_{k}.csv"
        if not csv.is_file():
            raise ConfigError(f"{csv}: missing (was the run made with output.timeseries: false?)", "RESULTS")
        return read_trial_csv(csv, k, bool(entry["learning"]), run)


def open_results(path: str | Path) -> ResultsFolder:
    """Read ``summary.json`` of a results folder; one clear line if it is not one."""
    p = Path(path)
    f = p / "summary.json"
    if not f.is_file():
        raise ConfigError(f"{p}: not a results folder (no summary.json)", "RESULTS")
    try:
        summary = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{f}: cannot read: {exc}", "RESULTS") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("trials"), list):
        raise ConfigError(f"{f}: no 'trials' list", "RESULTS")
    return ResultsFolder(p, summary)


def default_trials(numbers: Sequence[int], comparing: bool) -> list[int]:
    """The paper's choice: PD only, first and last learning trial (comparing: first and last)."""
    if not numbers:
        return []
    pick = [numbers[0]] + ([numbers[1]] if len(numbers) > 1 and not comparing else []) + [numbers[-1]]
    return list(dict.fromkeys(pick))


def parse_trials(text: str | None, numbers: Sequence[int]) -> list[int] | None:
    """``--trials 0,1,last`` -> trial numbers (``last`` = the folder's last trial)."""
    if text is None:
        return None
    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        if item == "last":
            if numbers:
                out.append(numbers[-1])
        elif item.isdigit():
            out.append(int(item))
        else:
            raise ConfigError(f"expected trial numbers or 'last', comma-separated, got {text!r}", "--trials")
    return list(dict.fromkeys(out))


# ----------------------------------------------------------------------------- drawing


def require_matplotlib() -> Any:
    """pyplot on the Agg backend, or MissingExtra naming the extra to install."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise MissingExtra(MISSING) from None
    return plt


def _style(k: int, td: TrialData) -> dict:
    if not td.learning:
        return {"ls": ":", "lw": 1.4}
    return {"ls": "-", "lw": 1.0 if k % 2 else 1.3}


def _panels(plt, rows: int, title: str, height: float = 2.3):
    fig, axes = plt.subplots(rows, 1, figsize=(7.5, 1.3 + height * rows), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _finish(plt, fig, axes, out: Path, stem: str, formats: Sequence[str], written: list[str],
            xlabel: str = "time in trial [s]") -> None:
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    handles, labels = axes[0].get_legend_handles_labels()
    ncol = max(1, min(len(labels), 3))
    rows = -(-len(labels) // ncol)
    height = fig.get_figheight()
    # a fixed layout (constrained layout costs more than the drawing): the legend sits below the
    # axes, outside them, so it never covers a curve
    fig.subplots_adjust(left=0.14, right=0.98, top=1 - 0.5 / height, hspace=0.15,
                        bottom=(0.55 + 0.17 * rows) / height)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=7, frameon=False,
                   bbox_to_anchor=(0.5, 0.01))
    for fmt in formats:
        name = f"{stem}.{fmt}"
        fig.savefig(out / name, dpi=110)
        written.append(name)
    plt.close(fig)


def draw_trials(out: Path, trials: Sequence[TrialData], formats: Sequence[str] = ("png",)) -> list[str]:
    """Figs. 7-10 analogues and the error panel for ``trials`` (one run or several); file names."""
    plt = require_matplotlib()
    out.mkdir(parents=True, exist_ok=True)
    if not trials:
        return []
    joints = max(td.joints for td in trials)
    ref = trials[-1]
    written: list[str] = []
    for fig_no, (what, plan, meas, unit) in ((7, ("positions", "theta_d", "theta", "deg")),
                                              (8, ("velocities", "theta_dot_d", "theta_dot", "deg/s"))):
        fig, axes = _panels(plt, joints, f"Fig. {fig_no} analogue: planned joint {what} and tracking results")
        for j, ax in enumerate(axes):
            for k, td in enumerate(trials):
                if j < td.joints:
                    ax.plot(td.t, td.cols[meas][:, j], label=td.label, **_style(k, td))
            if j < ref.joints:       # planned: drawn last, on top, thin and dashed
                ax.plot(ref.t, ref.cols[plan][:, j], "k--", lw=0.9, zorder=5, label="planned")
            ax.set_ylabel(f"joint {j + 1} [{unit}]")
        _finish(plt, fig, axes, out, f"fig{fig_no}_{what}", formats, written)
    fig, axes = _panels(plt, joints, "Position error θd − θ")
    for j, ax in enumerate(axes):
        for k, td in enumerate(trials):
            if j < td.joints:
                ax.plot(td.t, td.cols["theta_d"][:, j] - td.cols["theta"][:, j], label=td.label, **_style(k, td))
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"joint {j + 1} error [deg]")
    _finish(plt, fig, axes, out, "errors", formats, written)
    for j in range(joints):
        fig, axes = _panels(plt, 3, f"Fig. {9 + j} analogue: control inputs of joint {j + 1}", height=2.0)
        for ax, sig, title in zip(axes, ("u", "u_l", "u_n"),
                                  ("(a) u = u_l + u_n", "(b) u_l (PD)", "(c) u_n (network)")):
            for k, td in enumerate(trials):
                if j < td.joints:
                    ax.plot(td.t, td.cols[sig][:, j], label=td.label, **_style(k, td))
            ax.set_ylabel(f"{title} [V]")
        _finish(plt, fig, axes, out, f"fig{9 + j}_inputs_joint{j + 1}", formats, written)
    return written


def draw_learning_curves(out: Path, runs: Sequence[tuple[str, dict]], formats: Sequence[str] = ("png",)) -> list[str]:
    """RMS position error and network share per trial, per joint, one line per run (label, summary)."""
    plt = require_matplotlib()
    runs = [(label, s) for label, s in runs if s.get("trials")]
    if not runs:
        return []
    joints = max(len(s["trials"][0]["rms_position_error_deg"]) for _, s in runs)
    fig, axes = _panels(plt, 2 * joints, "Learning curves (trial 0: PD only)", height=1.8)
    for label, s in runs:
        k = [t["trial"] for t in s["trials"]]
        for j in range(joints):
            rms = [t["rms_position_error_deg"][j] if j < len(t["rms_position_error_deg"]) else None
                   for t in s["trials"]]
            share = [t["nn_effort_share"][j] if j < len(t["nn_effort_share"]) else None for t in s["trials"]]
            axes[2 * j].plot(k, [np.nan if v is None else v for v in rms], "o-", ms=3, label=label or "run")
            axes[2 * j + 1].plot(k, [np.nan if v is None else v for v in share], "o-", ms=3,
                                 label=label or "run")
    for j in range(joints):
        axes[2 * j].set_ylabel(f"joint {j + 1}\nrms error [deg]")
        axes[2 * j].set_yscale("log")
        axes[2 * j + 1].set_ylabel(f"joint {j + 1}\nnn share")
        axes[2 * j + 1].set_ylim(-0.02, 1.02)
    from matplotlib.ticker import MaxNLocator
    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    written: list[str] = []
    _finish(plt, fig, axes, out, "learning_curves", formats, written, xlabel="trial")
    return written


def write_figures(out: Path, trials: list, joints: int, formats: Sequence[str] = ("png",),
                  summary: dict | None = None) -> list[str]:
    """The figures of a run that just finished (``stack.results``): the paper's choice of trials
    (PD only, first and last learning), and the learning curves when ``summary`` is given.
    Without matplotlib: nothing written and a warning saying how to get them."""
    try:
        require_matplotlib()
    except MissingExtra as exc:
        log.warning("figures not written: %s", exc)
        return []
    picked = default_trials([t.summary["trial"] for t in trials], comparing=False)
    by_no = {t.summary["trial"]: t for t in trials}
    data = [from_record(by_no[k].record, joints, k, by_no[k].summary["learning"]) for k in picked]
    written = draw_trials(out, data, formats)
    if summary is not None:
        written += draw_learning_curves(out, [("", summary)], formats)
    return written
