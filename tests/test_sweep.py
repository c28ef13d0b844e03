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


def test_a_key_given_twice_is_refused(capsys, tmp_path):
    args = ["sweep", CONFIG, "--grid", "trials.count=1,2", "--grid", "trials.count=3", "--out", str(tmp_path / "s")]
    assert main(args) == 2
    assert "--grid trials.count: given twice" in capsys.readouterr().err


def _sweep(tmp_path, name, *extra):
    out = tmp_path / name
    args = ["sweep", CONFIG, "--grid", "controller.network.lambda=0.005,0.02",
            "--grid", "controller.pid.kp=[0.5,0.1],[0.6,0.12]", "--trials", "1", "--out", str(out), *SHORT, *extra]
    assert main(args) == 0
    doc = json.loads((out / "summary.json").read_text())
    with open(out / "sweep.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    return out, doc, table


def _number(value: object) -> object:
    try:
        return float(value)         # a CSV cell or a JSON number
    except (TypeError, ValueError):
        return value


def _same_rows(a: object, b: object) -> None:
    """The same table to 1e-12 (the batch engine's lanes kernel rounds exp, tanh, sin, cos unlike
    libm; stack.batch.lanes): the same keys, texts and flags, numbers within 1e-12."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            _same_rows(a[key], b[key])
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b)
        for x, y in zip(a, b):
            _same_rows(x, y)
    elif isinstance(_number(a), float) and not isinstance(a, bool):
        assert _number(a) == pytest.approx(_number(b), rel=1e-12, abs=1e-12), (a, b)
    else:
        assert a == b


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
    _same_rows(row["rms_position_error_deg"], last["rms_position_error_deg"])
    _same_rows(float(table[3]["rms_position_error_deg_j2"]), last["rms_position_error_deg"][1])
    _same_rows(row["pd_rms_position_error_deg"], runner.summary()["trials"][0]["rms_position_error_deg"])
    # one process per point (2 workers): the same rows
    _o, doc2, table2 = _sweep(tmp_path, "process", "--engine", "process", "--jobs", "2")
    assert doc2["on_batch_engine"] == 0
    _same_rows(doc2["rows"], doc["rows"])
    _same_rows(table2, table)


def test_points_the_batch_engine_does_not_cover_run_in_processes_in_the_same_sweep(tmp_path):
    out = tmp_path / "mixed"
    args = ["sweep", CONFIG, "--grid", "controller.velocity.kind=lowpass,kalman", "--trials", "1",
            "--out", str(out), "--jobs", "1", "--quiet", *SHORT]
    assert main(args) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["on_batch_engine"] == 1 and [r["completed"] for r in doc["rows"]] == [True, True]
    assert doc["rows"][0]["rms_position_error_deg"] != doc["rows"][1]["rms_position_error_deg"]
