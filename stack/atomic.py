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


def write_json_atomic(path: str | os.PathLike, doc: Any, **dump_options: Any) -> None:
    """Write ``doc`` as JSON to ``path`` atomically (``dump_options`` go to ``json.dump``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)            # like every results file (mkstemp creates 0600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, **dump_options)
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
