"""Whole runs over CAN: the same results as the in-process simulation, and a safe stop on a silent drive."""
from __future__ import annotations

from pathlib import Path

import copy
import itertools
import json

import pytest

from stack.cli import main
from stack.config import load_config
from stack.runner import run_experiment

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/paper_simulation.yaml")
_channels = itertools.count()


def _with_driver(name: str, **options: object) -> dict:
    cfg = copy.deepcopy(CFG)
    cfg["driver"] = {"name": name, "options": dict(options)}
    return cfg


def test_can_run_gives_the_same_rms_errors_as_sim() -> None:
    can_summary = run_experiment(_with_driver("can", channel=f"test-can-run-{next(_channels)}"), trials=1)
    sim_summary = run_experiment(_with_driver("sim"), trials=1)
    assert can_summary["completed"] and sim_summary["completed"]
    assert len(can_summary["trials"]) == len(sim_summary["trials"]) == 2
    for a, b in zip(can_summary["trials"], sim_summary["trials"]):
        assert a["ticks"] == b["ticks"]
        assert a["rms_position_error_deg"] == pytest.approx(b["rms_position_error_deg"], abs=1e-9, rel=0)
    stats = can_summary["trials"][-1]["driver_stats"]
    assert stats["bus_load_pct"] <= 50.0 and stats["frames_lost"] == 0


def test_drive_falling_silent_stops_the_run_with_exit_1_and_results_written(tmp_path) -> None:
    config = tmp_path / "silent.yaml"
    config.write_text(json.dumps({
        "extends": str(ROOT / "configs" / "paper_simulation.yaml"),
        "trials": {"count": 1},
        "output": {"figures": False},
        "driver": {"name": "can", "options": {"channel": f"test-can-run-{next(_channels)}",
                                              "feedback_timeout_s": 0.001, "drive_silent_after_s": 2.5}},
    }))
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--quiet"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert [f["code"] for f in summary["faults"]] == ["drive_timeout"]
    # lead-in 2000 ticks, then trial 0 stops within 3 ticks of the silence at t = 2.5 s
    assert 500 <= summary["trials"][0]["ticks"] <= 503
