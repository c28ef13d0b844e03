"""Shared test helpers: paths, a loader for the shipped configs, and one for the tools' scripts."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest
from hypothesis import settings

from stack.config import load_config

# property tests are deterministic too: the same examples on every run and machine
settings.register_profile("servostack", derandomize=True, print_blob=True)
settings.load_profile("servostack")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def load_tool(name: str) -> ModuleType:
    """``tools/<name>.py`` as the module ``servostack_<name>_tool``, registered in ``sys.modules``
    (dataclasses look their module up there); the caller pops it when done if it must."""
    spec = importlib.util.spec_from_file_location(f"servostack_{name}_tool", ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def paper_cfg():
    """The paper simulation config (Section 6.2), figures off; pass overrides as a list."""
    def load(*overrides: str) -> dict:
        return load_config(CONFIGS / "paper_simulation.yaml", ["output.figures=false", *overrides])
    return load
