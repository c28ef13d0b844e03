"""numba's on-disk cache never runs stale code (stack.jit): it keys a kernel's cache on its own
file only (numba issue #1833), so servostack keeps every kernel's cache in a folder named after a
hash of all its sources.  A kernel that calls a kernel of another module must see that module's
edit on the next run."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from stack import jit

CALLER = '''
from stack.jit import njit
from stack.callee import g


@njit
def f(x):
    return g(x) + 1.0
'''
CALLEE = '''
from stack.jit import njit


@njit
def g(x):
    return {value} * x
'''


def _tree(tmp_path: Path, value: float) -> Path:
    root = tmp_path / "tree"
    (root / "stack").mkdir(parents=True, exist_ok=True)
    shutil.copy(Path(jit.__file__), root / "stack" / "jit.py")
    (root / "stack" / "__init__.py").write_text("")
    (root / "stack" / "caller.py").write_text(CALLER)
    (root / "stack" / "callee.py").write_text(CALLEE.format(value=value))
    return root


def _run(root: Path, cache: Path) -> tuple[float, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "SERVOSTACK_NO_JIT")}
    env.update(PYTHONPATH=str(root), XDG_CACHE_HOME=str(cache))
    code = ("from stack.caller import f; from stack import jit; "
            "print(f(2.0), f._cache._cache_path, sep='|')")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300,
                         cwd=root, check=True).stdout.strip()
    value, path = out.split("|")
    return float(value), path


@pytest.mark.skipif(bool(os.environ.get("SERVOSTACK_NO_JIT")), reason="plain Python: nothing is cached")
def test_an_edit_in_a_called_kernel_is_compiled_afresh(tmp_path):
    cache = tmp_path / "cache"
    root = _tree(tmp_path, 3.0)
    first, folder = _run(root, cache)
    again, same = _run(root, cache)
    assert first == again == 7.0 and same == folder and list(Path(folder).glob("*.nbi"))   # cached, reused
    (root / "stack" / "callee.py").write_text(CALLEE.format(value=5.0))                   # only the callee
    edited, other = _run(root, cache)
    assert edited == 11.0, "the caller ran its stale machine code"
    assert other != folder and other.startswith(str(cache / "servostack" / "numba"))


def test_the_cache_folder_follows_the_sources_and_numba_cache_dir(tmp_path):
    here = jit.cache_dir({"XDG_CACHE_HOME": str(tmp_path)})
    assert here == tmp_path / "servostack" / "numba" / jit.source_hash()
    assert jit.cache_dir({"NUMBA_CACHE_DIR": str(tmp_path / "n")}) == tmp_path / "n" / f"servostack-{jit.source_hash()}"


def test_a_users_numba_cache_dir_is_never_pruned(tmp_path):
    """Under NUMBA_CACHE_DIR (even one named "numba") servostack only adds its folder."""
    users = tmp_path / "numba"
    for k in range(5):
        (users / f"theirs{k}").mkdir(parents=True)
    env = {k: v for k, v in os.environ.items() if k != "SERVOSTACK_NO_JIT"}
    env["NUMBA_CACHE_DIR"] = str(users)
    subprocess.run([sys.executable, "-c", "import stack.jit"], env=env, check=True, timeout=120)
    assert {f"theirs{k}" for k in range(5)} <= {p.name for p in users.iterdir()}


def test_old_caches_are_pruned_to_the_most_recent(tmp_path):
    base = tmp_path / "servostack" / "numba"
    for k in range(5):
        (base / f"old{k}").mkdir(parents=True)
        os.utime(base / f"old{k}", (1000 + k, 1000 + k))
    jit._prune(base / "current")
    assert sorted(p.name for p in base.iterdir()) == ["current", "old3", "old4"]
