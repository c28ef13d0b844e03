"""Network weights that survive: saved atomically with metadata, refused clearly when damaged.

A weights file is JSON: ``{"format": "servostack-weights", "version": 1, "servostack": ...,
"shape": [inputs, hidden, outputs], "bias": bool, "config_hash": ..., "trials_learned": N,
"W": [[...]], "V": [[...]], "checksum": sha256 of the weights, "robot": {...}, "controller": {...}}``
(``robot`` and ``controller``: the resolved config sections the network was trained with, so a
resumed run can say what differs: :func:`mismatch`).  A file is read only if it is a regular file
under ``stack.limits.MAX_WEIGHTS_BYTES``, with integers of bounded length.  It is written to a temporary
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

from stack import limits
from stack.atomic import write_json_atomic
from stack.errors import ConfigError, WeightsError

FORMAT = "servostack-weights"
VERSION = 1


def _checksum(W: list, V: list) -> str:
    return hashlib.sha256(json.dumps([W, V]).encode()).hexdigest()


def weights_doc(W: np.ndarray, V: np.ndarray, *, shape: list[int], bias: bool, config_hash: str,
                trials_learned: int, robot: dict | None = None, controller: dict | None = None) -> dict:
    """The JSON document of a weights file."""
    from stack import __version__

    w, v = W.tolist(), V.tolist()
    doc = {"format": FORMAT, "version": VERSION, "servostack": __version__, "shape": list(shape),
           "bias": bool(bias), "config_hash": config_hash, "trials_learned": int(trials_learned),
           "W": w, "V": v, "checksum": _checksum(w, v)}
    if robot is not None:
        doc["robot"] = robot
    if controller is not None:
        doc["controller"] = controller
    return doc


def save_weights(path: str | os.PathLike, W: np.ndarray, V: np.ndarray, *, shape: list[int], bias: bool,
                 config_hash: str, trials_learned: int, robot: dict | None = None,
                 controller: dict | None = None) -> None:
    """Write the weights atomically (temporary file, fsync, rename)."""
    write_json_atomic(Path(path), weights_doc(W, V, shape=shape, bias=bias, config_hash=config_hash,
                                              trials_learned=trials_learned, robot=robot, controller=controller))


def read_json_bounded(path: str | os.PathLike) -> Any:
    """The JSON document of a ``--weights`` file: a regular file under the size cap, UTF-8, with
    integers of bounded length (WeightsError, one line, otherwise)."""
    try:
        data = limits.read_bounded(path, "--weights", limits.MAX_WEIGHTS_BYTES, "weights file")
    except ConfigError as exc:
        raise WeightsError(str(exc).split(": ", 1)[1], "--weights") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WeightsError(f"cannot read {limits.show_path(path)}: not UTF-8 text (byte {exc.start})",
                           "--weights") from None
    try:
        return json.loads(text, parse_int=_bounded_int)
    except json.JSONDecodeError as exc:
        raise WeightsError(f"{limits.show_path(path)}: not a weights file (truncated or corrupted JSON at line "
                           f"{exc.lineno}, column {exc.colno})", "--weights") from None
    except (ValueError, RecursionError) as exc:
        raise WeightsError(f"{limits.show_path(path)}: not a weights file "
                           f"({limits.clip(str(exc) or type(exc).__name__)})", "--weights") from None


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > limits.MAX_INT_DIGITS:
        raise ValueError(f"an integer of {len(text)} digits")
    return int(text)


def _only_numbers(value: Any) -> bool:
    """Nested lists of JSON numbers only (no booleans, no strings that numpy would convert)."""
    if isinstance(value, list):
        return all(_only_numbers(v) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def numeric_array(value: Any, path: Path | str, key: str) -> np.ndarray:
    """A field of nested lists of numbers as a float array; WeightsError naming the field otherwise."""
    if not _only_numbers(value):
        raise WeightsError(f"{path}: field {key!r} is not a matrix of numbers", "--weights")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):          # ragged
        raise WeightsError(f"{path}: field {key!r} is not a matrix of numbers", "--weights") from None


def trials_learned(doc: dict, path: Path | str) -> int:
    """The file's ``trials_learned``: a non-negative integer (0 when absent)."""
    trials = doc.get("trials_learned", 0)
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 0:
        raise WeightsError(f"{path}: field 'trials_learned' must be a non-negative integer", "--weights")
    return trials


def _matrix(doc: dict, key: str, rows: int, cols: int, path: Path) -> np.ndarray:
    a = numeric_array(doc.get(key), path, key)
    if a.shape != (rows, cols):
        raise WeightsError(f"{path}: field {key!r} has shape {list(a.shape)}, the network needs "
                           f"[{rows}, {cols}]", "--weights")
    if not np.isfinite(a).all():
        raise WeightsError(f"{path}: field {key!r} holds NaN or inf", "--weights")
    return a


def load_weights(path: str | os.PathLike, *, shape: list[int], bias: bool) -> dict[str, Any]:
    """Read and check a weights file for a network of ``shape``; raises WeightsError, never a traceback."""
    doc = read_json_bounded(path)
    path = Path(path)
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
    return {"W": W, "V": V, "trials_learned": trials_learned(doc, path), "config_hash": doc.get("config_hash"),
            "servostack": doc.get("servostack"), "robot": doc.get("robot"), "controller": doc.get("controller")}


# controller keys that only set the network's initial weights: loading weights replaces them
_IRRELEVANT = {"controller.network.seed", "controller.network.init_scale"}


def _differences(a: Any, b: Any, path: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            _differences(a.get(key), b.get(key), f"{path}.{key}", out)
    elif a != b and path not in _IRRELEVANT:
        out.append(f"{path} {limits.show(a, 24)} -> {limits.show(b, 24)}")


def mismatch(doc: dict, cfg: dict, config_hash: str) -> str | None:
    """What differs between the config the weights were trained with and ``cfg`` (robot and
    controller: what the network learned depends on), or None.  The shape was checked on load.
    A file that records no robot and controller (written before they were recorded) cannot be
    compared: see :func:`unverifiable`."""
    if doc.get("config_hash") == config_hash or unverifiable(doc, config_hash):
        return None
    diffs: list[str] = []
    _differences(doc["robot"], cfg["robot"], "robot", diffs)
    _differences(doc["controller"], cfg["controller"], "controller", diffs)
    if not diffs:
        return None
    more = f" (and {len(diffs) - 2} more)" if len(diffs) > 2 else ""
    return "; ".join(diffs[:2]) + more


def unverifiable(doc: dict, config_hash: str) -> str | None:
    """For a file from another config that records no robot or controller: the warning to print
    (it is loaded: nothing says what differs); else None."""
    if doc.get("config_hash") == config_hash:
        return None
    if isinstance(doc.get("robot"), dict) and isinstance(doc.get("controller"), dict):
        return None
    return (f"trained with config hash {limits.show(doc.get('config_hash'), 20)} (this config: {config_hash}); "
            "the file records no robot or controller to compare, so it is loaded unchecked")
