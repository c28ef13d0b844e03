"""Day-to-day command line: help when bare, --version, configs by name, drivers, --json, logging,
progress (k/N, ETA) and the real-time figures at the end of a --realtime run."""
from __future__ import annotations

import io
import json
import logging

import pytest

from stack import catalog
from stack.cli import main
from stack.config import load_config
from stack.progress import TrialProgress

FAST = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
        "--set", "trajectory.period_s=0.5", "--set", "trajectory.amplitude_deg=[5, 4]",
        "--run-infeasible"]          # short saturating runs on purpose


def test_bare_servostack_prints_help_and_exits_0(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: servostack") and "configs" in out and "plot" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip().startswith("servostack 0.")


def test_shipped_configs_are_listed_and_usable_by_name(capsys, tmp_path):
    assert main(["configs", "--json"]) == 0
    names = {c["name"] for c in json.loads(capsys.readouterr().out)}
    assert {"paper_simulation", "paper_experiment", "adeptone_xl", "virtual"} <= names
    assert load_config("paper_simulation")["name"] == "paper_simulation"
    assert load_config("paper_experiment.yaml")["name"] == "paper_experiment"
    # a user's config may extend a shipped one by name, from anywhere
    mine = tmp_path / "mine.yaml"
    mine.write_text("extends: paper_simulation\nname: mine\ntrials: {count: 1}\n")
    cfg = load_config(mine)
    assert cfg["name"] == "mine" and cfg["controller"]["pid"]["kp"] == [0.6, 0.1]


def test_a_path_wins_over_a_name_and_an_unknown_name_lists_the_shipped(tmp_path, monkeypatch, capsys):
    (tmp_path / "paper_simulation").write_text("extends: paper_simulation.yaml\nname: local_copy\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Exception):          # the local file extends a file that is not beside it...
        load_config(tmp_path / "nothing.yaml")
    assert load_config("paper_simulation")["name"] == "local_copy"   # the existing path, not the name
    assert main(["check", "no_such_config"]) == 2
    err = capsys.readouterr().err
    assert "no_such_config" in err and "paper_simulation" in err and "Traceback" not in err


def test_drivers_lists_options_with_defaults(capsys):
    assert main(["drivers", "--json"]) == 0
    docs = {d["name"]: d for d in json.loads(capsys.readouterr().out)}
    sim = {o["key"]: o for o in docs["sim"]["options"]}
    assert sim["substeps"]["default"] == 4 and "integer" in sim["substeps"]["kind"]
    can = {o["key"]: o for o in docs["can"]["options"]}
    assert can["node_ids"]["default"] == [1, 2] and can["interface"]["default"] == "virtual"
    assert main(["drivers"]) == 0
    assert "initial_deg = [0.0, 0.0]" in capsys.readouterr().out


def test_run_json_is_the_summary_on_stdout(capsys, tmp_path):
    assert main(["run", "paper_simulation", "--trials", "1", "--out", str(tmp_path), "--json", *FAST]) == 0
    cap = capsys.readouterr()
    summary = json.loads(cap.out)                  # stdout is JSON only
    assert [t["trial"] for t in summary["trials"]] == [0, 1]
    assert summary == json.loads((tmp_path / "summary.json").read_text()) | {"run_wall_s": summary["run_wall_s"]}
    assert "rms err" in cap.err                    # the human table went to stderr


def test_check_json_flag_after_or_before_the_command(capsys):
    assert main(["--json", "check", "paper_simulation"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "paper_simulation"
    assert main(["check", "paper_simulation", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "paper_simulation"


def test_logging_levels(capsys, tmp_path):
    assert main(["run", "paper_simulation", "--trials", "0", "--out", str(tmp_path), "--quiet", "-v", *FAST]) == 0
    err = capsys.readouterr().err
    assert "INFO stack.runner: trial 0 done" in err and "DEBUG" not in err
    assert main(["check", "paper_simulation", "-vv"]) == 0
    assert "DEBUG stack.config: config file" in capsys.readouterr().err
    assert main(["check", "paper_simulation"]) == 0
    assert "INFO" not in capsys.readouterr().err
    assert main(["check", "paper_simulation", "--log-level", "loud"]) == 2
    for root in ("stack", "drivers", "servostack"):          # leave logging as we found it
        logging.getLogger(root).handlers.clear()
        logging.getLogger(root).propagate = True


def test_progress_lines_have_k_of_n_and_eta_when_not_a_tty(capsys, tmp_path):
    assert main(["run", "paper_simulation", "--trials", "2", "--out", str(tmp_path), *FAST]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("trial ")]
    assert [ln.rsplit("[", 1)[1].split(",")[0].rstrip("]") for ln in lines] == ["1/3", "2/3", "3/3"]
    assert "ETA" in lines[0] and "ETA" not in lines[-1] and "rms error" in lines[0]
    assert "\r" not in err                                   # no bar drawing in a pipe


def test_progress_bar_on_a_terminal():
    pytest.importorskip("tqdm")

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Tty()
    p = TrialProgress(stream)
    summary = {"trial": 0, "learning": False, "rms_position_error_deg": [1.5, 0.25],
               "nn_effort_share": [0.0, 0.0], "faults": []}
    p.on_trial(1, 3, summary)
    p.on_trial(2, 3, {**summary, "trial": 1, "learning": True})
    p.close()
    text = stream.getvalue()
    assert "2/3" in text and "last rms 1.5000, 0.2500 deg" in text and "\r" in text


def test_realtime_run_prints_lateness_and_overruns(capsys, tmp_path):
    assert main(["run", "paper_simulation", "--trials", "1", "--out", str(tmp_path), "--realtime", "--quiet",
                 *FAST[:4], "--set", "trajectory.period_s=0.2", "--set", "trajectory.amplitude_deg=[1, 1]",
                 "--run-infeasible"]) == 0
    out = capsys.readouterr().out
    assert "real time: trial" in out and "whole run: p99" in out and "overruns in" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert f"{summary['realtime_run']['overruns']} overruns in {summary['realtime_run']['ticks']} ticks" in out


def test_catalog_finds_the_configs_as_package_data():
    d = catalog.config_dir()
    assert (d / "paper_simulation.yaml").is_file()
    assert catalog.lookup("virtual") == d / "virtual.yaml" and catalog.lookup("x/virtual") is None
