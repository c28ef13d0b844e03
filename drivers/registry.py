"""Driver registry: drivers are found by name through the entry-point group ``servostack.drivers``.

An entry point names a callable (a ServoIO subclass or a factory) called as
``factory(robot=<validated robot section>, **options)``.  The built-in ``sim`` and ``can`` drivers
are registered exactly the way a third-party package registers its own.

A factory may carry two attributes the core uses before anything is opened (``servostack check``
validates exactly what ``run`` validates):

* ``validate_options(options: dict, robot: dict) -> dict``: the options checked (errors name
  ``driver.options.<key>``, or the robot key at fault) with their defaults filled; idempotent;
* ``simulator``: ``True``, or ``simulator(options) -> bool``: whether the driver drives no real
  hardware.  A driver that does not say so is treated as hardware.
"""
from __future__ import annotations

import contextlib
import logging
from importlib import metadata
from typing import Any, Callable, Iterator

from stack.errors import ConfigError, DriveError
from stack.servoio import ServoIO

GROUP = "servostack.drivers"
log = logging.getLogger(__name__)


_LOOKUP: dict[str, metadata.EntryPoint] | None = None     # set inside ``looked_up_once()``


def available() -> dict[str, metadata.EntryPoint]:
    if _LOOKUP is not None:
        return _LOOKUP
    return {ep.name: ep for ep in metadata.entry_points(group=GROUP)}


@contextlib.contextmanager
def looked_up_once() -> Iterator[None]:
    """Inside the block the installed drivers are looked up once (a sweep builds a thousand
    runners; each lookup of the entry points costs tens of ms)."""
    global _LOOKUP
    outer = _LOOKUP
    _LOOKUP = available()
    try:
        yield
    finally:
        _LOOKUP = outer


def load_factory(name: str) -> Callable[..., ServoIO]:
    eps = available()
    if name not in eps:
        import difflib
        near = difflib.get_close_matches(name, list(eps), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        known = ", ".join(sorted(eps)) or "none - is servostack installed?"
        raise ConfigError(f"no driver named {name!r}{hint}; installed drivers: {known}", "driver.name")
    try:
        return eps[name].load()
    except Exception as exc:  # a broken third-party package must not give a traceback
        raise DriveError(f"driver {name!r} could not be loaded: {type(exc).__name__}: {exc}") from None


def validate_driver_options(name: str, robot: dict, options: dict[str, Any]) -> dict[str, Any]:
    """The named driver's options, validated by the driver (unchanged if it has no validator)."""
    factory = load_factory(name)
    check = getattr(factory, "validate_options", None)
    if check is None:
        return dict(options)
    return dict(check(dict(options), robot))


def driver_is_simulator(name: str, options: dict[str, Any]) -> bool:
    """Whether the named driver (with these validated options) drives no real hardware."""
    flag = getattr(load_factory(name), "simulator", False)
    return bool(flag(options) if callable(flag) else flag)


def create_driver(name: str, robot: dict, options: dict[str, Any]) -> ServoIO:
    """Build the named driver for ``robot`` with its ``driver.options``."""
    factory = load_factory(name)
    log.info("driver %s: %s(%s)", name, getattr(factory, "__qualname__", factory), ", ".join(sorted(options)))
    try:
        io = factory(robot=robot, **options)
    except (ConfigError, DriveError):
        raise
    except TypeError as exc:
        raise ConfigError(f"driver {name!r} rejected its options: {exc}", "driver.options") from None
    if not isinstance(io, ServoIO):
        raise DriveError(f"driver {name!r} returned {type(io).__name__}, not a ServoIO")
    return io
