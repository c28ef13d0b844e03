"""Bad configs exit with status 2 and one line naming the key - never a traceback."""
from __future__ import annotations

from pathlib import Path

import pytest

from stack.cli import main
from tests.conftest import CONFIGS

PAPER = str(CONFIGS / "paper_simulation.yaml")


def _run_check(capsys, *argv: str) -> tuple[int, str]:
    status = main(["check", *argv])
    err = capsys.readouterr().err.strip()
    return status, err


@pytest.mark.parametrize("override, key, words", [
    ("controller.pid.kp=[0.6, 0.1, 0.2]", "controller.pid.kp", "expected 2 numbers (one per joint), got 3"),
    ("controller.pid.kv=fast", "controller.pid.kv", "expected 2 numbers"),
    ("controller.network.hidden=2.5", "controller.network.hidden", "expected an integer"),
    ("controller.pid.kpp=1", "controller.pid.kpp", "did you mean 'kp'"),
    ("robot.period_s=-0.001", "robot.period_s", "positive"),
    ("trajectory.kind=triangel", "trajectory.kind", "did you mean 'triangle'"),
    ("controller.network.bias=3", "controller.network.bias", "true or false"),
])
def test_bad_value_names_the_key(capsys, override: str, key: str, words: str) -> None:
    status, err = _run_check(capsys, PAPER, "--set", override)
    assert status == 2
    assert len(err.splitlines()) == 1, err
    assert key in err and words in err
    assert "Traceback" not in err


def test_missing_file(capsys, tmp_path: Path) -> None:
    status, err = _run_check(capsys, str(tmp_path / "nope.yaml"))
    assert status == 2 and "file not found" in err and len(err.splitlines()) == 1


def test_missing_extends_target(capsys, tmp_path: Path) -> None:
    cfg = tmp_path / "child.yaml"
    cfg.write_text("extends: not_there.yaml\nname: child\n")
    status, err = _run_check(capsys, str(cfg))
    assert status == 2 and "extends" in err and "not_there.yaml" in err


def test_unknown_top_level_key_suggests(capsys, tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"extends: {PAPER}\ntrajectroy: {{kind: sine}}\n")
    status, err = _run_check(capsys, str(cfg))
    assert status == 2 and "trajectroy" in err and "did you mean 'trajectory'" in err


def test_yaml_syntax_error_gives_line(capsys, tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("robot: {joints: 2\n  period_s: [\n")
    status, err = _run_check(capsys, str(cfg))
    assert status == 2 and "line" in err and len(err.splitlines()) == 1


def test_circular_extends(capsys, tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    status, err = _run_check(capsys, str(tmp_path / "a.yaml"))
    assert status == 2 and "circular" in err


def test_top_level_not_a_mapping(capsys, tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("- 1\n- 2\n")
    status, err = _run_check(capsys, str(cfg))
    assert status == 2 and "mapping" in err


def test_bad_command_line_is_exit_2(capsys) -> None:
    assert main(["run", PAPER, "--trials", "many"]) == 2
    assert "invalid int value" in capsys.readouterr().err


def test_unknown_driver_is_exit_2(capsys, tmp_path: Path) -> None:
    assert main(["run", PAPER, "--driver", "simm", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "driver.name" in err and "did you mean 'sim'" in err


def test_extends_merges_and_child_wins(tmp_path: Path) -> None:
    from stack.config import load_config
    child = tmp_path / "child.yaml"
    child.write_text(f"extends: {PAPER}\ncontroller: {{pid: {{kp: [1.0, 2.0]}}}}\n")
    cfg = load_config(child)
    assert cfg["controller"]["pid"]["kp"] == [1.0, 2.0]
    assert cfg["controller"]["pid"]["kv"] == [0.8, 0.3]      # inherited
    assert cfg["trajectory"]["amplitude_deg"] == [45.0, 30.0]
