"""Network weights that survive: saved atomically with metadata, refused clearly when damaged.

A weights file is JSON: ``{"format": "servostack-weights", "version": 1, "servostack": ...,
"shape": [inputs, hidden, outputs], "bias": bool, "config_hash": ..., "trials_learned": N,
"W": [[...]], "V": [[...]], "checksum": sha256 of the weights}``.  It is written to a temporary
file in the same directory, fsync'ed and renamed over the target, so a crash or a failed run never
leaves a half-written file and never overwrites the last good one.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from stack.atomic import write_json_atomic
from stack.errors import WeightsError

FORMAT = "servostack-weights"
VERSION = 1


def _checksum(W: list, V: list) -> str:
    return hashlib.sha256(json.dumps([W, V]).encode()).hexdigest()


def save_weights(path: str | os.PathLike, W: np.ndarray, V: np.ndarray, *, shape: list[int], bias: bool,
                 config_hash: str, trials_learned: int) -> None:
    """Write the weights atomically (temporary file, fsync, rename)."""
    from stack import __version__

    path = Path(path)
    w, v = W.tolist(), V.tolist()
    doc = {"format": FORMAT, "version": VERSION, "servostack": __version__, "shape": list(shape),
           "bias": bool(bias), "config_hash": config_hash, "trials_learned": int(trials_learned),
           "W": w, "V": v, "checksum": _checksum(w, v)}
    write_json_atomic(path, doc)


def _matrix(doc: dict, key: str, rows: int, cols: int, path: Path) -> np.ndarray:
    value = doc.get(key)
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise WeightsError(f"{path}: field {key!r} is not a matrix of numbers", "--weights") from None
    if a.shape != (rows, cols):
        raise WeightsError(f"{path}: field {key!r} has shape {list(a.shape)}, the network needs "
                           f"[{rows}, {cols}]", "--weights")
    if not np.isfinite(a).all():
        raise WeightsError(f"{path}: field {key!r} holds NaN or inf", "--weights")
    return a


def load_weights(path: str | os.PathLike, *, shape: list[int], bias: bool) -> dict[str, Any]:
    """Read and check a weights file for a network of ``shape``; raises WeightsError, never a traceback."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise WeightsError(f"file not found: {path}", "--weights") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WeightsError(f"cannot read {path}: {exc}", "--weights") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise WeightsError(f"{path}: not a weights file (truncated or corrupted JSON at line "
                           f"{exc.lineno}, column {exc.colno})", "--weights") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise WeightsError(f"{path}: not a servostack weights file (field 'format')", "--weights")
    if doc.get("version") != VERSION:
        raise WeightsError(f"{path}: weights format version {doc.get('version')!r}, expected {VERSION}",
                           "--weights")
    if doc.get("shape") != list(shape) or bool(doc.get("bias")) != bool(bias):
        raise WeightsError(f"{path}: network {doc.get('shape')} (bias {doc.get('bias')}) does not match "
                           f"the configured {list(shape)} (bias {bias})", "--weights")
    n_in, hidden, n_out = shape
    W = _matrix(doc, "W", n_in + bias, hidden, path)
    V = _matrix(doc, "V", hidden + bias, n_out, path)
    if doc.get("checksum") != _checksum(doc["W"], doc["V"]):
        raise WeightsError(f"{path}: checksum mismatch (the weights were altered or damaged)", "--weights")
    trials = doc.get("trials_learned", 0)
    if not isinstance(trials, int) or trials < 0:
        raise WeightsError(f"{path}: field 'trials_learned' must be a non-negative integer", "--weights")
    return {"W": W, "V": V, "trials_learned": trials, "config_hash": doc.get("config_hash"),
            "servostack": doc.get("servostack")}
