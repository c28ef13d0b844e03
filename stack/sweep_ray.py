"""``servostack sweep --backend ray``: the sweep's points as Ray tasks (the optional ``ray`` extra).

The points are cut into chunks (at most ``--batch`` points, at least one chunk per worker); each
chunk is one Ray task that runs ``stack.sweep.run_sweep`` on the node it lands on (the batch engine
for the points it covers, one point after another for the others) with one numba thread, and
returns its rows.  The rows are put back in point order, so the table is the local one exactly,
whatever the number of workers or nodes (tests/test_sweep.py).

Without ``--address`` a local Ray instance is started for the sweep with ``--jobs`` CPUs and shut
down after it; with ``--address`` (``ray://host:10001`` or ``auto``) the tasks go to that cluster,
whose nodes need servostack installed (and any file a config names, e.g. a trajectory CSV, at the
same path): docs/scale.md.
"""
from __future__ import annotations

import contextlib
import math
import os
from typing import Any, Callable, Iterator

from stack.errors import ConfigError, ServostackError


def _chunk(points: list[list[str]], cfgs: list[dict], numbers: list[int], trials: int | None, engine: str,
           batch: int) -> list[dict]:
    """One task: its points on this node (one numba thread: Ray gives the task one CPU)."""
    import numba

    from drivers.registry import looked_up_once
    from stack.sweep import run_sweep

    numba.set_num_threads(1)
    with looked_up_once():
        return run_sweep(points, cfgs, trials, engine=engine, jobs=1, batch=batch, numbers=numbers)


def run_ray(points: list[list[str]], cfgs: list[dict], trials: int | None, *, engine: str = "auto",
            workers: int = 2, batch: int = 256, address: str | None = None,
            progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Run the sweep's points as Ray tasks; the rows in point order."""
    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1)(_chunk)
        n = len(points)
        size = max(1, min(batch, math.ceil(n / max(1, workers))))
        pending = {}
        for start in range(0, n, size):
            idx = list(range(start, min(n, start + size)))
            ref = task.remote([points[i] for i in idx], [cfgs[i] for i in idx], idx, trials, engine, batch)
            pending[ref] = len(idx)
        rows: list[dict] = []
        done = 0
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                rows.extend(_result(ray, ref))
                done += pending.pop(ref)
                if progress:
                    progress(done, n)
        return sorted(rows, key=lambda r: r["point"])


def _result(ray: Any, ref: Any) -> list[dict]:
    """A task's rows; servostack's own error in a task (a point's bad config: exit 2) is raised
    here as itself, its message without the worker's traceback."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        if isinstance(cause, ServostackError):
            raise cause from None
        raise


def import_ray(module: str = "ray", extra: str = "ray") -> Any:
    """``ray`` (or ``ray.tune``), or exit 2 saying which extra to install."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigError(f"{module} is not installed (pip install 'servostack[{extra}]')", "--backend") from None


@contextlib.contextmanager
def ray_session(workers: int, address: str | None) -> Iterator[Any]:
    """The ``ray`` module with a session: a local instance of ``workers`` CPUs started (and shut down
    after) when none is running and no ``address`` is given, else the cluster at ``address``."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")     # no usage report home from a control stack
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
        else:
            ray.init(address=address, log_to_driver=False, logging_level="WARNING")
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()
