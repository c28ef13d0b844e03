"""tools/mutants.py: every mutant's patch matches today's code exactly once, and a patch that does not
apply is reported as such (never as killed) and makes the tool exit non-zero without aborting."""
from __future__ import annotations

import dataclasses
import sys

import pytest

from tests.conftest import ROOT, load_tool


@pytest.fixture(scope="module")
def mutants():
    module = load_tool("mutants")
    yield module
    sys.modules.pop(module.__name__, None)


def test_every_mutant_applies_exactly_once_to_the_current_code(mutants) -> None:
    names = [m.name for m in mutants.MUTANTS]
    assert len(names) == len(set(names))
    for m in mutants.MUTANTS:
        text = (ROOT / m.path).read_text(encoding="utf-8")
        assert text.count(m.old) == 1, f"{m.name}: its patch no longer matches {m.path}"
        assert mutants.patched(m, text) != text
        assert m.tests and all((ROOT / t).is_file() for t in m.tests if t.startswith("tests/"))


def test_the_issue_list_of_mutants_is_there(mutants) -> None:
    names = {m.name for m in mutants.MUTANTS}
    assert {"safe_stop_no_zero_volt_write", "sensitivity_reset_removed", "dac_lsb_doubled",
            "servoio_clip_removed", "can_tick_echo_check_removed", "can_drive_fault_bit_ignored",
            "can_duplicate_feedback_accepted", "deadzone_hard_switch"} <= names


def test_a_patch_that_does_not_apply_is_reported_and_the_tool_goes_on(mutants, monkeypatch, tmp_path, capsys) -> None:
    good = next(m for m in mutants.MUTANTS if m.name == "deadzone_hard_switch")
    stale = dataclasses.replace(good, name="stale_one", old="this snippet is not in the file\n")
    missing = dataclasses.replace(good, name="missing_file", path="stack/no_such_module.py")
    with pytest.raises(mutants.PatchError, match="patch does not apply"):
        mutants.patched(stale, (ROOT / good.path).read_text(encoding="utf-8"))
    monkeypatch.setattr(mutants, "MUTANTS", (stale, missing))
    out = tmp_path / "table.md"
    status = mutants.main(["--no-baseline", "--markdown", str(out)])
    table = out.read_text()
    assert status == 1
    assert table.count("**patch does not apply**") == 2 and "0 of 2 mutants killed" in table
    assert "patch does not apply: stale_one, missing_file" in table
    assert "the snippet matches 0 times" in capsys.readouterr().err
