"""Config loading and validation: YAML (``safe_load`` only), ``extends:``, key-path errors.

A config is a YAML mapping.  ``extends: other.yaml`` (a path relative to the file, or a list of them)
merges the named files underneath, key by key.  The merged mapping is validated against a schema
(``stack.schema``) built from the small spec classes below; every error names the key path, the
value and what was expected, and an unknown key is reported with the nearest valid key.
Validation returns plain nested dicts with every default filled in.

:func:`load_config` is the one validation path: ``servostack check`` and ``servostack run`` (and
every tool) call it, and it validates everything a run would, before anything is allocated: the
bounded read of each file (``stack.limits``, ``stack.yamlload``), the ``extends:`` chain, the
overrides, the schema, the driver's own options (through the driver registry), that a config
without a ``robot`` section only runs on a simulator, and the run's memory estimate.
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import json
import logging
import math
import os
import re
from pathlib import Path
from typing import Any, Callable, Mapping as TMapping

from stack import limits
from stack.errors import ConfigError
from stack.yamlload import load_yaml

_MISSING = object()
log = logging.getLogger(__name__)
_show = limits.show          # bounded: never repr() of a whole (possibly alias-expanded) value


class Spec:
    """Base of all value specs.  ``default`` is used when the key is absent (``_MISSING``: required)."""

    def __init__(self, default: Any = _MISSING, doc: str = "") -> None:
        self.default = default
        self.doc = doc

    def validate(self, value: Any, path: str, ctx: dict) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def fill_default(self, path: str, ctx: dict) -> Any:
        if self.default is _MISSING:
            raise ConfigError("required key is missing", path)
        default = self.default(ctx) if callable(self.default) else copy.deepcopy(self.default)
        return self.validate(default, path, ctx)


class Number(Spec):
    def __init__(self, default: Any = _MISSING, *, min: float | None = None, max: float | None = None,
                 positive: bool = False, integer: bool = False, doc: str = "") -> None:
        super().__init__(default, doc)
        self.min, self.max, self.positive, self.integer = min, max, positive, integer

    def expected(self) -> str:
        kind = "an integer" if self.integer else "a number"
        if self.positive:
            kind = "a positive " + kind.split(" ", 1)[1]
        if self.min is not None and self.max is not None:
            return f"{kind} in [{self.min}, {self.max}]"
        if self.min is not None:
            return f"{kind} >= {self.min}"
        if self.max is not None:
            return f"{kind} <= {self.max}"
        return kind

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and isinstance(value, int) and abs(value) > 10 ** limits.MAX_INT_DIGITS:
            ok = False           # also bounds float(value) below (OverflowError past 1e308)
        if ok and self.integer and not (isinstance(value, int) or float(value).is_integer()):
            ok = False
        if ok and not math.isfinite(value):
            ok = False
        if ok and self.positive and not value > 0:
            ok = False
        if ok and self.min is not None and value < self.min:
            ok = False
        if ok and self.max is not None and value > self.max:
            ok = False
        if not ok:
            raise ConfigError(f"expected {self.expected()}, got {_show(value)}", path)
        return int(value) if self.integer else float(value)


class Bool(Spec):
    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {_show(value)}", path)
        return value


class String(Spec):
    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {_show(value)}", path)
        if "\x00" in value:
            raise ConfigError(f"a string must not contain a NUL byte, got {_show(value)}", path)
        return value


class FileName(String):
    """A string used as a file or directory name (``name`` -> ``results/<name>``): letters, digits,
    ``_ - .``, at most 100 characters, not starting with a dot, so it can never leave its folder."""

    PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}")

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        value = super().validate(value, path, ctx)
        if not self.PATTERN.fullmatch(value):
            raise ConfigError("expected a plain name (letters, digits, _ - . ; not starting with a dot; "
                              f"at most 100 characters), got {_show(value)}", path)
        return value


class Choice(Spec):
    def __init__(self, choices: list[str], default: Any = _MISSING, doc: str = "") -> None:
        super().__init__(default, doc)
        self.choices = choices

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, str) or value not in self.choices:
            near = difflib.get_close_matches(value[:100], self.choices, n=1) if isinstance(value, str) else []
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"expected one of {', '.join(self.choices)}, got {_show(value)}{hint}", path)
        return value


class Vector(Spec):
    """A fixed-length list.  ``length="joints"`` takes the robot's joint count from the context."""

    def __init__(self, item: Spec, length: int | str = "joints", default: Any = _MISSING,
                 doc: str = "") -> None:
        super().__init__(default, doc)
        self.item, self.length = item, length

    def fill_default(self, path: str, ctx: dict) -> Any:
        """Per-joint defaults are written for the 2-joint AdeptOne: a uniform one ([0, 0]) is
        repeated for any number of joints; any other is required when robot.joints differs."""
        n = ctx.get("joints", 2)
        d = self.default
        if self.length == "joints" and isinstance(d, (list, tuple)) and len(d) != n:
            if d and all(x == d[0] for x in d):
                return self.validate([copy.deepcopy(d[0]) for _ in range(n)], path, ctx)
            raise ConfigError(f"required for robot.joints = {n} (one value per joint); the default "
                              f"{_show(d)} is the 2-joint AdeptOne's", path)
        return super().fill_default(path, ctx)

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        n = ctx.get("joints", 2) if self.length == "joints" else self.length
        what = "numbers" if isinstance(self.item, Number) else "values"
        per = " (one per joint)" if self.length == "joints" else ""
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"expected {n} {what}{per}, got {_show(value)}", path)
        if len(value) != n:
            sized = "; robot.joints is " + str(n) if self.length == "joints" else ""
            raise ConfigError(f"expected {n} {what}{per}, got {len(value)}{sized}", path)
        return [self.item.validate(v, f"{path}[{i}]", ctx) for i, v in enumerate(value)]


class Optional_(Spec):
    """``null`` or a value of the wrapped spec; the default is ``null``."""

    def __init__(self, inner: Spec, doc: str = "") -> None:
        super().__init__(None, doc)
        self.inner = inner

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        return None if value is None else self.inner.validate(value, path, ctx)


class Any_(Spec):
    """Anything (validated later by its consumer, e.g. a driver's options)."""

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        return copy.deepcopy(value)


class Mapping(Spec):
    """A mapping with a fixed set of keys; unknown keys are errors with the nearest key suggested."""

    def __init__(self, fields: dict[str, Spec], default: Any = None, doc: str = "",
                 check: Callable[[dict, str], None] | None = None) -> None:
        super().__init__({} if default is None else default, doc)
        self.fields = fields
        self.check = check

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise ConfigError(f"expected a mapping, got {_show(value)}", path or "<top>")
        out: dict[str, Any] = {}
        for key in value:
            if key not in self.fields:
                name = limits.clip(key, 60)
                near = difflib.get_close_matches(name, list(self.fields), n=1, cutoff=0.5)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                valid = "" if hint else f"; valid keys: {', '.join(self.fields)}"
                raise ConfigError(f"unknown key{hint}{valid}", _join(path, name))
        for key, spec in self.fields.items():
            sub = _join(path, key)
            out[key] = spec.validate(value[key], sub, ctx) if key in value else spec.fill_default(sub, ctx)
        if self.check is not None:
            self.check(out, path)
        return out


class Tagged(Spec):
    """A mapping whose ``kind`` key selects which of several Mapping specs applies."""

    def __init__(self, variants: dict[str, Mapping], default_kind: str, doc: str = "") -> None:
        super().__init__({"kind": default_kind}, doc)
        self.variants = variants

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, dict):
            raise ConfigError(f"expected a mapping with a 'kind' key, got {_show(value)}", path)
        kind = Choice(list(self.variants)).validate(value.get("kind", self.default["kind"]),
                                                    _join(path, "kind"), ctx)
        rest = {k: v for k, v in value.items() if k != "kind"}
        out = self.variants[kind].validate(rest, path, ctx)
        return {"kind": kind, **out}


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


# ----------------------------------------------------------------------------- loading


def _read_yaml(path: Path, key: str) -> dict:
    """One config file: bounded read (a regular file under the size cap), bounded YAML 1.2 parse."""
    data = load_yaml(limits.read_bounded(path, key, limits.MAX_CONFIG_BYTES, "config file"),
                     key=key, source=limits.show_path(path))
    if data is None:
        raise ConfigError(f"{limits.show_path(path)}: the file is empty (a config is a YAML mapping)", key)
    if not isinstance(data, dict):
        raise ConfigError(f"{limits.show_path(path)}: expected a mapping at the top level, got "
                          f"{type(data).__name__}", key)
    return data


def merge(base: dict, over: dict) -> dict:
    """Deep-merge ``over`` onto ``base`` (mappings merge key by key; anything else replaces).

    A mapping that changes the ``kind`` of a tagged section (``{kind: lsq, ...}`` over
    ``{kind: lowpass, cutoff_hz: ...}``) replaces it: the old kind's keys do not belong to the new one.
    """
    out = copy.deepcopy(base)
    for key, value in over.items():
        old = out.get(key)
        if (isinstance(value, dict) and isinstance(old, dict) and "kind" in value
                and value["kind"] != old.get("kind", value["kind"])):
            out[key] = copy.deepcopy(value)
        elif isinstance(value, dict) and isinstance(old, dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


# keys that name a file: a relative path is relative to the config file that writes it
PATH_KEYS = (("robot", "model", "urdf"),)


def _resolve_paths(data: dict, folder: Path) -> None:
    for keys in PATH_KEYS:
        node = data
        for key in keys[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        value = node.get(keys[-1]) if isinstance(node, dict) else None
        if isinstance(value, str) and value and not os.path.isabs(value):
            node[keys[-1]] = str(folder / value)


def load_raw(path: str | os.PathLike, _seen: tuple[Path, ...] = (), _key: str = "config") -> dict:
    """Read a YAML config and everything it ``extends``, merged, not yet validated.

    ``path`` (and every ``extends:`` entry, relative to the file that names it) may also be the
    name of a shipped config (``paper_simulation``: ``stack.catalog``)."""
    from stack.catalog import lookup, resolve
    path = resolve(limits.check_path(path, _key), _key).resolve()
    if path in _seen:
        chain = " -> ".join(limits.clip(p.name, 30) for p in (_seen + (path,))[-4:])
        raise ConfigError(f"circular extends: {chain}", "extends")
    if len(_seen) >= limits.MAX_EXTENDS_DEPTH:
        raise ConfigError(f"a chain of more than {limits.MAX_EXTENDS_DEPTH} files (at {limits.clip(path.name, 40)})",
                          "extends")
    data = _read_yaml(path, _key)
    _resolve_paths(data, path.parent)
    log.debug("config file %s", path)
    parents = data.pop("extends", [])
    if isinstance(parents, str):
        parents = [parents]
    if not isinstance(parents, list) or not all(isinstance(p, str) and p for p in parents):
        raise ConfigError(f"expected a file name or a list of them, got {_show(parents)}", "extends")
    if len(parents) > limits.MAX_EXTENDS_DEPTH:
        raise ConfigError(f"expected at most {limits.MAX_EXTENDS_DEPTH} files, got {len(parents)}", "extends")
    merged: dict = {}
    for parent in parents:
        local = path.parent / limits.check_path(parent, "extends")
        shipped = None if local.exists() else lookup(parent)
        merged = merge(merged, load_raw(shipped or local, _seen + (path,), "extends"))
    return merge(merged, data)


_PARSED: dict[str, tuple[list[str], Any]] = {}     # parse_override's results by text (copies handed out)


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``dotted.key=VALUE`` (VALUE read as YAML) from ``--set``."""
    if isinstance(text, str) and text in _PARSED:     # a sweep gives the same text a thousand times
        parts, value = _PARSED[text]
        return list(parts), copy.deepcopy(value)
    parsed = _parse_override(text)
    if len(_PARSED) > 4096:
        _PARSED.clear()
    _PARSED[text] = (list(parsed[0]), copy.deepcopy(parsed[1]))
    return parsed


def _parse_override(text: str) -> tuple[list[str], Any]:
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"expected dotted.key=VALUE, got {_show(text)}", "--set")
    key, _, raw = text.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")) or "\x00" in key or len(key) > 200:
        raise ConfigError(f"expected dotted.key=VALUE, got {_show(text)}", "--set")
    value = load_yaml(raw, key=key, source=f"--set {limits.clip(key, 40)}", prefix=key)
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for part in parts[:-1]:
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                nxt = node[part] = {}
            node = nxt
        if parts[-1] == "kind" and node.get("kind", value) != value:
            node.clear()          # a new kind of a tagged section: the old kind's keys do not apply
        node[parts[-1]] = value
    return out


def load_config(path: str | os.PathLike, overrides: list[str] | None = None, *,
                driver: str | None = None, raw: dict | None = None) -> dict:
    """Load, merge, override and validate a config; returns the resolved config (plain dicts).

    The one validation path of ``check`` and ``run``: the schema, the driver's options (validated
    by the driver and stored with their defaults filled), the robot-less rule and the memory
    estimate.  ``driver`` (``--driver``) switches to another driver, whose options start empty (the
    config's belong to the old driver) and take the ``overrides``.  ``raw``: ``load_raw(path)``
    done once already (a sweep loads one file with many overrides; it is not modified).
    """
    from stack.schema import validate

    raw = load_raw(path) if raw is None else raw
    if driver is not None:
        if not isinstance(driver, str) or not driver.strip():
            raise ConfigError(f"expected a driver name, got {_show(driver)}", "--driver")
        old = raw.get("driver", {}).get("name", "sim") if isinstance(raw.get("driver"), dict) else None
        if driver != old:
            raw = apply_overrides(raw, ["driver.options={}"])
            raw["driver"]["name"] = driver
    raw = apply_overrides(raw, overrides or [])
    cfg = validate(raw)
    resolve_driver(cfg, robot_given=isinstance(raw, dict) and "robot" in raw)
    limits.check_run_memory(cfg)
    cfg["_source"] = str(Path(path))
    from stack.trajectory import check_trajectory
    check_trajectory(cfg)       # what only the trajectory itself shows (a CSV file, multi-sine weights)
    return cfg


def resolve_driver(cfg: dict, *, robot_given: bool = True) -> None:
    """Validate ``driver.options`` with the driver's own validator (registry), in place; refuse a
    config without a ``robot`` section on any driver that is not a simulator (real hardware must
    never run with the default gains and the default model)."""
    from drivers.registry import driver_is_simulator, validate_driver_options

    name = cfg["driver"]["name"]
    cfg["driver"]["options"] = validate_driver_options(name, cfg["robot"], cfg["driver"]["options"])
    if not robot_given and not driver_is_simulator(name, cfg["driver"]["options"]):
        raise ConfigError(f"the config has no robot section, and driver {name!r} is not a simulator: "
                          "give the robot's model (e.g. extends: adeptone_xl.yaml)", "robot")


def validate_options(spec: Mapping, options: dict, robot: dict, prefix: str = "driver.options") -> dict:
    """Validate a driver's ``driver.options`` against its own spec (per-joint vectors sized by the
    robot); errors name ``driver.options.<key>``.  For drivers, built-in and third-party."""
    return spec.validate(options, prefix, {"joints": robot["joints"], "period_s": robot["period_s"]})


def config_hash(cfg: TMapping[str, Any]) -> str:
    """A stable hash of a resolved config (without its source path)."""
    clean = {k: v for k, v in cfg.items() if not k.startswith("_")}
    return hashlib.sha256(json.dumps(clean, sort_keys=True).encode()).hexdigest()[:16]
