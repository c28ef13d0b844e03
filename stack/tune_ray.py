"""``servostack tune --backend ray``: the same search on Ray Tune (the optional ``ray`` extra).

Each point of the search is one Ray Tune trial: a function trainable that loads CONFIG with the
base ``--set`` overrides and the point's values (the one ``--set`` path), runs it as
``servostack run`` does (``stack.sweep.run_sweep``, one point, one numba thread) and reports the
mean over joints of the last trial's metric as ``score``.  A point that stopped on a fault reports
``score = inf`` (and is a failed record, ``score: null``, in ``summary.json``).  The searcher is
Ray Tune's ``OptunaSearch`` (TPE, seeded by ``--seed``) where Optuna is installed, else its random
search (``BasicVariantGenerator``, seeded); ``--workers`` trials run at once, on a local Ray
instance started for the run or on the cluster at ``--address`` (whose nodes need servostack and
any file the config names at the same path: docs/scale.md).

Deterministic for a seed with ``--workers 1``.  With more, which points the searcher proposes
depends on which trials have finished when it asks (TPE learns from the finished ones), as in any
asynchronous search; every point's metric is still that of a single run of its values.

The local backend (``stack.tune``) runs each generation of points together on the batch engine
and is the faster one on one machine; Ray Tune's trial-per-actor model is the one that spreads
over a cluster.  Ray Tune's own files go to a temporary directory and are dropped: the results are
``summary.json`` and ``best.yaml``, written by ``stack.tune`` exactly as for the local backend.
"""
from __future__ import annotations

import logging
import os
import tempfile
from typing import Any, Callable

import numpy as np


def _param_space(tune: Any, space: dict[str, dict]) -> dict[str, Any]:
    """Our space (``stack.tune.load_space``) as Ray Tune's: ranges as (log)uniform or (log)randint
    (``randint``'s upper bound is exclusive, ours inclusive), choices as the index of the choice."""
    out: dict[str, Any] = {}
    for key, spec in space.items():
        if "choices" in spec:
            out[key] = tune.choice(list(range(len(spec["choices"]))))
        elif spec.get("int"):
            low, high = int(spec["low"]), int(spec["high"])
            out[key] = tune.lograndint(low, high + 1) if spec.get("log") else tune.randint(low, high + 1)
        else:
            low, high = float(spec["low"]), float(spec["high"])
            out[key] = tune.loguniform(low, high) if spec.get("log") else tune.uniform(low, high)
    return out


def chosen_values(params: dict[str, Any], space: dict[str, dict]) -> dict[str, Any]:
    """A Ray Tune trial's config as the point's ``--set`` values (a choice index -> the choice)."""
    out: dict[str, Any] = {}
    for key, spec in space.items():
        value = params[key]
        if "choices" in spec:
            value = spec["choices"][int(value)]
        elif spec.get("int"):
            value = int(value)
        else:
            value = float(value)
        out[key] = value
    return out


def _evaluate(params: dict[str, Any], *, config: str, base: list[str], space: dict[str, dict], metric: str,
              learning_trials: int | None) -> None:
    """The trainable: one point run as a single ``servostack run`` (on whichever node Ray chose)."""
    import numba
    from ray import tune

    from drivers.registry import looked_up_once
    from stack.config import load_config
    from stack.sweep import run_sweep
    from stack.tune import point_sets

    numba.set_num_threads(1)
    sets = point_sets(chosen_values(params, space))
    with looked_up_once():
        row = run_sweep([sets], [load_config(config, base + sets)], learning_trials, jobs=1, batch=1,
                        numbers=[0])[0]
    ok = row["completed"] and row[metric] is not None
    tune.report({"score": float(np.mean(row[metric])) if ok else float("inf"), "metric_per_joint": row[metric],
                 "completed": row["completed"], "fault": row["fault"]})


def tune_ray(config: str, base: list[str], space: dict[str, dict], *, metric: str, trials: int,
             learning_trials: int | None, seed: int, workers: int, address: str | None,
             progress: Callable[[int, int, float], None] | None = None) -> list[dict]:
    """Run the search on Ray Tune; every point's record (``stack.tune.record``), in trial order."""
    from stack.sweep_ray import import_ray, ray_session
    from stack.tune import point_sets, record

    os.environ.setdefault("RAY_CHDIR_TO_TRIAL_DIR", "0")   # relative paths in a config stay the user's
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")       # no experiment tables on stdout
    config = os.path.abspath(config) if os.path.exists(config) else config
    with ray_session(workers, address):
        tune = import_ray("ray.tune")
        logging.getLogger("ray.tune").setLevel(logging.WARNING)
        try:
            from ray.tune.search.optuna import OptunaSearch
            import optuna
            optuna.logging.set_verbosity(optuna.logging.WARNING)
            searcher: Any = OptunaSearch(seed=seed)
        except ImportError:
            from ray.tune.search.basic_variant import BasicVariantGenerator
            searcher = BasicVariantGenerator(random_state=seed)
        finished: list[float] = []
        total = trials

        class _Progress(tune.Callback):
            def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
                finished.append(float(trial.last_result.get("score", float("inf"))))
                if progress:
                    done = [s for s in finished if np.isfinite(s)]
                    progress(len(finished), total, min(done) if done else float("nan"))

        trainable = tune.with_resources(
            tune.with_parameters(_evaluate, config=config, base=list(base), space=space, metric=metric,
                                 learning_trials=learning_trials), {"cpu": 1})
        with tempfile.TemporaryDirectory(prefix="servostack-raytune-") as storage:
            tuner = tune.Tuner(
                trainable, param_space=_param_space(tune, space),
                tune_config=tune.TuneConfig(search_alg=searcher, num_samples=trials, max_concurrent_trials=workers,
                                            reuse_actors=True,
                                            metric="score", mode="min"),
                run_config=tune.RunConfig(storage_path=storage, name="servostack_tune", verbose=0,
                                          callbacks=[_Progress()]))
            grid = tuner.fit()
            results = [grid[i] for i in range(len(grid))]
    records = []
    for number, result in enumerate(results):
        m = result.metrics or {}
        row = {"point": number, "completed": bool(m.get("completed")) and result.error is None,
               metric: m.get("metric_per_joint"), "fault": m.get("fault") if result.error is None else
               f"trial error: {type(result.error).__name__}: {result.error}"}
        rec = record(row, point_sets(chosen_values(result.config, space)), metric)
        score = m.get("score")
        rec["score"] = float(score) if rec["score"] is not None and score is not None and np.isfinite(score) else None
        records.append(rec)                           # the score the searcher was told
    return records
