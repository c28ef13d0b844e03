"""``servostack tune --backend ray`` (Ray Tune, the optional ``ray`` extra): every point's metric is
that of a single run of its values, the best fragment reruns to it, and with one worker the search
is deterministic for a seed.  Slow (each search starts a local Ray instance: 20-40 s on 2 cores),
so marked slow; CI runs it in its scale step with the extras installed (.ci/run)."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from stack.cli import main
from stack.config import load_config
from stack.sweep import run_sweep
from stack.tune import point_sets

CONFIG = "configs/paper_simulation.yaml"
SHORT = ["--set", "trajectory.period_s=0.5", "--set", "trajectory.amplitude_deg=[10.0, 8.0]",
         "--set", "trajectory.feasibility=warn"]
BASE = [s for s in SHORT if s != "--set"]
SPACE = """
controller.network.lambda: {low: 0.001, high: 0.1, log: true}
controller.sensitivity.window_s: {low: 0.05, high: 2.0}
controller.network.gamma: {choices: [[0.07, 0.04], [0.14, 0.08]]}
trials.lead_in_periods: {low: 0, high: 2, int: true}
"""


def _tune(tmp_path, name, workers, seed=0):
    space = tmp_path / "space.yaml"
    space.write_text(SPACE)
    out = tmp_path / name
    assert main(["tune", CONFIG, "--space", str(space), "--trials", "4", "--learning-trials", "1", "--backend", "ray",
                 "--workers", str(workers), "--seed", str(seed), "--quiet", "--out", str(out), *SHORT]) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_ray_tune_points_are_single_runs_and_one_worker_is_deterministic(tmp_path):
    pytest.importorskip("ray.tune")
    out, doc = _tune(tmp_path, "a", workers=2)
    assert doc["backend"] == "ray" and doc["trials"] == len(doc["records"]) == 4
    for rec in doc["records"]:
        sets = point_sets(rec["values"])
        row = run_sweep([sets], [load_config(CONFIG, BASE + sets)], 1, jobs=1, batch=1)[0]
        assert rec["completed"] and rec["rms_position_error_deg"] == row["rms_position_error_deg"]
        assert rec["score"] == float(np.mean(row["rms_position_error_deg"]))
    best = doc["best"]
    assert best["score"] == min(r["score"] for r in doc["records"])
    cfg = load_config(out / "best.yaml")
    assert cfg["controller"]["network"]["lambda"] == best["values"]["controller.network.lambda"]
    assert cfg["trials"]["lead_in_periods"] == best["values"]["trials.lead_in_periods"]
    _o, one = _tune(tmp_path, "b", workers=1)
    _o, again = _tune(tmp_path, "c", workers=1)
    assert [r["values"] for r in one["records"]] == [r["values"] for r in again["records"]]
    assert one["records"] == again["records"]


def test_ray_backend_without_ray_tune_exits_2_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray.tune", None)      # import ray.tune -> ImportError
    space = tmp_path / "space.yaml"
    space.write_text(SPACE)
    assert main(["tune", CONFIG, "--space", str(space), "--backend", "ray", "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert "--backend: ray.tune is not installed (pip install 'servostack[ray]')" in err and err.count("\n") == 1


def test_address_needs_the_ray_backend(tmp_path, capsys):
    space = tmp_path / "space.yaml"
    space.write_text(SPACE)
    assert main(["tune", CONFIG, "--space", str(space), "--address", "auto", "--out", str(tmp_path / "t")]) == 2
    assert "--address: only with --backend ray" in capsys.readouterr().err
