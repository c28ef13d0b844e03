"""``servostack tune``: search a space of ``--set`` values for the best metric (Optuna batched, or Ray Tune).

    servostack tune CONFIG --space SPACE.yaml [--metric rms_position_error_deg] [--trials N]
                    [--learning-trials K] [--batch B] [--seed S] [--set key=VALUE ...] [--out DIR]
                    [--backend local|ray] [--workers W] [--address ADDR]

``SPACE.yaml`` maps config keys (as ``--set`` names them) to a range or a list::

    controller.network.lambda: {low: 0.001, high: 0.1, log: true}
    controller.sensitivity.window_s: {low: 0.05, high: 2.0}
    controller.pid.kv: {choices: [[0.8, 0.3], [1.0, 0.4]]}
    trials.lead_in_periods: {low: 1, high: 3, int: true}

Optuna's TPE sampler (seeded by ``--seed``; the optional ``tune`` extra) proposes ``--batch``
points at a time (ask), the points run together on the batch engine (``stack.sweep.run_sweep``:
one compiled call per segment for all of them, a process per point where the engine does not
apply), and their metric goes back (tell).  The metric is the mean over joints of the last
trial's ``--metric``; a point that stopped on a fault is a failed trial.  This local backend is
deterministic for a seed.  ``--backend ray`` runs the same search on Ray Tune instead
(``stack.tune_ray``: one Ray Tune trial per point, ``--workers`` at once, on a local instance or the
cluster at ``--address``); it spreads over a cluster where the local one batches on one machine.

Written to ``--out`` (default ``results/tune_<name>``) as one results set: ``best.yaml`` - a config
fragment that ``extends:`` CONFIG with the ``--set`` overrides and the best point's values
(``servostack run DIR/best.yaml`` reruns it; another config may ``extends:`` it) - and
``summary.json`` (every trial: its values, metric, state).  Bad input -> exit 2 naming the key.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from stack.cli_tools import number_in
from stack.errors import ConfigError
from stack.sweep import METRICS, run_sweep

_RANGE_KEYS = {"low", "high", "log", "int"}


def load_space(path: str, config: str, base: list[str]) -> dict[str, dict]:
    """The search space, each key and bound or choice checked through the one ``--set`` path."""
    from stack import limits
    from stack.config import load_config, load_raw
    from stack.yamlload import load_yaml

    p = limits.check_path(path, "--space")
    doc = load_yaml(limits.read_bounded(p, "--space", limits.MAX_CONFIG_BYTES, "space file"), key="--space",
                    source=limits.show_path(p))
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{limits.show_path(p)}: expected a mapping of config keys to ranges or choices",
                          "--space")
    raw = load_raw(config)
    space: dict[str, dict] = {}
    for key, spec in doc.items():
        where = f"--space {key}"
        if not isinstance(spec, dict) or not (("choices" in spec) ^ ("low" in spec or "high" in spec)):
            raise ConfigError("expected {low: .., high: .. [, log: true] [, int: true]} or {choices: [...]}", where)
        if "choices" in spec:
            if set(spec) != {"choices"} or not isinstance(spec["choices"], list) or not spec["choices"]:
                raise ConfigError("expected {choices: [v1, v2, ...]} (a non-empty list)", where)
            values = list(spec["choices"])
        else:
            unknown = set(spec) - _RANGE_KEYS
            if unknown:
                raise ConfigError(f"unknown field {sorted(unknown)[0]!r} (expected low, high, log, int)", where)
            low, high = spec.get("low"), spec.get("high")
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (low, high)) \
                    or not low < high or (spec.get("log") and low <= 0):
                raise ConfigError(f"expected numbers low < high (low > 0 with log), got {low!r}, {high!r}", where)
            if spec.get("int") and not (float(low).is_integer() and float(high).is_integer()):
                raise ConfigError("int: low and high must be whole numbers", where)
            values = [low, high]
        for v in values:
            try:
                load_config(config, base + [f"{key}={json.dumps(v)}"], raw=raw)
            except ConfigError as exc:
                raise ConfigError(f"value {json.dumps(v)}: {exc}", where) from None
        space[str(key)] = dict(spec)
    return space


def _suggest(trial: Any, key: str, spec: dict) -> Any:
    if "choices" in spec:       # Optuna's categorical needs plain values: suggest the index
        return spec["choices"][trial.suggest_categorical(key, list(range(len(spec["choices"]))))]
    if spec.get("int"):
        return trial.suggest_int(key, int(spec["low"]), int(spec["high"]), log=bool(spec.get("log")))
    return trial.suggest_float(key, float(spec["low"]), float(spec["high"]), log=bool(spec.get("log")))


def _nested(sets: dict[str, Any]) -> dict:
    out: dict = {}
    for key, value in sets.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def point_sets(chosen: dict[str, Any]) -> list[str]:
    """A point's values as the ``--set`` overrides that load it."""
    return [f"{key}={json.dumps(v)}" for key, v in chosen.items()]


def record(r: dict, sets: list[str], metric: str) -> dict:
    """One point's record in ``summary.json`` (either backend): its number, values (as the ``--set``
    path read them), score (the mean over joints of the last trial's metric; None for a point that
    stopped on a fault), the metric per joint and how it ended."""
    from stack.config import parse_override

    ok = r["completed"] and r[metric] is not None
    values = {".".join(parts): value for parts, value in map(parse_override, sets)}
    return {"trial": r["point"], "values": values,
            "score": float(np.mean(r[metric])) if ok else None, metric: r[metric],
            "completed": r["completed"], "fault": r["fault"]}


def tune(config: str, base: list[str], space: dict[str, dict], *, metric: str, trials: int,
         learning_trials: int | None, batch: int, seed: int,
         progress: Callable[[int, int, float], None] | None = None) -> tuple[dict | None, list[dict]]:
    """Run the search; returns the best record (None if every point faulted) and every record."""
    import optuna

    from drivers.registry import looked_up_once
    from stack.config import load_config, load_raw

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    raw = load_raw(config)
    records: list[dict] = []
    with looked_up_once():
        while len(records) < trials:
            asked = [study.ask() for _ in range(min(batch, trials - len(records)))]
            points, cfgs = [], []
            for t in asked:
                sets = point_sets({key: _suggest(t, key, spec) for key, spec in space.items()})
                points.append(sets)
                cfgs.append(load_config(config, base + sets, raw=raw))
            rows = run_sweep(points, cfgs, learning_trials, batch=batch, jobs=os.cpu_count() or 1,
                             numbers=list(range(len(records), len(records) + len(asked))))
            for t, r, sets in zip(asked, rows, points):
                rec = record(r, sets, metric)
                if rec["score"] is not None:
                    study.tell(t, rec["score"])
                else:
                    study.tell(t, state=optuna.trial.TrialState.FAIL)
                records.append(rec)
            if progress:
                best = min((x["score"] for x in records if x["score"] is not None), default=float("nan"))
                progress(len(records), trials, best)
    return best_record(records), records


def best_record(records: list[dict]) -> dict | None:
    """The record of the lowest score (the first such trial on a tie); None if every point faulted."""
    done = [x for x in records if x["score"] is not None]
    return min(done, key=lambda x: (x["score"], x["trial"])) if done else None


def add_parser(sub: Any) -> Callable[[argparse.Namespace], int]:
    """Add ``tune`` to the command line's subparsers; returns its handler."""
    tp = sub.add_parser("tune", help="search a space of --set values for the best metric (Optuna batched, or Ray Tune)")
    tp.add_argument("config")
    tp.add_argument("--space", required=True, metavar="SPACE.yaml", help="keys -> {low, high[, log, int]} or {choices}")
    tp.add_argument("--metric", default="rms_position_error_deg", choices=METRICS)
    tp.add_argument("--trials", type=int, default=64, help="points to try (default 64)")
    tp.add_argument("--learning-trials", type=int, help="learning trials per point (default trials.count)")
    tp.add_argument("--batch", type=int, default=32, help="points proposed and run together (default 32)")
    tp.add_argument("--seed", type=number_in(0, 2**63 - 1, integer=True), default=0)
    tp.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: Optuna, batched on this machine; ray: Ray Tune (servostack[ray]), docs/scale.md")
    tp.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="Ray Tune: trials at once (default: this machine's cores)")
    tp.add_argument("--address", help="Ray Tune: the address of a running cluster (default: a local one)")
    tp.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE")
    tp.add_argument("--out", help="results directory (default results/tune_<config name>)")
    tp.add_argument("--quiet", action="store_true")
    return cmd_tune


def cmd_tune(args: argparse.Namespace) -> int:
    from stack.outdir import ResultsDir
    from stack.sweep import progress_line, study_setup
    from stack.yamlload import dump_yaml

    _base_cfg, out = study_setup(args, args.learning_trials, "--learning-trials", "tune",
                                 (("--trials", args.trials, 1, 100_000), ("--batch", args.batch, 1, 100_000),
                                  ("--workers", args.workers, 1, 100_000)))
    if args.backend == "ray":
        from stack.sweep_ray import import_ray
        import_ray("ray.tune")
    else:
        if args.address is not None:
            raise ConfigError("only with --backend ray", "--address")
        try:
            import optuna  # noqa: F401
        except ImportError:
            raise ConfigError("Optuna is not installed (pip install 'servostack[tune]')", "tune") from None
    space = load_space(args.space, args.config, list(args.set))
    t0 = time.perf_counter()

    def show(done: int, total: int, best: float) -> None:
        progress_line(t0, done, total, f"points, best {args.metric} {best:.4f}")

    if args.backend == "ray":
        from stack.tune_ray import tune_ray
        records = tune_ray(args.config, list(args.set), space, metric=args.metric, trials=args.trials,
                           learning_trials=args.learning_trials, seed=args.seed, workers=args.workers,
                           address=args.address, progress=None if args.quiet else show)
        best = best_record(records)
    else:
        best, records = tune(args.config, list(args.set), space, metric=args.metric, trials=args.trials,
                             learning_trials=args.learning_trials, batch=args.batch, seed=args.seed,
                             progress=None if args.quiet else show)
    wall = time.perf_counter() - t0
    source = Path(args.config)
    extends = str(source.resolve()) if source.exists() else args.config
    doc = {"kind": "servostack-tune", "config": args.config, "backend": args.backend,
           "overrides": list(args.set), "space": space,
           "metric": args.metric, "seed": args.seed, "trials": len(records), "wall_s": wall,
           "best": best, "records": records}
    writer = ResultsDir(out)
    try:
        writer.write("summary.json", lambda fh: json.dump(doc, fh, indent=1, default=str))
        if best is not None:
            from stack.config import parse_override
            sets = {".".join(parse_override(s)[0]): parse_override(s)[1] for s in args.set}
            sets.update(best["values"])
            head = (f"# servostack tune: the best of {len(records)} points by {args.metric} (mean over joints, "
                    f"last trial): {best['score']:.6g} {best[args.metric]}\n")
            fragment = {"extends": extends, **_nested(sets)}
            writer.write("best.yaml", lambda fh: fh.write(head + dump_yaml(fragment)))
        writer.commit()
    finally:
        writer.discard()
    failed = sum(1 for r in records if r["score"] is None)
    if best is None:
        print(f"no point completed ({failed} stopped on a fault); summary.json written to {out}/")
        return 1
    print(f"{len(records)} points in {wall:.1f} s, {failed} stopped on a fault; best {args.metric} "
          f"{best['score']:.4f} (per joint {', '.join(f'{v:.4f}' for v in best[args.metric])}) at "
          + " ".join(f"{k}={json.dumps(v)}" for k, v in best["values"].items())
          + f"\nresults written to {out}/ (best.yaml: servostack run {out}/best.yaml)")
    return 0
