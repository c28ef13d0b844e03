"""Bad input found by hostile testing of the command line: each ends in one line naming the key or
argument and exit 2 - before anything runs, and ``check`` refuses what ``run`` refuses."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from stack import cli
from tests.conftest import CONFIGS

PAPER = str(CONFIGS / "paper_simulation.yaml")
CSV = ["--set", "trajectory.kind=csv", "--set"]


def _refused(capsys, argv: list[str], *needles: str) -> str:
    assert cli.main(argv) == 2, argv
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and "internal error" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _csv(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("name, data, says", [
    ("latin1.csv", "t_s,theta_d_deg_1,theta_d_deg_2\n0,caf\xe9,0\n".encode("latin-1"), "not UTF-8 text"),
    ("blank.csv", b"t_s,theta_d_deg_1,theta_d_deg_2\n\n\n\n\n\n", "expected a header and at least 4 rows"),
    ("bigfield.csv", b"t_s,theta_d_deg_1,theta_d_deg_2\n" + b"1" * 200_000 + b",0,0\n", "field larger"),
    # 2000 rows 1000 s apart: the file sets a 2e6 s period, far over the memory cap (was an OOM kill)
    ("bigstep.csv", b"t_s,theta_d_deg_1,theta_d_deg_2\n" + b"".join(b"%d,0,0\n" % (1000 * k) for k in range(2000)),
     "over the"),
])
@pytest.mark.parametrize("command", ["check", "run"])
def test_a_damaged_or_huge_trajectory_csv_is_refused_by_check_and_run(tmp_path, capsys, name, data, says,
                                                                        command) -> None:
    path = _csv(tmp_path, name, data)
    extra = ["--out", str(tmp_path / "out"), "--trials", "0"] if command == "run" else []
    _refused(capsys, [command, PAPER, *CSV, f"trajectory.csv.path={path}", *extra], "trajectory.csv.path", says)


def test_a_fifo_as_trajectory_csv_is_refused_without_blocking(tmp_path, capsys) -> None:
    fifo = tmp_path / "traj.csv"
    os.mkfifo(fifo)                          # nobody writes: an open() for reading would block for good
    _refused(capsys, ["check", PAPER, *CSV, f"trajectory.csv.path={fifo}"], "trajectory.csv.path", "FIFO")


def test_check_refuses_what_run_refuses_in_the_trajectory(capsys) -> None:
    _refused(capsys, ["check", PAPER, *CSV, "trajectory.csv.path=/nonexistent.csv"], "file not found")
    _refused(capsys, ["check", PAPER, *CSV, "trajectory.csv.path=\"\""], "expected a file name")
    _refused(capsys, ["check", PAPER, "--set", "trajectory.kind=multi_sine",
                      "--set", "trajectory.multi_sine.harmonics=[1, 2]"], "same length")
    _refused(capsys, ["check", PAPER, "--set", "trajectory.kind=multi_sine",
                      "--set", "trajectory.multi_sine.weights=[0, 0, 0, 0]"],
             "trajectory.multi_sine.weights", "no motion")


@pytest.mark.parametrize("argv, arg", [
    (["identify", "friction", PAPER, "--speeds", "0"], "--speeds"),
    (["identify", "friction", PAPER, "--speeds", "nan"], "--speeds"),
    (["identify", "friction", PAPER, "--speeds", "1e9"], "--speeds"),
    (["identify", "friction", PAPER, "--distance", "nan"], "--distance"),
    (["identify", "friction", PAPER, "--distance", "1e9"], "--distance"),
    (["identify", "deadzone", PAPER, "--ramp", "inf"], "--ramp"),
    (["identify", "friction", PAPER, "--out", "/"], "--out"),
    (["identify", "friction", PAPER, "--out", "{tmp}/no-such-folder/x.json"], "--out"),
    (["sweep", PAPER, "--grid", "controller.network.lambda=0.01,0.02", "--random", "1", "--seed", "-5"], "--seed"),
    (["run", PAPER, "--out", "/tmp/" + "b" * 240], "--out"),
])
def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys, argv: list[str], arg: str) -> None:
    _refused(capsys, [a.replace("{tmp}", str(tmp_path)) for a in argv], arg)


def _state_file(path: Path, **fields: object) -> Path:
    import hashlib
    state = fields.pop("state", {"table": [[0.0, 0.0]]})
    doc = {"format": "servostack-controller-state", "version": 1, "kind": "ilc", "config_hash": "x",
           "trials_learned": 1, "state": state,
           "checksum": hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest(), **fields}
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("fields, says", [
    ({"trials_learned": "x"}, "trials_learned"),
    ({"trials_learned": -5}, "trials_learned"),
    ({"state": {"table": [[True, False]]}}, "not a matrix of numbers"),
    ({"state": {"table": [["1.0", "2.0"]]}}, "not a matrix of numbers"),
])
def test_a_controller_state_file_with_bad_fields_is_refused(tmp_path, fields: dict, says: str) -> None:
    from stack.controllers.base import STATE_FORMAT
    from stack.errors import WeightsError
    from stack.config import load_config
    from stack.controllers import make_controller
    assert STATE_FORMAT == "servostack-controller-state"
    cfg = load_config(PAPER, ["controller.kind=ilc"])
    ctl = make_controller(cfg, 2, cfg["robot"]["period_s"])
    with pytest.raises(WeightsError, match=says):
        ctl.load(_state_file(tmp_path / "state.json", **fields))


def test_a_damaged_trial_file_or_an_out_that_is_a_file_is_refused_by_plot(tmp_path, capsys) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "r"
    assert cli.main(["run", PAPER, "--trials", "0", "--quiet", "--out", str(out), "--set", "output.figures=false",
                     "--set", "trials.lead_in_periods=0"]) == 0
    trial = out / "trial_0.csv"
    trial.write_bytes(trial.read_bytes()[:5000])            # cut mid-row
    _refused(capsys, ["plot", str(out), "--out", str(tmp_path / "p")], "RESULTS", "damaged trial file")
    (tmp_path / "afile").write_text("")
    _refused(capsys, ["plot", str(out), "--out", str(tmp_path / "afile")], "--out", "not a directory")
