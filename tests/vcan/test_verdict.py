"""The vcan tier's verdict (tools/vcan_vm/verdict.py): a tier that tested nothing never passes.

Runs on the host in the default suite (not marked ``vcan``): it checks the guard, not CAN.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

VERDICT_PATH = Path(__file__).resolve().parents[2] / "tools" / "vcan_vm" / "verdict.py"
spec = importlib.util.spec_from_file_location("vcan_verdict", VERDICT_PATH)
verdict_module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(verdict_module)
NOTHING_TESTED = verdict_module.NOTHING_TESTED


def junit(tmp_path: Path, tests: int, skipped: int, failures: int = 0, errors: int = 0) -> Path:
    path = tmp_path / "junit.xml"
    path.write_text(f'<?xml version="1.0" encoding="utf-8"?><testsuites><testsuite name="pytest" '
                    f'errors="{errors}" failures="{failures}" skipped="{skipped}" tests="{tests}" '
                    f'time="1.0"></testsuite></testsuites>')
    return path


@pytest.mark.parametrize("tests, skipped", [(0, 0), (3, 3)])
def test_nothing_collected_or_everything_skipped_is_not_a_pass(tmp_path: Path, tests: int,
                                                              skipped: int) -> None:
    status, message = verdict_module.verdict(0, junit(tmp_path, tests, skipped), strict=False)
    assert status == NOTHING_TESTED
    assert "DID NOT RUN" in message


def test_no_tests_collected_status_is_not_a_pass(tmp_path: Path) -> None:
    status, _ = verdict_module.verdict(5, junit(tmp_path, 0, 0), strict=False)
    assert status == NOTHING_TESTED


def test_missing_report_is_not_a_pass(tmp_path: Path) -> None:
    assert verdict_module.verdict(0, tmp_path / "absent.xml", strict=False)[0] == NOTHING_TESTED
    assert verdict_module.verdict(2, tmp_path / "absent.xml", strict=False)[0] == 2


def test_some_tests_run_passes_and_strict_rejects_skips(tmp_path: Path) -> None:
    report = junit(tmp_path, 9, 2)
    status, message = verdict_module.verdict(0, report, strict=False)
    assert (status, message) == (0, "vcan tier: PASSED (7 run, 2 skipped, 0 failed, 0 errors)")
    assert verdict_module.verdict(0, report, strict=True)[0] == NOTHING_TESTED


def test_failures_keep_pytest_status(tmp_path: Path) -> None:
    status, message = verdict_module.verdict(1, junit(tmp_path, 9, 0, failures=2), strict=False)
    assert status == 1 and "FAILED" in message and "2 failed" in message
