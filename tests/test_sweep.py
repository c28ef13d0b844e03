"""``servostack sweep``: the grid, its validation (exit 2 naming the key), the table, and the same
rows whether a point runs on the batch engine or in a process of its own."""
from __future__ import annotations

import csv
import json

import pytest

from stack.cli import main
from stack.config import load_config
from stack.errors import ConfigError
from stack.runner import build_runner
from stack.sweep import grid_points, parse_grid, split_values

CONFIG = "configs/paper_simulation.yaml"
SHORT = ["--set", "trajectory.period_s=0.5", "--set", "trajectory.amplitude_deg=[10.0, 8.0]",
         "--set", "trajectory.feasibility=warn"]


def test_values_split_on_top_level_commas_only():
    assert split_values("0.1,0.2") == ["0.1", "0.2"]
    assert split_values("[0.5,0.1],[0.6, 0.1]") == ["[0.5,0.1]", "[0.6, 0.1]"]
    assert split_values("'a,b',c") == ["'a,b'", "c"]


def test_grid_is_the_cartesian_product_last_key_fastest_and_random_is_a_seeded_subset():
    grid = parse_grid(["a.b=1,2", "c.d=x,y,z"])
    points = grid_points(grid)
    assert len(points) == 6
    assert points[0] == ["a.b=1", "c.d=x"] and points[1] == ["a.b=1", "c.d=y"] and points[3] == ["a.b=2", "c.d=x"]
    some = grid_points(grid, 4, seed=3)
    assert len(some) == 4 and len({tuple(p) for p in some}) == 4 and all(p in points for p in some)
    assert some == grid_points(grid, 4, seed=3) and some != grid_points(grid, 4, seed=4)
    with pytest.raises(ConfigError, match="--random"):
        grid_points(grid, 7)


@pytest.mark.parametrize("grid, key", [
    ("controller.network.lamda=0.01,0.02", "--grid controller.network.lamda"),     # unknown key
    ("controller.network.lambda=0.01,abc", "--grid controller.network.lambda"),    # not a number
    ("controller.pid.kp=[0.5,0.1],[0.6]", "--grid controller.pid.kp"),            # wrong length
    ("controller.network.lambda=", "--grid controller.network.lambda"),            # no values
    ("controller.network.lambda", "--grid"),                                       # no '='
])
def test_bad_grid_exits_2_naming_the_key(grid, key, capsys, tmp_path):
    assert main(["sweep", CONFIG, "--grid", grid, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and "Traceback" not in err
    assert not (tmp_path / "s").exists()


def test_a_value_that_is_not_yaml_names_its_key_once(capsys, tmp_path):
    assert main(["sweep", CONFIG, "--grid", "controller.pid.kp=[0.5,0.1", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("servostack: error: --grid controller.pid.kp: expected") and err.count("pid.kp") == 1


def test_a_key_given_twice_is_refused(capsys, tmp_path):
    args = ["sweep", CONFIG, "--grid", "trials.count=1,2", "--grid", "trials.count=3", "--out", str(tmp_path / "s")]
    assert main(args) == 2
    assert "--grid trials.count: given twice" in capsys.readouterr().err


def test_a_grid_too_large_to_draw_from_is_refused(capsys, tmp_path):
    """10^20 points (more than numpy's sampler takes): one line naming --grid, exit 2."""
    keys = ["controller.network.lambda", "controller.network.seed", "controller.sensitivity.window_s", "trials.count",
            "driver.options.seed", "driver.options.noise_counts", "controller.velocity.cutoff_hz",
            "trajectory.period_s", "safety.weight_norm_max", "safety.position_margin_deg"]
    grid = [a for k in keys for a in ("--grid", f"{k}=" + ",".join(str(v) for v in range(1, 101)))]
    assert main(["sweep", CONFIG, *grid, "--random", "1", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--grid" in err and "Traceback" not in err and "internal" not in err


def _sweep(tmp_path, name, *extra):
    out = tmp_path / name
    args = ["sweep", CONFIG, "--grid", "controller.network.lambda=0.005,0.02",
            "--grid", "controller.pid.kp=[0.5,0.1],[0.6,0.12]", "--trials", "1", "--out", str(out), *SHORT, *extra]
    assert main(args) == 0
    doc = json.loads((out / "summary.json").read_text())
    with open(out / "sweep.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    return out, doc, table


def test_sweep_table_rows_are_single_runs_and_the_same_on_either_engine(tmp_path, capsys):
    out, doc, table = _sweep(tmp_path, "batch", "--engine", "batch")
    assert doc["points"] == 4 and doc["on_batch_engine"] == 4 and len(table) == 4
    assert (out / "sweep.png").stat().st_size > 0
    err = capsys.readouterr().err
    assert "[4/4] points done" in err
    row = doc["rows"][3]
    assert row["controller.network.lambda"] == 0.02 and row["controller.pid.kp"] == [0.6, 0.12]
    assert table[3]["controller.pid.kp"] == "[0.6, 0.12]" and float(table[3]["controller.network.lambda"]) == 0.02
    # the row is what `servostack run` with the same overrides gives
    cfg = load_config(CONFIG, SHORT[1::2] + ["controller.network.lambda=0.02", "controller.pid.kp=[0.6,0.12]"])
    runner = build_runner(cfg)
    runner.run(1)
    runner.io.close()
    last = runner.summary()["trials"][-1]
    assert row["rms_position_error_deg"] == last["rms_position_error_deg"]
    assert float(table[3]["rms_position_error_deg_j2"]) == last["rms_position_error_deg"][1]
    assert row["pd_rms_position_error_deg"] == runner.summary()["trials"][0]["rms_position_error_deg"]
    # one process per point (2 workers): the same rows
    _o, doc2, table2 = _sweep(tmp_path, "process", "--engine", "process", "--jobs", "2")
    assert doc2["on_batch_engine"] == 0
    assert doc2["rows"] == doc["rows"] and table2 == table


def test_points_the_batch_engine_does_not_cover_run_in_processes_in_the_same_sweep(tmp_path):
    out = tmp_path / "mixed"
    args = ["sweep", CONFIG, "--grid", "controller.velocity.kind=lowpass,kalman", "--trials", "1",
            "--out", str(out), "--jobs", "1", "--quiet", *SHORT]
    assert main(args) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["on_batch_engine"] == 1 and [r["completed"] for r in doc["rows"]] == [True, True]
    assert doc["rows"][0]["rms_position_error_deg"] != doc["rows"][1]["rms_position_error_deg"]


def test_each_point_runs_its_own_trial_count_on_the_batch_engine(tmp_path):
    """``trials.count`` as a grid key: the points of one batch run their own number of trials."""
    out = tmp_path / "counts"
    assert main(["sweep", CONFIG, "--grid", "trials.count=1,3", "--out", str(out), "--quiet", *SHORT]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["on_batch_engine"] == 2 and [r["trials_run"] for r in doc["rows"]] == [2, 4]


def test_a_point_whose_learning_amplifies_rounding_is_still_its_single_run(tmp_path):
    """A lightly damped point of the 1,000-point sweep (large γ and λ, the longest window): its
    learning amplifies any difference in the last bit to O(1) within one trial (measured: 0.95018 /
    2.66722 against 0.95003 / 2.66021 when the lanes had exp, tanh, sin and cos of their own).  With
    one implementation of them (stack.vecmath) the batch engine's row is the process engine's."""
    sets = ["--set", "controller.network.gamma=[0.21,0.12]", "--set", "controller.sensitivity.window_s=2.0"]
    docs = []
    for engine in ("batch", "process"):
        out = tmp_path / engine
        assert main(["sweep", CONFIG, *sets, "--grid", "controller.network.lambda=0.08", "--trials", "1",
                     "--engine", engine, "--jobs", "1", "--out", str(out), "--quiet"]) == 0
        docs.append(json.loads((out / "summary.json").read_text())["rows"])
    assert docs[0][0]["rms_position_error_deg"] == docs[1][0]["rms_position_error_deg"]
    assert docs[0] == docs[1]


@pytest.mark.parametrize("engine", ["batch", "process"])
def test_an_infeasible_point_is_named_with_exit_2(engine, capsys, tmp_path):
    args = ["sweep", CONFIG, "--grid", "trajectory.amplitude_deg=[10,8],[80,60]", "--trials", "1", "--engine", engine,
            "--jobs", "1", "--out", str(tmp_path / "s"), "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "point 1 (trajectory.amplitude_deg=[80,60])" in err and "infeasible" in err
    assert not (tmp_path / "s").exists()
