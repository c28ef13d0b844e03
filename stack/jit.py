"""The one place numba is configured.

Hot-path kernels (plant, estimators, controller terms) are small functions over preallocated
arrays compiled with :func:`njit`; compiled code is cached on disk (``cache=True``), so only the
first run on a machine pays the compile time.  Setting ``SERVOSTACK_NO_JIT=1`` runs the same
functions as plain Python (slow, but handy in a debugger).

**Where the cache lives.**  numba keys a function's cache on its own source file only, so a change
in a kernel it calls from another module goes unseen and the old machine code keeps running
(numba issue #1833; measured here: a broken ``stack/robot/chain.py`` left the compiled plant's
whole-run tests green until its cache files were deleted).  So the cache of every servostack
kernel lives in a folder named after a hash of all of servostack's Python sources
(``stack/``, ``drivers/``): any edit, upgrade or checkout of another commit compiles afresh, and
the same sources reuse their cache.  The folder is ``$NUMBA_CACHE_DIR/servostack-<hash>`` when
``NUMBA_CACHE_DIR`` is set, else ``$XDG_CACHE_HOME`` (default ``~/.cache``)
``/servostack/numba/<hash>``; the three most recent are kept.
"""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path
from typing import Any, Callable

KEEP_CACHES = 3


def source_hash() -> str:
    """SHA-256 (16 hex digits) of servostack's Python sources: every ``*.py`` below ``stack/`` and
    ``drivers/``, by relative path and contents."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in ("stack", "drivers"):
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir(env: dict[str, str] | None = None) -> Path:
    """The cache folder of these sources (see the module docstring)."""
    env = os.environ if env is None else env
    if env.get("NUMBA_CACHE_DIR"):
        return Path(env["NUMBA_CACHE_DIR"]) / f"servostack-{source_hash()}"
    base = Path(env.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "servostack" / "numba" / source_hash()


def _prune(folder: Path) -> None:
    """Keep the ``KEEP_CACHES`` most recently used caches beside ``folder`` (ours included).  Only
    for our own folder under ``~/.cache/servostack/numba``: never under a user's ``NUMBA_CACHE_DIR``,
    whose other contents are theirs."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)
        old = sorted((p for p in folder.parent.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime,
                     reverse=True)[KEEP_CACHES:]
        for p in old:
            shutil.rmtree(p, ignore_errors=True)
    except OSError:                             # a read-only home: numba caches what it can
        pass


if os.environ.get("SERVOSTACK_NO_JIT"):
    def njit(*args: Any, **kwargs: Any) -> Callable:
        if args and callable(args[0]):
            return args[0]
        return lambda f: f
else:
    import numba

    _folder = str(cache_dir())
    if not os.environ.get("NUMBA_CACHE_DIR"):
        _prune(Path(_folder))

    def _compiled(fn: Callable, args: tuple, kwargs: dict) -> Callable:
        """numba's dispatcher for ``fn``; its cache locator is chosen here, at decoration, so
        ``CACHE_DIR`` points at our folder for our kernels only (a user's own numba code is left alone)."""
        saved = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = _folder
        try:
            return numba.njit(*args, **kwargs)(fn)
        finally:
            numba.config.CACHE_DIR = saved

    def njit(*args: Any, **kwargs: Any) -> Callable:
        kwargs.setdefault("cache", True)
        kwargs.setdefault("nogil", True)
        if args and callable(args[0]):
            return _compiled(args[0], (), kwargs)
        return lambda fn: _compiled(fn, args, kwargs)
