"""Shared test helpers: paths and a loader for the shipped configs."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

from stack.config import load_config

# property tests are deterministic too: the same examples on every run and machine
settings.register_profile("servostack", derandomize=True, print_blob=True)
settings.load_profile("servostack")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture
def paper_cfg():
    """The paper simulation config (Section 6.2), figures off; pass overrides as a list."""
    def load(*overrides: str) -> dict:
        return load_config(CONFIGS / "paper_simulation.yaml", ["output.figures=false", *overrides])
    return load
