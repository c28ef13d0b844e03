"""``servostack tune`` (the optional ``tune`` extra, Optuna): the best point's fragment reruns to
the reported metric, the search is deterministic for a seed, a bad space is exit 2 naming the key."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stack.cli import main
from stack.config import load_config
from stack.runner import build_runner

CONFIG = "configs/paper_simulation.yaml"
SHORT = ["--set", "trajectory.period_s=0.5", "--set", "trajectory.amplitude_deg=[10.0, 8.0]",
         "--set", "trajectory.feasibility=warn"]
SPACE = """
controller.network.lambda: {low: 0.001, high: 0.1, log: true}
controller.sensitivity.window_s: {low: 0.05, high: 2.0}
controller.network.gamma: {choices: [[0.07, 0.04], [0.14, 0.08]]}
"""


def _tune(tmp_path, name, seed=0):
    pytest.importorskip("optuna")
    space = tmp_path / "space.yaml"
    space.write_text(SPACE)
    out = tmp_path / name
    assert main(["tune", CONFIG, "--space", str(space), "--trials", "5", "--batch", "3", "--learning-trials", "1",
                 "--seed", str(seed), "--quiet", "--out", str(out), *SHORT]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_best_fragment_reruns_to_the_reported_metric_and_the_search_is_seeded(tmp_path):
    out, doc = _tune(tmp_path, "a")
    best = doc["best"]
    scores = [r["score"] for r in doc["records"]]
    assert doc["trials"] == 5 and best["score"] == min(scores) and best["trial"] == scores.index(min(scores))
    cfg = load_config(out / "best.yaml")
    assert cfg["controller"]["network"]["lambda"] == best["values"]["controller.network.lambda"]
    assert cfg["trajectory"]["period_s"] == 0.5
    runner = build_runner(cfg)
    runner.run(1)
    runner.io.close()
    last = runner.summary()["trials"][-1]["rms_position_error_deg"]
    assert last == best["rms_position_error_deg"] and float(np.mean(last)) == best["score"]
    _o, again = _tune(tmp_path, "b")
    assert again["records"] == doc["records"]
    _o, other = _tune(tmp_path, "c", seed=1)
    assert other["records"] != doc["records"]


@pytest.mark.parametrize("space, key", [
    ("controller.network.lamda: {low: 0.001, high: 0.1}", "--space controller.network.lamda"),
    ("controller.network.lambda: {low: 0.1, high: 0.01}", "--space controller.network.lambda"),
    ("controller.pid.kp: {choices: [[0.5, 0.1], [0.6]]}", "--space controller.pid.kp"),
    ("controller.network.lambda: 0.01", "--space controller.network.lambda"),
])
def test_bad_space_exits_2_naming_the_key(space, key, tmp_path, capsys):
    pytest.importorskip("optuna")
    path = tmp_path / "space.yaml"
    path.write_text(space)
    assert main(["tune", CONFIG, "--space", str(path), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("\n") == 1
