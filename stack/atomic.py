"""Atomic file writes: a temporary file in the same directory, fsync'ed, renamed over the target.

A crash or a failed run never leaves a half-written file, and a reader sees either the old file
or the new one.  Used for ``summary.json`` and the weights file.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from stack.errors import ConfigError
from stack.limits import check_path, show_path


def write_json_atomic(path: str | os.PathLike, doc: Any, **dump_options: Any) -> None:
    """Write ``doc`` as JSON to ``path`` atomically (``dump_options`` go to ``json.dump``)."""
    write_text_atomic(path, lambda fh: json.dump(doc, fh, **dump_options))


def check_writable_file(path: str | os.PathLike, key: str) -> Path:
    """A file the command will write at its end, checked before it starts (ConfigError naming
    ``key``): its folder exists and is writable, and the name is not a directory."""
    path = Path(os.path.abspath(check_path(path, key)))
    if path.is_dir():
        raise ConfigError(f"{show_path(path)} is a directory; give a file name", key)
    if not path.parent.is_dir():
        raise ConfigError(f"{show_path(path.parent)} is not a directory", key)
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write in {show_path(path.parent)}: not writable", key)
    if len(os.fsencode(path.name)) > 200:
        raise ConfigError(f"the file name is {len(os.fsencode(path.name))} bytes; at most 200", key)
    return path


def write_text_atomic(path: str | os.PathLike, fill: Any) -> None:
    """Write a text file atomically: ``fill(fh)`` writes into a temporary sibling, renamed over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)            # like every results file (mkstemp creates 0600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fill(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)            # the rename itself survives a crash
        finally:
            os.close(dir_fd)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
