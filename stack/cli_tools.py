"""The command line's global flags and its introspection commands (wired into ``stack.cli``).

Global flags (before or after the subcommand): ``--version``, ``-v``/``--verbose`` (repeatable),
``--log-level NAME``, ``--json`` (a machine-readable result on stdout; human text goes to stderr).
Commands: ``servostack configs`` (the shipped configs, by name), ``servostack drivers`` (the
installed drivers with their options and defaults, read from each driver's ``OPTIONS`` schema),
``servostack plot`` (``stack.cli_plot``).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from importlib import metadata
from typing import Any, Callable

from stack import logs

log = logging.getLogger(__name__)


def number_in(low: float, high: float, *, integer: bool = False,
              low_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in [low, high] (``low_open``: above ``low``); argparse
    turns its error into one line and exit 2."""
    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if integer else 'a number'}, "
                                             f"got {text!r}") from None
        if not (value > low if low_open else value >= low) or not value <= high:
            shown = (lambda x: str(x)) if integer else (lambda x: f"{x:g}")
            raise argparse.ArgumentTypeError(f"expected {'more than' if low_open else 'at least'} {shown(low)} "
                                             f"and at most {shown(high)}, got {text}")
        return value
    return parse


def numbers_in(low: float, high: float, *, low_open: bool = False) -> Callable[[str], list[float]]:
    """An argparse type: comma-separated numbers, each as :func:`number_in` checks it."""
    one = number_in(low, high, low_open=low_open)

    def parse(text: str) -> list[float]:
        values = [one(x) for x in text.split(",") if x.strip()]
        if not values:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
        return values
    return parse



def version() -> str:
    try:
        return metadata.version("servostack")
    except metadata.PackageNotFoundError:      # a source tree on PYTHONPATH, not installed
        from stack import __version__
        return __version__


def _add_global(p: argparse.ArgumentParser, top: bool) -> None:
    d = {} if top else {"default": argparse.SUPPRESS}
    p.add_argument("-v", "--verbose", action="count", help="log more (-v info, -vv debug)",
                   **({"default": 0} if top else d))
    p.add_argument("--log-level", choices=logs.LEVELS, type=str.lower, help="log level (wins over -v)", **d)
    p.add_argument("--json", action="store_true", help="print a machine-readable result on stdout", **d)


def _subparsers(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    out = []
    for action in p._actions:                   # argparse has no public accessor for these
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                out.append(child)
                out.extend(_subparsers(child))
    return out


def install(p: argparse.ArgumentParser, sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add the global flags and the commands of this module; returns their handlers by name."""
    from stack import cli_plot

    p.add_argument("--version", action="version", version=f"servostack {version()}")
    sub.add_parser("configs", help="list the shipped configs (usable by name: servostack run paper_simulation)")
    sub.add_parser("drivers", help="list the installed drivers, their options and defaults")
    cli_plot.add_parser(sub)
    _add_global(p, top=True)
    for child in _subparsers(p):
        _add_global(child, top=False)
    return {"configs": cmd_configs, "drivers": cmd_drivers, "plot": cli_plot.cmd_plot}


def setup_logging(args: argparse.Namespace) -> None:
    logs.setup(getattr(args, "verbose", 0) or 0, getattr(args, "log_level", None))


def want_json(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "json", False))


def emit_json(doc: Any) -> None:
    print(json.dumps(doc, indent=1, default=str, allow_nan=False))


# ----------------------------------------------------------------------------- configs


def cmd_configs(args: argparse.Namespace) -> int:
    from stack import catalog
    shipped = catalog.shipped()
    if want_json(args):
        emit_json([{"name": n, "path": str(p), "description": catalog.describe(p)} for n, p in shipped.items()])
        return 0
    width = max((len(n) for n in shipped), default=0)
    for name, path in shipped.items():
        print(f"{name:<{width}}  {catalog.describe(path)}")
    print(f"# in {catalog.config_dir()}; use a name or a path: servostack run paper_simulation", file=sys.stderr)
    return 0


# ----------------------------------------------------------------------------- drivers


def _spec_kind(spec: Any) -> str:
    from stack import config as c
    inner = getattr(spec, "inner", None)
    if inner is not None:                                   # Optional_: null or the inner spec
        return f"{_spec_kind(inner)} or null"
    if isinstance(spec, c.Vector):
        n = "per joint" if spec.length == "joints" else f"{spec.length}"
        return f"list of {_spec_kind(spec.item)} ({n})"
    if isinstance(spec, c.Number):
        return spec.expected()
    if isinstance(spec, c.Choice):
        return "one of " + ", ".join(spec.choices)
    return {c.Bool: "true/false", c.String: "a string", c.Mapping: "a mapping"}.get(type(spec), "any")


def driver_options(factory: Any) -> Any:
    """A driver's options schema: ``OPTIONS`` on the factory, its module or the module's package."""
    for holder in (factory, sys.modules.get(getattr(factory, "__module__", ""), None)):
        spec = getattr(holder, "OPTIONS", None)
        if spec is not None:
            return spec
    return None


def describe_driver(name: str, ep: metadata.EntryPoint, robot: dict) -> dict:
    """Name, entry point, distribution and options (kind, default for ``robot``, doc) of a driver."""
    from stack.config import _MISSING
    doc: dict[str, Any] = {"name": name, "entry_point": ep.value,
                           "distribution": getattr(getattr(ep, "dist", None), "name", None)}
    try:
        factory = ep.load()
    except Exception as exc:       # a broken plug-in is listed, not fatal
        doc["error"] = f"{type(exc).__name__}: {exc}"
        return doc
    doc["summary"] = ((getattr(factory, "__doc__", None) or "").strip().splitlines() or [""])[0]
    spec = driver_options(factory)
    if spec is None or not hasattr(spec, "fields"):
        doc["options"] = None
        return doc
    ctx = {"joints": robot["joints"], "period_s": robot["period_s"]}
    opts = []
    for key, s in spec.fields.items():
        if s.default is _MISSING:
            default: Any = "(required)"
        else:
            try:
                default = s.fill_default(f"driver.options.{key}", ctx)
            except Exception:      # a default that needs more context than the robot
                default = "(computed)"
        opts.append({"key": key, "kind": _spec_kind(s), "default": default, "doc": s.doc})
    doc["options"] = opts
    return doc


def cmd_drivers(args: argparse.Namespace) -> int:
    from drivers.registry import available
    from stack.config import load_config
    robot = load_config("paper_simulation")["robot"]
    docs = [describe_driver(name, ep, robot) for name, ep in sorted(available().items())]
    if want_json(args):
        emit_json(docs)
        return 0
    for d in docs:
        where = f"{d['entry_point']}" + (f" ({d['distribution']})" if d.get("distribution") else "")
        print(f"{d['name']}: {where}")
        if "error" in d:
            print(f"    cannot be loaded: {d['error']}")
            continue
        if d.get("summary"):
            print(f"    {d['summary']}")
        if d.get("options") is None:
            print("    options: not declared (no OPTIONS schema)")
            continue
        for o in d["options"]:
            doc = f"  - {o['doc']}" if o["doc"] else ""
            print(f"    {o['key']} = {json.dumps(o['default'], default=str)}   [{o['kind']}]{doc}")
    print("# defaults shown for the paper_simulation robot (2 joints)", file=sys.stderr)
    return 0
