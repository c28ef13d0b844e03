"""The command line's inputs, checked in one place before anything is built or run.

``servostack check`` and ``servostack run`` both load the config through :func:`load_for` (the
one validation path: ``stack.config.load_config``), so ``check`` accepts exactly what ``run``
accepts.  ``run`` then checks its own arguments with :func:`check_run_args` (``--trials`` bounded
like ``trials.count``, the memory estimate for that many trials, ``--out``), still before the
driver is created; every error names the argument the user wrote.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from stack import limits
from stack.errors import ConfigError


def load_for(args: argparse.Namespace) -> dict:
    """The resolved config of a command line (``config``, ``--set``, ``--driver``, ``--can-log``)."""
    from stack.config import load_config

    limits.check_path(args.config, "config")
    overrides = list(getattr(args, "set", None) or [])
    can_log = getattr(args, "can_log", None)
    if can_log is not None:
        limits.check_path(can_log, "--can-log")
        overrides.append(f"driver.options.log_file={json.dumps(can_log)}")
    if getattr(args, "run_infeasible", False):      # run anyway past the feasibility check (exit 2)
        overrides.append("trajectory.feasibility=warn")
    try:
        return load_config(args.config, overrides, driver=getattr(args, "driver", None))
    except ConfigError as exc:
        if can_log is not None and exc.key == "driver.options.log_file":
            msg = str(exc).split(": ", 1)[-1]
            if msg.startswith("unknown key"):
                msg = "this driver does not log CAN traffic (it has no option log_file)"
            raise ConfigError(msg, "--can-log") from None
        raise


def check_run_args(args: argparse.Namespace, cfg: dict) -> Path:
    """Check ``run``'s own arguments against the config; returns the validated results folder."""
    from stack.outdir import validate_out
    from stack.schema import TRIALS

    if args.trials is not None:
        TRIALS.fields["count"].validate(args.trials, "--trials", {})
    limits.check_run_memory(cfg, args.trials, args.realtime,
                            trials_key="--trials" if args.trials is not None else "trials.count")
    if args.weights is not None:
        limits.check_path(args.weights, "--weights")
    if args.out is not None:
        return validate_out(limits.check_path(args.out, "--out"), "--out")
    return validate_out(Path("results") / cfg["name"], "name")


def invocation(args: argparse.Namespace) -> dict[str, Any]:
    """What the command line asked for, as given (summary.json ``invocation``)."""
    return {"config": args.config, "overrides": list(getattr(args, "set", None) or []),
            "trials": getattr(args, "trials", None), "driver": getattr(args, "driver", None),
            "realtime": bool(getattr(args, "realtime", False)), "weights": getattr(args, "weights", None),
            "accept_weights_mismatch": bool(getattr(args, "accept_weights_mismatch", False)),
            "can_log": getattr(args, "can_log", None), "out": getattr(args, "out", None)}
