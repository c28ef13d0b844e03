"""Every command line in README.md and docs/*.md is well-formed as written: each ``servostack ...``
command parses with the real command-line parser and names configs that exist, each ``tools/...``
and ``python tools/...`` script exists, each ``pytest -m MARK`` names a declared marker with tests,
and no command needs sudo.  (Parsed, not executed: several need vcan0, a drive or a minute of
real time.)"""
from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT
from stack import catalog
from stack.cli import _parser

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _code_lines(text: str) -> list[str]:
    """Lines of fenced and 4-space-indented code blocks, continuations joined, comments dropped."""
    out: list[str] = []
    fenced = False
    for raw in text.splitlines():
        if raw.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced or raw.startswith("    "):
            line = raw.strip()
            if out and out[-1].endswith("\\"):
                out[-1] = out[-1][:-1] + " " + line
            else:
                out.append(line)
    return [re.split(r"\s+#\s", ln, maxsplit=1)[0].strip() for ln in out]


def _commands() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        for line in _code_lines(doc.read_text(encoding="utf-8")):
            for part in re.split(r"\s*(?:&&|;|\|)\s*", line):
                if part:
                    found.append((doc.name, part))
    return found


COMMANDS = _commands()


def _synopsis(words: list[str]) -> bool:
    return any(w.startswith(("[", "{")) or w.isupper() or w.endswith((".yaml]", "...")) for w in words[1:])


@pytest.mark.parametrize("doc, cmd", [c for c in COMMANDS if c[1].startswith("servostack ")])
def test_servostack_commands_parse(doc, cmd):
    words = shlex.split(cmd)
    if _synopsis(words):
        pytest.skip("a synopsis, not a command")
    try:
        args = _parser().parse_args(words[1:])
    except SystemExit as exc:                 # --help / --version
        assert exc.code == 0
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
            assert f"mark.{m.group(1)}" in tests, f"{doc}: {cmd}: no test is marked {m.group(1)!r} (exit 5)"


def test_no_command_needs_sudo():
    assert not [c for c in COMMANDS if c[1].startswith("sudo ")]


def test_the_extraction_finds_the_readme_commands():
    cmds = {c for _, c in COMMANDS}
    assert "servostack run configs/paper_simulation.yaml --trials 6 --out results/paper" in cmds
    assert any(c.startswith("servostack plot ") for c in cmds)
