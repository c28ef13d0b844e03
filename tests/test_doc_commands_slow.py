"""The long documented commands (the fault campaign, the mutants, the slow suites), run as written.

``-m slow``: minutes to an hour on 2 cores; the default suite checks that every such command of
README.md and docs/*.md is listed here through ``tests/doccommands.py``.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from doccommands import ROOT, commands_of, run_as_written, runner_env

SLOW = [(block, command) for block, commands in commands_of("slow") for command in commands]


@pytest.mark.slow
@pytest.mark.parametrize("block, command", SLOW, ids=[f"{b.doc}:{c}" for b, c in SLOW])
def test_a_long_documented_command_runs_as_written(block, command: str) -> None:
    run_as_written(block, [command], Path(ROOT), runner_env(), timeout_s=4 * 3600)
