"""``servostack sweep``: one run per point of a grid (or a random sample of it), one table.

    servostack sweep CONFIG --grid key=v1,v2,... [--grid ...] [--random N --seed S] [--trials N]
                     [--set key=VALUE ...] [--out DIR] [--engine auto|batch|process] [--jobs J]
                     [--batch B] [--metric NAME] [--quiet]

Each ``--grid`` names a config key exactly as ``--set`` does, and its values (comma-separated;
commas inside ``[...]`` or quotes belong to the value, so ``--grid controller.pid.kp=[0.5,0.1],[0.6,0.1]``
has two values).  The points are the cartesian product of the grids, in order (the last key
varies fastest), or ``--random N`` of them drawn without replacement with ``numpy``'s generator
seeded by ``--seed``.  Every value goes through the one ``--set`` path (``stack.config``): a bad key
or value is refused before anything runs (exit 2, naming the ``--grid`` key).

Each point is an ordinary run (trial 0 PD only, then ``--trials`` learning trials, as
``servostack run``).  Points whose config the batch engine covers (``stack.batch``: the in-process
simulated AdeptOne, the paper's nn controller, a low-pass velocity estimate) run together, up to
``--batch`` robots per compiled call on all cores; the others run one process per point over the
local cores (``--jobs``).  The table is the same either way (``--engine process`` forces the
fallback): a batched robot's results are a single run's bit for bit (tests/test_batch.py,
tests/test_sweep.py), and do not depend on how the points are cut into batches.  Each point runs
its own ``trials.count`` (a grid key like any other) unless ``--trials`` sets one for all.

Written to ``--out`` (default ``results/sweep_<name>``) as one results set (``stack.outdir``):
``summary.json`` (the points' rows and the sweep's description), ``sweep.csv`` (one row per point:
its overrides, then the last trial's metrics per joint and trial 0's RMS error), and ``sweep.png``
(the metric over each swept key; needs matplotlib, the ``plots`` extra: said so when absent).
Progress: ``[k/N]`` with an ETA on stderr.  Exit 0 when the sweep ran (points that stopped on a
fault are rows with their fault), 2 on bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from stack import limits
from stack.cli_tools import number_in
from stack.errors import ConfigError

METRICS = ("rms_position_error_deg", "max_position_error_deg", "rms_velocity_error_deg_s",
           "nn_effort_share", "rms_voltage")
MAX_POINTS = 100_000
#: the largest grid ``--random`` draws from (numpy's sampler takes 64-bit sizes)
MAX_GRID = 2 ** 62


# ----------------------------------------------------------------------------- the grid


def split_values(text: str) -> list[str]:
    """Split on the commas that are not inside brackets, braces or quotes."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(specs: Sequence[str]) -> list[tuple[str, list[str]]]:
    """``key=v1,v2,...`` per ``--grid``; the keys' syntax checked as ``--set`` checks it."""
    from stack.config import parse_override

    grid: list[tuple[str, list[str]]] = []
    for spec in specs:
        if not isinstance(spec, str) or "=" not in spec:
            raise ConfigError(f"expected key=v1,v2,..., got {spec!r}", "--grid")
        key, _, raw = spec.partition("=")
        key = key.strip()
        values = split_values(raw)
        if not raw.strip() or any(not v for v in values):
            raise ConfigError(f"expected comma-separated values, got {raw!r}", f"--grid {key}")
        if any(key == k for k, _v in grid):
            raise ConfigError("given twice", f"--grid {key}")
        for v in values:
            try:
                parse_override(f"{key}={v}")
            except ConfigError as exc:     # the message without the key and --set it names already
                msg = str(exc).removeprefix(f"{exc.key}: ") if exc.key else str(exc)
                msg = msg.removeprefix(f"--set {limits.clip(key, 40)}: ").removeprefix("--set").lstrip(": ")
                raise ConfigError(msg, f"--grid {key}") from None
        grid.append((key, values))
    if not grid:
        raise ConfigError("at least one --grid key=v1,v2,... is needed", "--grid")
    return grid


def grid_points(grid: list[tuple[str, list[str]]], random_n: int | None = None, seed: int = 0) -> list[list[str]]:
    """The points as ``--set`` strings: the cartesian product (last key fastest), or ``random_n``
    of its points drawn without replacement (in grid order)."""
    size = 1
    for _k, values in grid:
        size *= len(values)
    if random_n is None and size > MAX_POINTS:
        raise ConfigError(f"{size} points is more than {MAX_POINTS}; use --random N", "--grid")
    if random_n is not None:
        if size > MAX_GRID:
            raise ConfigError(f"{size:.3g} points is more than --random can draw from ({MAX_GRID:.3g})", "--grid")
        if not 1 <= random_n <= size:
            raise ConfigError(f"expected 1..{size} (the grid's points), got {random_n}", "--random")
        chosen = np.sort(np.random.default_rng(seed).choice(size, size=random_n, replace=False))
    else:
        chosen = range(size)
    lengths = [len(v) for _k, v in grid]
    points = []
    for flat in chosen:
        idx, rest = [], int(flat)
        for n in reversed(lengths):
            idx.append(rest % n)
            rest //= n
        idx.reverse()
        points.append([f"{key}={values[i]}" for (key, values), i in zip(grid, idx)])
    return points


def load_points(path: str, base: list[str], grid: list[tuple[str, list[str]]],
                points: list[list[str]]) -> list[dict]:
    """Every point's config through the one ``--set`` validation path (``stack.config``); an error
    names the ``--grid`` key whose value it is."""
    from stack.config import load_config, load_raw

    raw = load_raw(path)
    keys = [k for k, _v in grid]
    checked: set[str] = set()
    for key, values in grid:             # each value alone first: the error names its own key
        for v in values:
            try:
                load_config(path, base + [f"{key}={v}"], raw=raw)
            except ConfigError as exc:
                raise ConfigError(f"value {v!r}: {exc}", f"--grid {key}") from None
            checked.add(f"{key}={v}")
    cfgs = []
    for sets in points:
        try:
            cfgs.append(load_config(path, base + sets, raw=raw))
        except ConfigError as exc:       # a combination refused (the values were each fine)
            raise ConfigError(f"the point {' '.join(sets)}: {exc}", f"--grid {keys[-1]}") from None
    return cfgs


# ----------------------------------------------------------------------------- running


def batchable(cfg: dict) -> bool:
    """Whether the batch engine covers a point's config (``stack.batch.pack.unfusable`` decides
    for the built loop; this is the same test on the config, before anything is built)."""
    ctl, robot = cfg["controller"], cfg["robot"]
    return (cfg["driver"]["name"] == "sim" and ctl["kind"] == "nn" and robot["joints"] == 2
            and not robot.get("model", {}).get("urdf") and ctl["velocity"]["kind"] in ("lowpass", "backward_difference")
            and ctl["dynamics_model"] == "exact")


def row(index: int, overrides: list[str], summary: dict) -> dict:
    """The table's row of one point: its overrides, then the last trial's metrics and trial 0's
    RMS error (the PD-only reference)."""
    from stack.config import parse_override

    out: dict[str, Any] = {"point": index}
    for text in overrides:
        parts, value = parse_override(text)
        out[".".join(parts)] = value
    trials = summary["trials"]
    last = trials[-1] if trials else None
    out["completed"] = bool(summary["completed"])
    out["fault"] = summary["faults"][0]["message"] if summary["faults"] else ""
    out["trials_run"] = len(trials)
    for m in METRICS:
        out[m] = list(last[m]) if last else None
    out["pd_rms_position_error_deg"] = list(trials[0]["rms_position_error_deg"]) if trials else None
    out["learned_norm"] = float(summary["learned_norm"])
    return out


def _drop_record(rec: Any) -> None:
    rec.record = None          # a sweep keeps no time series: memory stays flat with the batch


def _close(runner: Any) -> None:
    try:
        runner.io.disable()
    finally:
        runner.io.close()


@contextlib.contextmanager
def _naming_point(number: int, point: list[str]) -> Iterator[None]:
    """A ConfigError raised while a point is built or run names the point (its number, overrides)."""
    try:
        yield
    except ConfigError as exc:
        raise ConfigError(str(exc), f"point {number} ({' '.join(point)})") from None


def run_point(job: tuple[dict, int | None]) -> dict:
    """One point's resolved config run in this process, the ordinary way (the process fallback's
    worker); returns its summary."""
    from stack.runner import build_runner

    cfg, trials = job
    runner = build_runner(cfg)
    runner.sink = _drop_record
    try:
        runner.run(cfg["trials"]["count"] if trials is None else trials)
    finally:
        _close(runner)
    return runner.summary()


def run_sweep(points: list[list[str]], cfgs: list[dict], trials: int | None, *,
              engine: str = "auto", jobs: int = 2, batch: int = 256,
              progress: Callable[[int, int], None] | None = None, numbers: list[int] | None = None) -> list[dict]:
    """Run every point on this machine; the rows in point order (the same whatever the engine).
    ``numbers``: the points' numbers in the whole sweep (default 0, 1, ...)."""
    from stack.batch.engine import run_trials
    from stack.runner import build_runner

    rows: list[dict | None] = [None] * len(points)
    numbers = list(range(len(points))) if numbers is None else numbers
    done = 0
    on_batch = [i for i, c in enumerate(cfgs) if engine != "process" and batchable(c)]
    elsewhere = [i for i in range(len(points)) if i not in set(on_batch)]
    for start in range(0, len(on_batch), batch):
        chunk = on_batch[start:start + batch]
        runners = []
        try:
            for i in chunk:
                with _naming_point(numbers[i], points[i]):
                    r = build_runner(cfgs[i])
                r.sink = _drop_record
                runners.append(r)
            run_trials(runners, [cfgs[i]["trials"]["count"] if trials is None else trials for i in chunk])
        finally:
            for r in runners:
                _close(r)
        for i, r in zip(chunk, runners):
            rows[i] = row(numbers[i], points[i], r.summary())
        done += len(chunk)
        if progress:
            progress(done, len(points))
    if elsewhere:
        jobs_list = [(cfgs[i], trials) for i in elsewhere]
        if jobs > 1 and len(elsewhere) > 1:
            import multiprocessing as mp
            with mp.get_context("spawn").Pool(min(jobs, len(elsewhere))) as pool:
                results = pool.imap(run_point, jobs_list)
                for i in elsewhere:
                    with _naming_point(numbers[i], points[i]):
                        summary = next(results)
                    rows[i] = row(numbers[i], points[i], summary)
                    done += 1
                    if progress:
                        progress(done, len(points))
        else:
            for i, job in zip(elsewhere, jobs_list):
                with _naming_point(numbers[i], points[i]):
                    summary = run_point(job)
                rows[i] = row(numbers[i], points[i], summary)
                done += 1
                if progress:
                    progress(done, len(points))
    return [r for r in rows if r is not None]


# ----------------------------------------------------------------------------- the table


def csv_text(rows: list[dict], joints: int) -> str:
    """One line per point: the overrides (a list value as JSON), then each metric per joint
    (``_j1``, ``_j2`` ...)."""
    if not rows:
        return ""
    per_joint = set(METRICS) | {"pd_rms_position_error_deg"}
    head: list[str] = []
    for key in rows[0]:
        head += [f"{key}_j{j + 1}" for j in range(joints)] if key in per_joint else [key]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for r in rows:
        line: list[Any] = []
        for key, value in r.items():
            if key in per_joint:
                line += list(value) if value is not None else [""] * joints
            else:             # a list-valued override (per-joint gains) is one column, as JSON
                line.append(json.dumps(value) if isinstance(value, (list, dict)) else value)
        w.writerow(line)
    return buf.getvalue()


def figure(rows: list[dict], keys: list[str], metric: str, path: Path) -> str | None:
    """The metric (per joint) over each swept key, one panel per key; None, or why it was not drawn."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "figure skipped: matplotlib is not installed (pip install 'servostack[plots]')"
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4), squeeze=False)
    for ax, key in zip(axes[0], keys):
        labels = sorted({json.dumps(r[key]) for r in rows},
                        key=lambda s: (0, json.loads(s)) if isinstance(json.loads(s), (int, float)) else (1, s))
        numeric = all(isinstance(json.loads(s), (int, float)) and not isinstance(json.loads(s), bool) for s in labels)
        for j in range(len(rows[0][metric] or [0])):
            xs, ys = [], []
            for r in rows:
                if r[metric] is None:
                    continue
                xs.append(r[key] if numeric else labels.index(json.dumps(r[key])))
                ys.append(r[metric][j])
            ax.scatter(xs, ys, s=10, alpha=0.5, label=f"joint {j + 1}")
            best = {}
            for x, y in zip(xs, ys):
                best[x] = min(best.get(x, np.inf), y)
            bx = sorted(best)
            ax.plot(bx, [best[x] for x in bx], lw=1)
        if not numeric:
            ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
        ax.set_xlabel(key, fontsize=8)
        ax.set_ylabel(f"{metric} (last trial)", fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle(f"sweep: {len(rows)} points (dots: every point; line: the best at each value)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


# ----------------------------------------------------------------------------- the command


def add_parser(sub: Any) -> Callable[[argparse.Namespace], int]:
    """Add ``sweep`` to the command line's subparsers; returns its handler."""
    sw = sub.add_parser("sweep", help="run a grid (or a random sample) of --set values; one table")
    sw.add_argument("config")
    sw.add_argument("--grid", action="append", default=[], metavar="dotted.key=V1,V2,...",
                    help="a key and its values (repeat for more keys: the cartesian product)")
    sw.add_argument("--random", type=int, metavar="N", help="N points drawn from the grid (without replacement)")
    sw.add_argument("--seed", type=number_in(0, 2**63 - 1, integer=True), default=0,
                    help="seed of --random (default 0)")
    sw.add_argument("--trials", type=int, help="learning trials after trial 0 (default trials.count)")
    sw.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE",
                    help="override a key for every point")
    sw.add_argument("--out", help="results directory (default results/sweep_<config name>)")
    sw.add_argument("--engine", choices=("auto", "batch", "process"), default="auto",
                    help="auto: the batch engine where it applies, else a process per point; process: always")
    sw.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="processes of the fallback; Ray: workers (tasks at once)")
    sw.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: this machine's cores; ray: Ray tasks (servostack[ray]), see docs/scale.md")
    sw.add_argument("--address", help="Ray: the address of a running cluster (default: a local one started "
                                      "for the sweep)")
    sw.add_argument("--batch", type=int, default=256, help="robots per compiled batch call (default 256)")
    sw.add_argument("--metric", default="rms_position_error_deg", choices=METRICS, help="the figure's metric")
    sw.add_argument("--quiet", action="store_true", help="no progress lines")
    return cmd_sweep


def progress_line(t0: float, done: int, total: int, what: str) -> None:
    """``[k/N] WHAT, elapsed, ETA`` on stderr: the progress of a sweep or a tuning run."""
    from stack.progress import _fmt_s
    elapsed = time.perf_counter() - t0
    eta = "" if done >= total else f", ETA {_fmt_s(elapsed / done * (total - done))}"
    print(f"[{done}/{total}] {what}, {_fmt_s(elapsed)}{eta}", file=sys.stderr, flush=True)


def _eta(t0: float) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        progress_line(t0, done, total, "points done")
    return show


def study_setup(args: argparse.Namespace, trials: int | None, trials_flag: str, prefix: str,
                counts: Sequence[tuple[str, int, int, int]]) -> tuple[dict, Path]:
    """The common start of ``sweep`` and ``tune``: the base config (CONFIG and ``--set``) loaded and
    checked, the learning-trial count checked as ``trials.count`` is, each ``(flag, value, low, high)``
    in range, and the results directory (``--out``, or ``results/<prefix>_<config name>``) validated."""
    from stack.config import load_config
    from stack.outdir import validate_out
    from stack.schema import TRIALS

    limits.check_path(args.config, "config")
    base_cfg = load_config(args.config, list(args.set))
    if trials is not None:
        TRIALS.fields["count"].validate(trials, trials_flag, {})
    for flag, value, low, high in counts:
        if not low <= value <= high:
            raise ConfigError(f"expected {low}..{high}, got {value}", flag)
    out = validate_out(limits.check_path(args.out, "--out"), "--out") if args.out else \
        validate_out(Path("results") / f"{prefix}_{base_cfg['name']}", "name")
    return base_cfg, out


def cmd_sweep(args: argparse.Namespace) -> int:
    from drivers.registry import looked_up_once
    from stack.outdir import ResultsDir

    base_cfg, out = study_setup(args, args.trials, "--trials", "sweep",
                                (("--jobs", args.jobs, 1, 100_000), ("--batch", args.batch, 1, 100_000)))
    grid = parse_grid(args.grid)
    points = grid_points(grid, args.random, args.seed)
    with looked_up_once():
        cfgs = load_points(args.config, list(args.set), grid, points)
    limits.check_run_memory(base_cfg, args.trials, False,
                            trials_key="--trials" if args.trials is not None else "trials.count")
    if args.address is not None and args.backend != "ray":
        raise ConfigError("only with --backend ray", "--address")
    on_batch = sum(1 for c in cfgs if args.engine != "process" and batchable(c))
    t0 = time.perf_counter()
    if not args.quiet:
        print(f"servostack sweep: {base_cfg['name']}, {len(points)} points ({on_batch} on the batch engine, "
              f"{len(points) - on_batch} one process each)", file=sys.stderr, flush=True)
    show = None if args.quiet else _eta(t0)
    if args.backend == "ray":
        from stack.sweep_ray import run_ray
        rows = run_ray(points, cfgs, args.trials, engine=args.engine, workers=args.jobs, batch=args.batch,
                       address=args.address, progress=show)
    else:
        with looked_up_once():
            rows = run_sweep(points, cfgs, args.trials, engine=args.engine, jobs=args.jobs, batch=args.batch,
                             progress=show)
    wall = time.perf_counter() - t0
    keys = [k for k, _v in grid]
    joints = base_cfg["robot"]["joints"]
    doc = {"kind": "servostack-sweep", "config": args.config, "config_name": base_cfg["name"], "backend": args.backend,
           "overrides": list(args.set), "grid": {k: v for k, v in grid}, "random": args.random,
           "seed": args.seed if args.random is not None else None, "trials": args.trials,
           "points": len(rows), "on_batch_engine": on_batch, "wall_s": wall, "rows": rows}
    writer = ResultsDir(out)
    try:
        writer.write("summary.json", lambda fh: json.dump(doc, fh, indent=1, default=str))
        writer.write("sweep.csv", lambda fh: fh.write(csv_text(rows, joints)))
        note = figure(rows, keys, args.metric, writer.path() / "sweep.png")
        if note is None:
            writer.adopt("sweep.png")
        writer.commit()
    finally:
        writer.discard()
    done = [r for r in rows if r[args.metric] is not None]
    best = sorted(done, key=lambda r: float(np.mean(r[args.metric])))[:5]
    lines = [f"{len(rows)} points in {wall:.1f} s ({len(rows) / wall:.1f} points/s); "
             f"{sum(1 for r in rows if not r['completed'])} stopped on a fault",
             f"best by mean {args.metric} (last trial):"]
    for r in best:
        lines.append("  " + " ".join(f"{k}={json.dumps(r[k])}" for k in keys) + "  ->  "
                     + ", ".join(f"{v:.4f}" for v in r[args.metric]))
    if note:
        lines.append(note)
    lines.append(f"results written to {out}/ (summary.json, sweep.csv{'' if note else ', sweep.png'})")
    print("\n".join(lines))
    return 0
