"""Input limits: every file, document and run is bounded before anything is allocated or looped.

A hostile or careless input (a FIFO or ``/dev/zero`` given as a config, an alias bomb, a deeply
nested document, a 5,000-digit integer, a NUL byte, a control period of a nanosecond) must end in one
clear line and exit 2, never a hang, a traceback or a MemoryError.  The limits live here, once;
README.md ("Input limits") documents them.

* :func:`read_bounded` reads only regular files, never blocks (a FIFO is opened non-blocking and
  refused), and refuses files over a size cap before reading them;
* :func:`show` renders a value for an error message with bounded work (never ``repr()`` of the
  whole value: an alias bomb expands to billions of elements);
* :func:`check_run_memory` estimates the buffers a run allocates and refuses it above
  :data:`MEMORY_CAP_BYTES`, with the number.
"""
from __future__ import annotations

import os
import reprlib
import stat
from pathlib import Path
from typing import Any

from stack.errors import ConfigError

MAX_CONFIG_BYTES = 1 << 20          # a config file (YAML): 1 MiB
MAX_WEIGHTS_BYTES = 16 << 20        # a weights file (JSON): 16 MiB (the largest network is ~70 kB)
MAX_DEPTH = 32                      # nesting of mappings and sequences in one document
MAX_NODES = 100_000                 # nodes of a document with every alias expanded
MAX_EXTENDS_DEPTH = 16              # a chain of ``extends:``
MAX_INT_DIGITS = 30                 # digits of an integer literal (YAML and JSON)
MAX_STRING_CHARS = 4096             # one string value or key
MEMORY_CAP_BYTES = 1 << 30          # buffers a run may allocate: 1 GiB
MAX_CSV_BYTES = 64 << 20            # a trajectory CSV file: 64 MiB

_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxdict, _repr.maxlist, _repr.maxtuple = 2, 4, 4, 4
_repr.maxset = _repr.maxfrozenset = _repr.maxdeque = _repr.maxarray = 4
_repr.maxstring, _repr.maxlong, _repr.maxother = 48, 24, 48


PATH_CHARS = 300                    # a file name shown in an error message


def show_path(path: Any) -> str:
    """A file name for an error message (whole unless absurdly long)."""
    return clip(str(path), PATH_CHARS)


def show(value: Any, width: int = 60) -> str:
    """A short rendering of ``value`` for an error message; bounded work whatever its size."""
    text = _repr.repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


def clip(text: str, width: int = 60) -> str:
    """``text`` cut to ``width`` characters (key names in error messages)."""
    text = str(text) if isinstance(text, str) else show(text, width)
    return text if len(text) <= width else text[:width - 3] + "..."


def check_path(path: str | os.PathLike, key: str) -> Path:
    """A path from the user: a string without NUL bytes (``open`` would raise ValueError)."""
    text = os.fspath(path)
    if not isinstance(text, str) or not text:
        raise ConfigError("expected a file name, got an empty string", key)
    if "\x00" in text:
        raise ConfigError(f"a file name must not contain a NUL byte, got {show(text)}", key)
    return Path(text)


def read_bounded(path: str | os.PathLike, key: str, cap: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``cap`` bytes; ConfigError (naming ``key``) otherwise.

    Opened with ``O_NONBLOCK``, so a FIFO does not block the open; anything but a regular file
    (FIFO, device such as ``/dev/zero``, directory, socket) is refused before a byte is read.
    """
    path = check_path(path, key)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(f"file not found: {show_path(path)}", key) from None
    except IsADirectoryError:
        raise ConfigError(f"expected a {what}, got a directory: {show_path(path)}", key) from None
    except OSError as exc:
        raise ConfigError(f"cannot read {show_path(path)}: {exc.strerror}", key) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a socket")
            raise ConfigError(f"expected a regular {what}, got {kind}: {show_path(path)}", key)
        if st.st_size > cap:
            raise ConfigError(f"{show_path(path)} is {st.st_size} bytes, over the {cap} byte limit of a {what}",
                              key)
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 16, cap + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > cap:            # the file grew while we read it
                raise ConfigError(f"{show_path(path)} is over the {cap} byte limit of a {what}", key)
        return b"".join(chunks)
    except OSError as exc:
        raise ConfigError(f"cannot read {show_path(path)}: {exc.strerror}", key) from None
    finally:
        os.close(fd)


def run_buffer_bytes(cfg: dict, trials: int, realtime: bool,
                     trajectory_period_s: float | None = None) -> tuple[int, int]:
    """(ticks per trial, bytes of the largest buffers a run allocates), estimated from the config.

    Per trial: the desired trajectory (position, velocity, acceleration: 3 n columns), the recorded
    time series (1 + 7 n columns), and at most three kept for the figures (trial 0, 1 and the last);
    the lead-in; a real-time run's pacer holds one lateness figure per tick of the whole run.
    ``trajectory_period_s``: the trajectory's own period where a file sets it (a CSV).
    """
    n = cfg["robot"]["joints"]
    period = cfg["robot"]["period_s"]
    traj_period = cfg["trajectory"]["period_s"] if trajectory_period_s is None else trajectory_period_s
    trial_s = cfg["trials"]["periods_per_trial"] * traj_period
    ticks = trial_s / period
    lead = cfg["trials"]["lead_in_periods"] * traj_period / period
    row = 8 * ((1 + 7 * n) + 3 * n)
    total = row * (ticks * 4 + lead)
    if realtime:
        total += 8 * (ticks * (trials + 1) + lead)
    return ticks, total


def _mib(b: float) -> str:
    return f"{b / (1 << 20):.3g} MiB" if b < (1 << 40) * 1000 else f"{b:.3g} bytes"


def check_run_memory(cfg: dict, trials: int | None = None, realtime: bool = False,
                     trials_key: str = "trials.count", trajectory_period_s: float | None = None,
                     trajectory_key: str = "trajectory.period_s") -> None:
    """Refuse (ConfigError, exit 2) a run whose buffers would exceed :data:`MEMORY_CAP_BYTES`
    (``trajectory_period_s``, ``trajectory_key``: a period a trajectory file sets, and that file's key)."""
    count = cfg["trials"]["count"] if trials is None else trials
    ticks, total = run_buffer_bytes(cfg, count, realtime, trajectory_period_s)
    if total <= MEMORY_CAP_BYTES:
        return
    per_trial, _ = run_buffer_bytes(cfg, 0, False, trajectory_period_s)
    if realtime and per_trial <= MEMORY_CAP_BYTES / 2:
        key, why = trials_key, f"{count} trials in real time"
    else:   # blame the factor of ticks per trial that is furthest from its default
        ratios = {"robot.period_s": 0.001 / cfg["robot"]["period_s"],
                  trajectory_key: (cfg["trajectory"]["period_s"] if trajectory_period_s is None
                                   else trajectory_period_s) / 2.0,
                  "trials.periods_per_trial": float(cfg["trials"]["periods_per_trial"]),
                  "trials.lead_in_periods": float(cfg["trials"]["lead_in_periods"]) / 4}
        key = max(ratios, key=ratios.get)
        period = "trajectory.period_s" if trajectory_period_s is None else f"the file's period {trajectory_period_s:.3g} s"
        why = f"{ticks:.3g} ticks per trial (trials.periods_per_trial x {period} / robot.period_s)"
    raise ConfigError(f"{why} need {_mib(total)} of buffers, over the {_mib(MEMORY_CAP_BYTES)} cap", key)
