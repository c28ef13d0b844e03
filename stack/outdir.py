"""A results folder written as a unit: old results or new results after a crash, never a mix.

The rule (README.md, "Reading the results"):

* ``--out DIR`` is checked before the run starts: it must not be a symbolic link; if it exists it
  must be a directory that is empty or holds a servostack results set (a ``summary.json``), and is
  then **replaced whole** by the new run (stale ``trial_<k>.csv`` of a longer earlier run go with
  it); otherwise the nearest existing parent must be a directory we can write;
* the run writes into a new sibling directory ``.<name>.partial-<pid>-<random>`` (each trial's CSV
  as the trial ends), files created with ``O_EXCL | O_NOFOLLOW`` and mode 0644, each fsync'ed;
* at the end the new directory is swapped in with one atomic ``renameat2(RENAME_EXCHANGE)`` (or a
  plain ``rename`` when ``DIR`` does not exist), the parent directory fsync'ed, and the old one
  removed (``shutil.rmtree`` never follows symbolic links);
* a file the run itself wrote into the existing folder meanwhile (a CAN log given inside it) is
  carried into the new set;
* a run that ends before its first trial (bus unavailable, a fault or a signal at start) never
  replaces existing results: it writes only into a new (or empty) folder, a summary.json saying
  why (bad input is refused before anything is written);
* a killed run leaves its partial directory, which the next run into the same ``DIR`` removes
  once the process that made it is gone.
"""
from __future__ import annotations

import ctypes
import errno
import os
import re
import secrets
import shutil
import stat
from pathlib import Path
from typing import Callable, TextIO

from stack import limits
from stack.errors import ConfigError

FILE_MODE = 0o644
DIR_MODE = 0o755
MARKER = "summary.json"          # what makes an existing folder a results set we may replace
# files a results set itself consists of (never carried from the old set into the new one)
_OLD_SET_FILE = re.compile(r"(summary\.json|config\.yaml|weights\.json|controller_state\.json"
                           r"|trial_\d+\.csv|.*\.(png|svg|pdf))$")
_RENAME_EXCHANGE = 2


_NAME_MAX = 255                  # bytes of one file name (Linux, macOS)
_SIBLING_EXTRA = len(".") + len(".partial-") + 10 + 1 + 8 + 1   # the partial sibling's additions (pid, tag)


def validate_out(path: Path, key: str = "--out") -> Path:
    """The absolute results folder, checked before anything runs (ConfigError naming ``key``)."""
    out = Path(os.path.abspath(path))
    shown = limits.show_path(path)
    if out.parent == out:
        raise ConfigError(f"refusing to use the root directory as a results folder: {shown}", key)
    if len(os.fsencode(out.name)) + _SIBLING_EXTRA > _NAME_MAX:
        raise ConfigError(f"the folder name is {len(os.fsencode(out.name))} bytes; at most "
                          f"{_NAME_MAX - _SIBLING_EXTRA} (its partial sibling .<name>.partial-<pid>-<tag> must "
                          f"fit the file system's {_NAME_MAX})", key)
    try:
        st = os.lstat(out)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise ConfigError(f"cannot use {shown}: {exc.strerror}", key) from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise ConfigError(f"{shown} is a symbolic link; give the directory itself", key)
        if not stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"{shown} exists and is not a directory", key)
        cwd = Path(os.getcwd())
        if out == cwd or out in cwd.parents:
            raise ConfigError(f"{shown} is the current directory or holds it; it would be replaced whole", key)
        if any(os.scandir(out)) and not os.path.isfile(out / MARKER):
            raise ConfigError(f"{shown} exists, is not empty and holds no {MARKER}: not a results folder, "
                              "so it is not replaced", key)
        if not os.access(out, os.W_OK | os.X_OK):
            raise ConfigError(f"{shown} is not writable", key)
    parent = out.parent
    while not os.path.lexists(parent):
        parent = parent.parent
    if not os.path.isdir(parent):
        raise ConfigError(f"{limits.show_path(parent)} is not a directory (in {shown})", key)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot create results in {limits.show_path(parent)}: not writable", key)
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two directory entries (Linux renameat2); False where it is not available."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD = -100
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


class ResultsDir:
    """A new results set, written into a sibling temporary directory and swapped in by :meth:`commit`."""

    def __init__(self, out: Path | str) -> None:
        self.out = Path(os.path.abspath(out))
        self.tmp: Path | None = None

    @property
    def _prefix(self) -> str:
        return f".{self.out.name}."

    def _clean_stale(self) -> None:
        """Remove partial/old siblings left by killed runs into the same folder (process gone)."""
        for entry in os.scandir(self.out.parent):
            name = entry.name
            if not name.startswith(self._prefix) or not entry.is_dir(follow_symlinks=False):
                continue
            parts = name[len(self._prefix):].split("-")
            if len(parts) == 3 and parts[0] in ("partial", "old") and parts[1].isdigit() \
                    and not _pid_alive(int(parts[1])):
                shutil.rmtree(entry.path, ignore_errors=True)

    def path(self) -> Path:
        """The temporary directory (created on first use: a run that never writes touches nothing)."""
        if self.tmp is None:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self._clean_stale()
            tmp = self.out.parent / f"{self._prefix}partial-{os.getpid()}-{secrets.token_hex(4)}"
            os.mkdir(tmp, 0o700)
            self.tmp = tmp
        return self.tmp

    def write(self, name: str, fill: Callable[[TextIO], None]) -> None:
        """Create ``name`` (never following a link, never over an existing file), fill it, fsync it."""
        if "/" in name or name.startswith("."):
            raise ValueError(f"not a plain file name: {name!r}")
        fd = os.open(self.path() / name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                     | getattr(os, "O_CLOEXEC", 0), FILE_MODE)
        os.fchmod(fd, FILE_MODE)                     # whatever the umask
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fill(fh)
            fh.flush()
            os.fsync(fh.fileno())

    def adopt(self, name: str) -> None:
        """A file another library wrote into :meth:`path` (figures): regular, mode 0644, fsync'ed."""
        p = self.path() / name
        fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise OSError(errno.EINVAL, "not a regular file", str(p))
            os.fchmod(fd, FILE_MODE)
            os.fsync(fd)
        finally:
            os.close(fd)

    def fresh(self) -> bool:
        """Whether the results folder does not exist yet (or is an empty directory)."""
        out = self.out
        if not os.path.lexists(out):
            return True
        if os.path.islink(out) or not os.path.isdir(out):
            return False
        with os.scandir(out) as it:
            return next(it, None) is None

    def carry_files_written_since(self, since_ns: int) -> list[str]:
        """Files the run itself wrote into the existing folder meanwhile (a CAN log given inside
        it): regular files modified since ``since_ns`` and not part of the new set are hard-linked
        into it, so replacing the folder whole does not lose them.  Returns their names."""
        out, carried = self.out, []
        if os.path.islink(out) or not os.path.isdir(out):
            return carried
        for entry in os.scandir(out):
            if (not entry.is_file(follow_symlinks=False) or entry.name.startswith(".")
                    or _OLD_SET_FILE.match(entry.name)):   # the old set's own files are never carried
                continue
            if entry.stat(follow_symlinks=False).st_mtime_ns < since_ns or os.path.lexists(self.path() / entry.name):
                continue
            try:
                os.link(entry.path, self.path() / entry.name, follow_symlinks=False)
            except OSError:
                shutil.copy2(entry.path, self.path() / entry.name, follow_symlinks=False)
                self.adopt(entry.name)
            carried.append(entry.name)
        return carried

    def commit(self) -> None:
        """Swap the new results in: atomic, then the old set is removed."""
        tmp = self.path()
        os.chmod(tmp, DIR_MODE)
        _fsync_dir(tmp)
        out = self.out
        if not os.path.lexists(out):
            os.rename(tmp, out)
        elif os.path.islink(out) or not os.path.isdir(out):
            raise OSError(errno.EEXIST, "the results folder was replaced by something else meanwhile", str(out))
        elif _exchange(tmp, out):
            pass                                       # tmp now holds the old results
        else:                                          # no renameat2: two renames (a short window)
            old = out.parent / f"{self._prefix}old-{os.getpid()}-{secrets.token_hex(4)}"
            os.rename(out, old)
            os.rename(tmp, out)
            tmp = old
        _fsync_dir(out.parent)
        self.tmp = None
        if os.path.lexists(tmp):
            shutil.rmtree(tmp, ignore_errors=True)

    def discard(self) -> None:
        """Drop the new results (the old ones stay)."""
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
