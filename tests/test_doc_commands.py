"""Every command line in README.md and docs/*.md is well-formed and has a runner that runs it as
written (``tests/doccommands.py``): each ``servostack ...`` command parses with the real parser
and names configs that exist, each ``tools/...`` script exists, each ``pytest -m MARK`` names a
declared marker that tests use, no command needs sudo, and no command that needs a device (vcan0,
/dev/comedi0) is left to the host runner (``-m docs``) without the block saying which tier runs it.
"""
from __future__ import annotations

import re
import shlex
import tomllib

import pytest

from doccommands import ROOT, all_blocks, commands_by_runner
from stack import catalog
from stack.cli import _parser

BY_RUNNER = commands_by_runner()
COMMANDS = [(b.doc, c) for pairs in BY_RUNNER.values() for b, c in pairs if c]


@pytest.mark.parametrize("doc, cmd", [c for c in COMMANDS if c[1].startswith("servostack ")])
def test_servostack_commands_parse(doc, cmd):
    words = shlex.split(cmd)
    if (doc, cmd) in {(b.doc, c) for b, c in BY_RUNNER.get("synopsis", [])}:
        pytest.skip("a synopsis, not a command")
    try:
        args = _parser().parse_args(words[1:])
    except SystemExit as exc:                 # --help / --version
        assert exc.code == 0, f"{doc}: {cmd}: the parser refused it"
        return
    config = getattr(args, "config", None)
    if config is not None:
        assert (ROOT / config).is_file() or catalog.lookup(config), f"{doc}: {cmd}: no config {config!r}"


@pytest.mark.parametrize("doc, cmd", [c for c in COMMANDS if re.match(r"(python3? )?tools/", c[1])])
def test_tools_exist(doc, cmd):
    words = shlex.split(cmd)
    script = ROOT / (words[1] if words[0].startswith("python") else words[0])
    assert script.is_file(), f"{doc}: {cmd}: no {script.relative_to(ROOT)}"


def test_pytest_markers_in_the_docs_are_declared_and_used():
    declared = {m.split(":")[0] for m in
                tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]["markers"]}
    tests = "\n".join(p.read_text() for p in (ROOT / "tests").rglob("test_*.py"))
    for doc, cmd in COMMANDS:
        m = re.search(r"pytest .*-m (\w+)", cmd)
        if m:
            assert m.group(1) in declared, f"{doc}: {cmd}: marker {m.group(1)!r} not declared"
            assert re.search(rf"mark\.{m.group(1)}\b", tests), f"{doc}: {cmd}: no test is marked {m.group(1)!r}"


def test_no_command_needs_sudo():
    assert not [c for c in COMMANDS if c[1].startswith("sudo ")]


def test_no_host_command_needs_a_device():
    """A command on vcan0 or /dev/comedi0 left to the host runner would fail there: its block must
    say which tier runs it (``<!-- run: vcan -->`` / ``<!-- run: comedi -->``)."""
    host = [(b.doc, b.line, c) for b, c in BY_RUNNER.get("host", [])
            if re.search(r"vcan|socketcan|comedi", c) and "tools/" not in c]
    assert host == []


def test_every_command_has_a_runner_and_the_tiers_have_their_runners():
    runners = set(BY_RUNNER)
    assert runners <= {"ci", "host", "vcan", "comedi", "slow", "synopsis"}, runners
    assert (ROOT / "tests" / "test_doc_commands_run.py").is_file()
    for tier in ("vcan", "comedi"):
        if BY_RUNNER.get(tier):
            assert (ROOT / "tests" / tier / "test_doc_commands.py").is_file(), tier
    if BY_RUNNER.get("slow"):
        assert (ROOT / "tests" / "test_doc_commands_slow.py").is_file()


def test_the_ci_runs_the_readme_commands_verbatim():
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    first, second = [b.text.strip() for b in all_blocks() if b.doc == "README.md"][:2]
    assert first in ci and second in ci, "README's two commands must stand in .ci/run as whole lines"
    assert "python -m pytest -q -m docs" in ci


def test_the_extraction_finds_the_readme_commands():
    cmds = {c for _, c in COMMANDS}
    assert "servostack run configs/paper_simulation.yaml --trials 6 --out results/paper" in cmds
    assert "servostack drive configs/vcan.yaml --interface socketcan --channel vcan0" in \
        {c for _, c in BY_RUNNER["vcan"]}
    assert "cantools decode drivers/can/servostack.dbc < run.log" in {c for _, c in BY_RUNNER["host"]}
    assert any(c.startswith("servostack plot ") for c in cmds)
    assert not any("│" in c or "──" in c for c in cmds), "a diagram was taken for a command"
