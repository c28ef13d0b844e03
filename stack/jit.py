"""The one place numba is configured.

Hot-path kernels (plant, estimators, controller terms) are small functions over preallocated
arrays compiled with :func:`njit`; compiled code is cached on disk (``cache=True``), so only the
first run on a machine pays the compile time.  Setting ``SERVOSTACK_NO_JIT=1`` runs the same
functions as plain Python (slow, but handy in a debugger).
"""
from __future__ import annotations

import os
from typing import Any, Callable

if os.environ.get("SERVOSTACK_NO_JIT"):
    def njit(*args: Any, **kwargs: Any) -> Callable:
        if args and callable(args[0]):
            return args[0]
        return lambda f: f
else:
    import numba

    def njit(*args: Any, **kwargs: Any) -> Callable:
        kwargs.setdefault("cache", True)
        kwargs.setdefault("nogil", True)
        if args and callable(args[0]):
            return numba.njit(**kwargs)(args[0])
        return numba.njit(*args, **kwargs)
