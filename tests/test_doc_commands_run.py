"""Every host command of README.md and docs/*.md, run as written (``-m docs``; a CI step).

Each document's host commands (``tests/doccommands.py`` says which are the host's) run block by
block in document order in one scratch directory that holds the checkout's ``configs``,
``drivers``, ``tools`` and ``examples`` (so ``configs/paper_simulation.yaml`` and
``drivers/can/servostack.dbc`` resolve as in a checkout, and ``results/`` and ``run.log`` land in
the scratch directory), with the test's own python first on PATH.  Each must exit 0; a python
block marked ``<!-- run: host -->`` runs as a script.  The commands the VM tiers, the CI scripts
and ``-m slow`` run are checked to have a runner by the default suite
(``tests/test_doc_commands.py``), not run here.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from doccommands import commands_of, run_as_written, runner_env, scratch_checkout

pytestmark = pytest.mark.docs

HOST = commands_of("host")


@pytest.mark.parametrize("doc", sorted({block.doc for block, _ in HOST}))
def test_the_documents_host_commands_run_as_written(doc: str, tmp_path: Path) -> None:
    work, env = scratch_checkout(tmp_path / "work"), runner_env()
    for block, commands in HOST:
        if block.doc == doc:
            run_as_written(block, commands, work, env)
