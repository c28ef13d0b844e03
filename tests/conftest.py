"""Shared test helpers: paths and a loader for the shipped configs."""
from __future__ import annotations

from pathlib import Path

import pytest

from stack.config import load_config

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture
def paper_cfg():
    """The paper simulation config (Section 6.2), figures off; pass overrides as a list."""
    def load(*overrides: str) -> dict:
        return load_config(CONFIGS / "paper_simulation.yaml", ["output.figures=false", *overrides])
    return load
