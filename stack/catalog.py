"""The shipped configs, addressable by name: ``servostack run paper_simulation``.

The repository keeps them in ``configs/`` (DESIGN.md's layout); the distribution installs that
directory as the package ``servostack_configs`` (``[tool.setuptools.package-dir]`` in
pyproject.toml), so they are found through :mod:`importlib.resources` in a wheel install, an
editable install and a source checkout alike.  A name is the file name with or without ``.yaml``.
A path that exists always wins over a name.
"""
from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from stack.errors import ConfigError

PACKAGE = "servostack_configs"
_SOURCE_TREE = Path(__file__).resolve().parents[1] / "configs"


def config_dir() -> Path:
    """The directory of the shipped configs (the installed package, else the source tree's)."""
    try:
        root = resources.files(PACKAGE)
    except ModuleNotFoundError:
        return _SOURCE_TREE
    return Path(str(root))


def shipped() -> dict[str, Path]:
    """Name -> path of every shipped config, sorted by name."""
    d = config_dir()
    return {p.stem: p for p in sorted(d.glob("*.yaml"))}


def describe(path: Path) -> str:
    """The first comment line of a config file (what it is), or ''."""
    try:
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.startswith("#"):
                return line.lstrip("# ").strip()
            if line.strip():
                break
    except OSError:
        pass
    return ""


def lookup(name: str) -> Path | None:
    """The shipped config called ``name`` (``paper_simulation`` or ``paper_simulation.yaml``)."""
    if os.sep in name or (os.altsep and os.altsep in name):
        return None
    stem = name[:-5] if name.endswith(".yaml") else name
    return shipped().get(stem)


def resolve(path: str | os.PathLike, key: str = "config") -> Path:
    """A config argument as a file: an existing path as given, else a shipped config's name.

    Raises ConfigError naming the shipped configs when it is neither."""
    p = Path(path)
    if p.exists():
        return p
    found = lookup(str(path))
    if found is not None:
        return found
    if os.sep in str(path) or str(path).endswith(".yaml"):
        raise ConfigError(f"file not found: {path}", key)
    names = ", ".join(shipped()) or "none"
    raise ConfigError(f"file not found: {path} (not a file, nor a shipped config: {names})", key)
