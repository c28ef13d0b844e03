"""The commands of README.md and docs/*.md, and who runs each one as written.

One extraction serves the checks of the default suite (``tests/test_doc_commands.py``: every command
parses, and every command has a runner) and the runners themselves (``-m docs`` on the host, the
vcan and comedi tiers in their VM, ``-m slow``, and the CI scripts that hold a command verbatim).

A code block is a fenced block or a 4-space-indented one.  Fences with an info string other than
``sh``/``console``/``python`` (``text``, ``yaml``, ``toml``) hold no commands.  A ``python`` block
is a fragment unless annotated ``<!-- run: host -->`` on the line before its fence.  In a shell
block every line is a command (``\\`` continuations joined, ``# ...`` comments dropped, ``&&``/``;``
chains split); an annotation ``<!-- run: vcan -->`` or ``<!-- run: comedi -->`` before the fence
says the block needs that tier's device.  Who runs a command (``runner``):

* ``ci``: it stands verbatim in ``.ci/run``, ``tools/wheel-check`` or ``tools/vcan-vm`` (CI runs them);
* ``vcan`` / ``comedi``: the tier's ``test_doc_commands.py`` runs the block in the VM;
* ``slow``: ``tests/test_doc_commands_slow.py`` runs it (``-m slow``: minutes to an hour);
* ``synopsis``: a usage line with placeholders (``CONFIG``, ``[--trials N]``): parsed, not run;
* ``host``: everything else, run by ``tests/test_doc_commands_run.py`` (``-m docs``, a CI step).
"""
from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CI_SCRIPTS = [ROOT / ".ci" / "run", ROOT / "tools" / "wheel-check", ROOT / "tools" / "vcan-vm"]
SHELL_FENCES = {"", "sh", "console", "bash"}
ANNOTATION = re.compile(r"<!--\s*run:\s*(\w+)\s*-->")
SLOW_PREFIXES = ("python tools/fault_campaign.py", "python tools/mutants.py", "python tools/lost_feedback.py",
                 "python tools/bench_", "python tools/learning_suite.py", "python -m pytest -q -m slow")


@dataclass
class Block:
    """One code block of a document: its shell or python text and what it needs."""

    doc: str
    line: int                       # 1-based line of the block's first line
    language: str                   # "" (shell), "python"
    needs: str                      # "host", "vcan", "comedi" (the annotation; host by default)
    lines: list[str] = field(default_factory=list)

    @property
    def text(self) -> str:
        return "\n".join(self.lines) + "\n"

    def commands(self) -> list[str]:
        """The block's commands: continuations joined, comments dropped, chains split."""
        if self.language == "python":
            return []
        joined: list[str] = []
        for raw in self.lines:
            line = raw.strip()
            if joined and joined[-1].endswith("\\"):
                joined[-1] = joined[-1][:-1].rstrip() + " " + line
            else:
                joined.append(line)
        out = []
        for line in joined:
            line = re.split(r"(?:^|\s+)#(?:\s|$)", line, maxsplit=1)[0].strip()
            out += [part for part in re.split(r"\s*(?:&&|;)\s*", line) if part]
        return out


def blocks(doc: Path) -> list[Block]:
    """The shell and python code blocks of one document."""
    found: list[Block] = []
    text = doc.read_text(encoding="utf-8").splitlines()
    current: Block | None = None
    in_other_fence = False
    previous = ""
    for number, raw in enumerate(text, 1):
        stripped = raw.strip()
        if stripped.startswith("```"):
            if current is not None:
                found.append(current)
                current = None
            elif in_other_fence:
                in_other_fence = False
            else:
                language = stripped[3:].strip().lower()
                note = ANNOTATION.search(previous)
                needs = note.group(1) if note else "host"
                if language in SHELL_FENCES:
                    current = Block(doc.name, number + 1, "", needs)
                elif language == "python" and note:
                    current = Block(doc.name, number + 1, "python", needs)
                else:
                    in_other_fence = True
        elif current is not None:
            current.lines.append(raw)
        elif not in_other_fence and raw.startswith("    ") and stripped and not _in_list(text, number):
            if found and found[-1].doc == doc.name and found[-1].line + len(found[-1].lines) == number \
                    and found[-1].language == "":
                found[-1].lines.append(raw)
            else:
                note = ANNOTATION.search(text[number - 3]) if number >= 3 else None
                found.append(Block(doc.name, number, "", note.group(1) if note else "host", [raw]))
        if stripped:
            previous = stripped
    return found


def _in_list(text: list[str], number: int) -> bool:
    """An indented line that continues a list item or a table is prose, not code."""
    for back in range(number - 2, -1, -1):
        line = text[back]
        if not line.strip():
            return False
        if not line.startswith("    "):
            return bool(re.match(r"\s*([-*]|\d+\.)\s", line)) or line.lstrip().startswith("|")
    return False


def all_blocks() -> list[Block]:
    return [b for doc in DOCS for b in blocks(doc)]


def is_synopsis(command: str) -> bool:
    words = command.split()
    return any(w.startswith(("[", "{")) or (w.isupper() and len(w) > 1) or w.endswith((".yaml]", "..."))
               for w in words[1:])


def _ci_text() -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in CI_SCRIPTS)


def runner(command: str, block: Block, ci_text: str | None = None) -> str:
    """Who runs ``command`` of ``block`` as written (see the module docstring)."""
    if is_synopsis(command):
        return "synopsis"
    if re.search(r"(^|[\s&;(\"'])" + re.escape(command) + r"($|[\s;)&|\"'])", ci_text or _ci_text(), re.M):
        return "ci"
    if block.needs in ("vcan", "comedi"):
        return block.needs
    if command.startswith(SLOW_PREFIXES):
        return "slow"
    return "host"


def commands_by_runner() -> dict[str, list[tuple[Block, str]]]:
    ci = _ci_text()
    out: dict[str, list[tuple[Block, str]]] = {}
    for block in all_blocks():
        if block.language == "python":          # a runnable python block: one "command", its text
            out.setdefault(block.needs, []).append((block, ""))
        for command in block.commands():
            out.setdefault(runner(command, block, ci), []).append((block, command))
    return out


SERVER_READY = "Ctrl-C to stop"          # what `servostack drive` prints once it serves the bus


def run_as_written(block: Block, commands: list[str], cwd: Path, env: dict[str, str],
                   timeout_s: float = 1800.0, ready_s: float = 300.0,
                   allowances: Callable[[str], list[str]] | None = None) -> None:
    """Run ``commands`` of ``block`` as a user would, in ``cwd``: a ``servostack drive`` is terminal
    1 (started in the background; what follows waits until it prints that it serves the bus), every
    other command must exit 0 (``python`` blocks run as a script); the drives get Ctrl-C at the end.
    ``allowances(command)``: arguments appended to a command (the VM tiers' timing allowances under
    software emulation; printed, and named in a failure).  Raises AssertionError naming the
    document, the line and the command."""
    import shlex
    import signal
    import subprocess
    import sys
    import tempfile
    import time

    servers: list[tuple[str, subprocess.Popen, object]] = []
    where = f"{block.doc}:{block.line}"
    try:
        for command in commands:
            extra = allowances(command) if allowances is not None else []
            if extra:
                command = f"{command} {shlex.join(extra)}"
                print(f"{where}: under emulation, with the timing allowances: {command}", flush=True)
            if block.language == "python":
                argv, shown = [sys.executable, "-c", block.text], "the python block"
            else:
                argv, shown = ["bash", "-c", command], command
            if command.startswith("servostack drive "):
                log = tempfile.TemporaryFile(mode="w+")
                proc = subprocess.Popen(["bash", "-c", "exec " + command], cwd=cwd, env=env,
                                        stdout=log, stderr=subprocess.STDOUT, text=True)
                servers.append((command, proc, log))
                deadline = time.monotonic() + ready_s
                while True:
                    log.seek(0)
                    said = log.read()
                    if SERVER_READY in said:
                        break
                    assert proc.poll() is None and time.monotonic() < deadline, \
                        f"{where}: `{command}` did not start serving (exit {proc.poll()}):\n{said[-2000:]}"
                    time.sleep(0.2)
                continue
            done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s)
            assert done.returncode == 0, (f"{where}: `{shown}` exited {done.returncode}\n"
                                          f"{done.stdout[-1500:]}\n{done.stderr[-2500:]}")
    finally:
        for command, proc, log in servers:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            log.close()


def scratch_checkout(path: Path) -> Path:
    """A directory where documented commands run as in a checkout (configs, drivers, tools and
    examples linked; results and logs land here)."""
    path.mkdir(parents=True, exist_ok=True)
    for name in ("configs", "drivers", "tools", "examples"):
        if not (path / name).exists():
            (path / name).symlink_to(ROOT / name)
    return path


def runner_env() -> dict[str, str]:
    """The environment of the documented commands: this python's bin first on PATH, no display."""
    import os
    import sys
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    return env


def commands_of(runner_name: str) -> list[tuple[Block, list[str]]]:
    """The blocks (in document order) with their commands for ``runner_name``."""
    grouped: dict[tuple[str, int], tuple[Block, list[str]]] = {}
    for block, command in commands_by_runner().get(runner_name, []):
        grouped.setdefault((block.doc, block.line), (block, []))[1].append(command)
    return list(grouped.values())


def distinct_blocks(runner_name: str) -> list[tuple[Block, list[str]]]:
    """``commands_of(runner_name)`` without the blocks whose commands another block already has
    (the same commands in README.md and a docs page run once)."""
    seen: set[tuple[str, ...]] = set()
    out = []
    for block, commands in commands_of(runner_name):
        key = tuple(commands) if block.language != "python" else (block.text,)
        if key not in seen:
            seen.add(key)
            out.append((block, commands))
    return out


def tier_test(tier: str, allowances: Callable[[str], list[str]] | None = None):
    """The test a VM tier's ``test_doc_commands.py`` holds: each distinct ``<!-- run: TIER -->``
    block, run as written on the tier's device (``servostack drive`` as terminal 1), with
    ``allowances`` appended to a command where the tier runs under software emulation."""
    import os

    import pytest

    found = distinct_blocks(tier)
    emulated = bool(os.environ.get("SERVOSTACK_TIER_VM"))

    @getattr(pytest.mark, tier)
    @pytest.mark.parametrize("block, commands", found, ids=[f"{b.doc}:{b.line}" for b, _ in found])
    def test(block: Block, commands: list[str], tmp_path: Path) -> None:
        run_as_written(block, commands, scratch_checkout(tmp_path / "work"), runner_env(),
                       allowances=allowances if emulated else None)
    return test
