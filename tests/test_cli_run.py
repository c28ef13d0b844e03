"""`servostack run` end to end: exit 0, summary.json in the documented schema, the files."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from stack.cli import main
from stack.weights import load_weights
from tests.conftest import CONFIGS

TRIAL_KEYS = {"trial", "learning", "ticks", "wall_s", "rms_position_error_deg", "max_position_error_deg",
              "rms_velocity_error_deg_s", "nn_effort_share", "rms_voltage", "faults"}


def test_run_writes_results(tmp_path: Path, capsys) -> None:
    out = tmp_path / "res"
    status = main(["run", str(CONFIGS / "paper_simulation.yaml"), "--trials", "2", "--out", str(out),
                   "--set", "trajectory.period_s=1.0", "--set", "trajectory.amplitude_deg=[10, 8]",
                   "--run-infeasible"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "trial 1 (learning)" in captured.err          # progress while trials run
    assert "rms err" in captured.out                      # the table
    summary = json.loads((out / "summary.json").read_text())
    assert {"config", "driver", "period_s", "trials"} <= set(summary)
    assert summary["driver"] == "sim" and summary["period_s"] == 0.001
    assert len(summary["trials"]) == 3
    for t in summary["trials"]:
        assert TRIAL_KEYS <= set(t)
        assert t["ticks"] == 1000 and len(t["rms_position_error_deg"]) == 2
    # time series: one CSV per trial with the documented columns
    with open(out / "trial_1.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:3] == ["t_s", "theta_d_deg_1", "theta_d_deg_2"]
    assert len(rows[0]) == 15 and len(rows) == 1001
    w = load_weights(out / "weights.json", shape=[4, 4, 2], bias=False)
    assert w["trials_learned"] == 2
    for name in summary.get("figures", []):
        assert (out / name).stat().st_size > 1000


def test_trials_zero_runs_pd_only(tmp_path: Path) -> None:
    status = main(["run", str(CONFIGS / "paper_simulation.yaml"), "--trials", "0", "--out", str(tmp_path),
                   "--quiet", "--set", "output.figures=false", "--set", "trajectory.period_s=0.5",
                   "--set", "trajectory.amplitude_deg=[5, 4]", "--run-infeasible"])
    assert status == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [t["learning"] for t in summary["trials"]] == [False]


def test_realtime_run_reports_lateness(tmp_path: Path) -> None:
    """--realtime paces on the clock: each trial and the whole run carry lateness figures."""
    status = main(["run", str(CONFIGS / "paper_simulation.yaml"), "--trials", "1", "--out", str(tmp_path),
                   "--realtime", "--quiet", "--set", "output.figures=false", "--set", "trajectory.period_s=0.2",
                   "--set", "trajectory.amplitude_deg=[1, 1]", "--run-infeasible"])
    assert status == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["realtime"] is True
    for t in summary["trials"]:
        rt = t["realtime"]
        assert rt["ticks"] == t["ticks"] == 200
        assert {"lateness_p50_us", "lateness_p99_us", "lateness_max_us", "overruns"} <= set(rt)
        assert sum(rt["lateness_histogram_us"].values()) == 200
    assert summary["realtime_run"]["ticks"] == 200 + 2 * 200
