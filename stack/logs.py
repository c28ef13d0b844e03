"""Logging for the command line: one handler on the ``servostack`` logger, levels from flags.

Every module logs through ``logging.getLogger(__name__)`` (``stack.*``, ``drivers.*``) or a
``servostack.*`` logger; the CLI routes both trees to stderr.  Default WARNING; ``-v`` INFO,
``-vv`` DEBUG; ``--log-level NAME`` sets it explicitly (it wins over ``-v``).  Progress lines and
results are not log records: they are the command's output (``--quiet``, ``--json``).
"""
from __future__ import annotations

import logging
import sys

from stack.errors import ConfigError

LEVELS = ("debug", "info", "warning", "error", "critical")
ROOTS = ("servostack", "stack", "drivers")
_FORMAT = "servostack: %(levelname)s %(name)s: %(message)s"


def level_of(verbose: int = 0, log_level: str | None = None) -> int:
    """The logging level of ``-v`` counts and ``--log-level``."""
    if log_level is not None:
        name = log_level.lower()
        if name not in LEVELS:
            raise ConfigError(f"expected one of {', '.join(LEVELS)}, got {log_level!r}", "--log-level")
        return getattr(logging, name.upper())
    return {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)


def setup(verbose: int = 0, log_level: str | None = None, stream=None) -> int:
    """Route the ``servostack``, ``stack`` and ``drivers`` loggers to ``stream`` (stderr) at the
    level of the flags; idempotent (a second call replaces the handler).  Returns the level."""
    level = level_of(verbose, log_level)
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(logging.Formatter(_FORMAT))
    handler.set_name("servostack-cli")
    for root in ROOTS:
        logger = logging.getLogger(root)
        for old in [h for h in logger.handlers if h.get_name() == "servostack-cli"]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.setLevel(level)
        logger.propagate = False
    return level
