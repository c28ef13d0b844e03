"""Results written as a unit (stack.outdir): a failed start touches nothing, an existing folder is
replaced whole, links are never followed, files are 0644; summary.json makes a run reproducible;
``--weights`` refuses weights trained with another robot or controller."""
from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from stack.cli import main
from stack.config import config_hash, load_config
from tests.conftest import CONFIGS

PAPER = CONFIGS / "paper_simulation.yaml"
SHORT = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
         "--set", "trajectory.period_s=0.1", "--set", "trajectory.amplitude_deg=[2, 2]",
         "--set", "trajectory.feasibility=warn"]       # short saturating runs on purpose


def run(out: Path, *args: str, config: Path = PAPER) -> int:
    return main(["run", str(config), "--quiet", "--out", str(out), *SHORT, *args])


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_an_existing_folder_is_replaced_whole(tmp_path, capsys):
    out = tmp_path / "res"
    assert run(out, "--trials", "5") == 0
    assert {f"trial_{k}.csv" for k in range(6)} <= set(os.listdir(out))
    assert run(out, "--trials", "1") == 0
    # the stale trial_2..5.csv of the longer earlier run are gone: the folder is the new run, whole
    assert sorted(os.listdir(out)) == ["config.yaml", "summary.json", "trial_0.csv", "trial_1.csv", "weights.json"]
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".res.")]      # no partial left behind
    capsys.readouterr()


def test_results_files_are_0644_and_the_folder_0755(tmp_path, capsys):
    out = tmp_path / "res"
    old = os.umask(0o077)
    try:
        assert run(out, "--trials", "1") == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    for p in out.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p.name
    capsys.readouterr()


def test_a_planted_symlink_is_never_followed(tmp_path, capsys):
    out = tmp_path / "res"
    assert run(out, "--trials", "1") == 0
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / "trial_0.csv").unlink()
    (out / "trial_0.csv").symlink_to(victim)
    (out / "summary.json").unlink()
    (out / "summary.json").symlink_to(victim)
    assert run(out, "--trials", "1") == 0
    assert victim.read_text() == "precious"
    assert not (out / "trial_0.csv").is_symlink() and (out / "trial_0.csv").read_text().startswith("t_s,")
    capsys.readouterr()


def test_a_failed_start_touches_nothing(tmp_path, capsys):
    out = tmp_path / "res"
    assert run(out, "--trials", "1") == 0
    before = snapshot(out)
    listing = sorted(os.listdir(tmp_path))
    # exit 2 (bad input), exit 3 (bus unavailable: no such CAN interface), a fault before trial 0
    assert run(out, "--set", "controller.pid.kp=[1]") == 2
    assert run(out, "--driver", "can", "--set", "driver.options.interface=socketcan",
               "--set", "driver.options.channel=nosuchcan0", "--set", "driver.options.simulated_drive=false") == 3
    assert run(out, "--set", "safety.following_error.min_deg=[1e-9, 1e-9]", "--set",
               "safety.following_error.per_speed_s=0", "--set", "trials.lead_in_periods=1") == 1
    assert snapshot(out) == before and sorted(os.listdir(tmp_path)) == listing
    assert "left as they were" in capsys.readouterr().err


def test_a_failed_start_into_a_new_folder_writes_why(tmp_path, capsys):
    out = tmp_path / "res"
    assert run(out, "--set", "safety.following_error.min_deg=[1e-9, 1e-9]", "--set",
               "safety.following_error.per_speed_s=0", "--set", "trials.lead_in_periods=1") == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == [] and summary["faults"][0]["code"] == "following_error"
    assert sorted(os.listdir(out)) == ["config.yaml", "summary.json"]
    capsys.readouterr()


def test_a_can_log_written_inside_the_folder_is_carried(tmp_path, capsys):
    pytest.importorskip("can")
    out = tmp_path / "res"
    assert run(out, "--trials", "0") == 0
    assert run(out, "--trials", "0", "--driver", "can", "--set", "driver.options.channel=test-carry",
               "--can-log", str(out / "bus.log")) == 0
    assert (out / "bus.log").stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["carried_files"] == ["bus.log"]
    capsys.readouterr()


def test_a_faulted_run_keeps_the_last_good_weights(tmp_path, capsys):
    out = tmp_path / "res"
    assert run(out, "--trials", "1") == 0
    weights = (out / "weights.json").read_bytes()
    assert run(out, "--trials", "1", "--set", "safety.following_error.min_deg=[0.01, 0.01]",
               "--set", "safety.following_error.per_speed_s=0") == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["faults"] and summary["weights_from_previous_run"] is True
    assert (out / "weights.json").read_bytes() == weights
    capsys.readouterr()


def test_summary_carries_what_reproduces_the_run(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run(a, "--trials", "1") == 0
    assert run(b, "--trials", "1", "--set", "controller.pid.kp=[0.7, 0.1]") == 0
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    from stack import __version__
    for s in (sa, sb):
        assert s["servostack_version"] == __version__ and s["driver"] == "sim"
        assert s["driver_options"] == s["resolved_config"]["driver"]["options"] and "substeps" in s["driver_options"]
        assert s["invocation"]["trials"] == 1
    # two runs differing by an override can be told apart, by the override and by the config
    assert sb["overrides"][-1] == "controller.pid.kp=[0.7, 0.1]" and "controller.pid.kp=[0.7, 0.1]" not in sa["overrides"]
    assert sb["resolved_config"]["controller"]["pid"]["kp"] == [0.7, 0.1] != sa["resolved_config"]["controller"]["pid"]["kp"]
    # the resolved config written beside it reproduces the run's config exactly
    again = load_config(b / "config.yaml")
    assert config_hash(again) == sb["config_hash"]
    assert {k: v for k, v in again.items() if k != "_source"} == sb["resolved_config"]
    capsys.readouterr()


@pytest.fixture(scope="module")
def experiment_weights(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("exp") / "res"
    assert run(out, "--trials", "1", config=CONFIGS / "paper_experiment.yaml") == 0
    return out / "weights.json"


def test_weights_from_another_robot_or_controller_are_refused(tmp_path, capsys, experiment_weights):
    capsys.readouterr()
    status = run(tmp_path / "res", "--weights", str(experiment_weights))
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "--weights" in err and "robot.deadband" in err and "--accept-weights-mismatch" in err
    assert not (tmp_path / "res").exists()
    # deliberately accepted: it runs, and summary.json says what was accepted
    assert run(tmp_path / "res", "--weights", str(experiment_weights), "--accept-weights-mismatch") == 0
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert "robot.deadband" in summary["weights_mismatch_accepted"]


def test_weights_from_the_same_robot_and_controller_load(tmp_path, capsys):
    first = tmp_path / "first"
    assert run(first, "--trials", "1") == 0
    # another trajectory and trial count: the network's robot and controller are the same
    assert run(tmp_path / "second", "--trials", "1", "--weights", str(first / "weights.json"),
               "--set", "trajectory.amplitude_deg=[3, 2]") == 0
    doc = json.loads((tmp_path / "second" / "weights.json").read_text())
    assert doc["trials_learned"] == 2 and doc["robot"]["name"] == "adeptone_xl" and "pid" in doc["controller"]
    capsys.readouterr()


def test_only_the_figures_trials_keep_their_records_in_memory():
    """Memory stays flat with the number of trials: after a run only trials 0, 1 and the last hold
    their recorded time series (the figures' trials); the others went to the CSV sink and were
    dropped (tools/bench_memory.py measures the RSS; this is the cheap check of the same rule)."""
    from stack.runner import build_runner

    cfg = load_config(PAPER, [s for s in SHORT if s != "--set"])
    runner = build_runner(cfg)
    written = []
    runner.sink = lambda rec: written.append(rec.summary["trial"])
    try:
        runner.run(8)
    finally:
        runner.io.close()
    assert written == list(range(9))
    assert [t.summary["trial"] for t in runner.figure_trials()] == [0, 1, 8]
    assert all(t.record is None for t in runner.trials[2:8])
    assert runner.trials[8].record.shape[0] == runner.trials[8].summary["ticks"]
