"""``servostack plot RESULTS [RESULTS ...] [--trials 0,1,last] [--format png,svg,pdf] [--out DIR]``.

Re-draws the figures of ``stack.figures`` from results folders' files (``summary.json`` and
``trial_<k>.csv``).  One folder: its PD-only, first and last learning trial (or ``--trials``),
written into the folder (or ``--out``).  Several folders: a comparison - the chosen trials of
every folder in the same panels, labelled by folder, and their learning curves - written to
``--out`` (default ``./comparison``).  Without matplotlib: one line naming the extra, exit 1.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stack.errors import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="figures from results folders (summary.json + trial CSVs); "
                                    "several folders: a comparison")
    p.add_argument("results", nargs="+", metavar="RESULTS", help="results folder(s) of servostack run --out")
    p.add_argument("--trials", metavar="K,K,...", help="trials to draw, comma-separated; 'last' = the last "
                                                       "(default: 0, 1, last; comparing: 0, last)")
    p.add_argument("--format", default="png", metavar="FMT[,FMT]",
                   help="png, svg, pdf or several, comma-separated (default png)")
    p.add_argument("--out", metavar="DIR", help="where to write (default: the folder; comparing: ./comparison)")


def _formats(text: str) -> list[str]:
    from stack.figures import FORMATS
    fmts = [f.strip().lower().lstrip(".") for f in text.split(",") if f.strip()]
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise ConfigError(f"expected {', '.join(FORMATS)} (comma-separated), got {text!r}", "--format")
    return list(dict.fromkeys(fmts))


def plot(results: list[str | Path], trials: str | None = None, formats: str = "png",
         out: str | Path | None = None) -> tuple[Path, list[str]]:
    """Draw the figures; returns the output folder and the files written."""
    from stack import figures
    fmts = _formats(formats)
    folders = [figures.open_results(r) for r in results]
    figures.require_matplotlib()
    comparing = len(folders) > 1
    names = [f.name for f in folders]
    if comparing and len(set(names)) < len(names):          # same folder name in different places
        names = [str(f.path) for f in folders]
    dest = Path(out) if out else (Path("comparison") if comparing else folders[0].path)
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"{dest} exists and is not a directory", "--out")
    data = []
    for name, f in zip(names, folders):
        pick = figures.parse_trials(trials, f.trial_numbers) or figures.default_trials(f.trial_numbers, comparing)
        data += [f.trial(k, name if comparing else "") for k in pick]
    written = figures.draw_trials(dest, data, fmts)
    written += figures.draw_learning_curves(dest, [(n if comparing else "", f.summary)
                                                   for n, f in zip(names, folders)], fmts)
    return dest, written


def cmd_plot(args: argparse.Namespace) -> int:
    from stack.cli_tools import emit_json, want_json
    dest, written = plot(args.results, args.trials, args.format, args.out)
    if want_json(args):
        emit_json({"out": str(dest), "figures": written})
    else:
        for name in written:
            print(dest / name)
    print(f"{len(written)} figures written to {dest}/", file=sys.stderr)
    return 0
