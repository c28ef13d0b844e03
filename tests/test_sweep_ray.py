"""``servostack sweep --backend ray`` (the optional ``ray`` extra): the same table as the local
sweep, with 2 workers on a local Ray instance.  Slow (Ray starts its processes: about a minute on
a loaded 2-core machine), so deselected by default: ``pytest -m slow tests/test_sweep_ray.py``."""
from __future__ import annotations

import json

import pytest

from stack.cli import main

CONFIG = "configs/paper_simulation.yaml"
ARGS = ["--grid", "controller.network.lambda=0.005,0.02", "--grid", "controller.pid.kp=[0.5,0.1],[0.6,0.12]",
        "--grid", "controller.velocity.kind=lowpass,kalman", "--trials", "1", "--quiet",
        "--set", "trajectory.period_s=0.5", "--set", "trajectory.amplitude_deg=[10.0, 8.0]",
        "--set", "trajectory.feasibility=warn"]


@pytest.mark.slow
def test_ray_sweep_with_2_workers_equals_the_local_sweep(tmp_path):
    pytest.importorskip("ray")
    assert main(["sweep", CONFIG, *ARGS, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    assert main(["sweep", CONFIG, *ARGS, "--backend", "ray", "--jobs", "2", "--out", str(tmp_path / "ray")]) == 0
    local = json.loads((tmp_path / "local" / "summary.json").read_text())
    ray = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert ray["backend"] == "ray" and ray["points"] == local["points"] == 8
    assert ray["rows"] == local["rows"]
    assert (tmp_path / "ray" / "sweep.csv").read_bytes() == (tmp_path / "local" / "sweep.csv").read_bytes()


def test_address_without_ray_backend_is_refused(tmp_path, capsys):
    assert main(["sweep", CONFIG, *ARGS, "--address", "auto", "--out", str(tmp_path / "s")]) == 2
    assert "--address: only with --backend ray" in capsys.readouterr().err


@pytest.mark.slow
def test_a_bad_point_in_a_ray_task_is_one_line_exit_2(tmp_path, capsys):
    """A ConfigError raised inside a Ray task (an infeasible point) reaches the user as itself:
    one line naming the point, exit 2, not the worker's traceback."""
    pytest.importorskip("ray")
    args = ["sweep", CONFIG, "--grid", "trajectory.amplitude_deg=[10,8],[80,60]", "--trials", "1", "--quiet",
            "--backend", "ray", "--jobs", "1", "--out", str(tmp_path / "s")]
    assert main(args) == 2
    err = capsys.readouterr().err
    ours = [e for e in err.splitlines() if e.startswith("servostack")]
    assert len(ours) == 1 and ours[0].startswith("servostack: error: point 1 (trajectory.amplitude_deg=[80,60])")
    assert "Traceback" not in err and "ray::" not in err
    assert not (tmp_path / "s").exists()
