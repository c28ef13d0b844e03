"""Trajectories beyond the paper's (multi-sine, point-to-point, CSV) and the feasibility check."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stack import cli
from stack.config import load_config
from stack.errors import ConfigError
from stack.trajectory import Trajectory

from conftest import CONFIGS

PAPER = CONFIGS / "paper_simulation.yaml"


def _derivatives_consistent(traj: Trajectory, dt: float = 1e-4) -> None:
    t = np.arange(int(traj.period_s / dt)) * dt
    pos, vel, acc = traj.sample(t)
    np.testing.assert_allclose(np.gradient(pos, dt, axis=0)[2:-2], vel[2:-2], atol=2e-3 * np.abs(vel).max())
    np.testing.assert_allclose(np.gradient(vel, dt, axis=0)[2:-2], acc[2:-2], atol=2e-2 * np.abs(acc).max())


def test_multi_sine_peaks_at_the_amplitude_and_is_periodic() -> None:
    cfg = load_config(PAPER, ["trajectory.kind=multi_sine", "trajectory.period_s=4"])
    traj = Trajectory.from_config(cfg)
    t = np.arange(40000) * 1e-4
    pos, _, _ = traj.sample(t)
    np.testing.assert_allclose(np.degrees(np.abs(pos).max(axis=0)), [45.0, 30.0], rtol=1e-3)
    np.testing.assert_allclose(traj.sample(t[:10] + 4.0)[0], pos[:10], atol=1e-12)
    _derivatives_consistent(traj)


def test_point_to_point_moves_rest_to_rest() -> None:
    cfg = load_config(PAPER, ["trajectory.kind=point_to_point", "trajectory.point_to_point.move_s=0.8"])
    traj = Trajectory.from_config(cfg)
    pos, vel, acc = traj.sample(np.array([0.0, 0.8, 0.9, 1.0, 1.8, 1.95]))
    np.testing.assert_allclose(np.degrees(pos[[1, 2, 3]]), [[45, 30]] * 3, atol=1e-9)   # arrived, dwells
    np.testing.assert_allclose(pos[[0, 4, 5]], 0.0, atol=1e-12)                          # and back
    assert np.all(vel[[0, 1, 2, 4, 5]] == 0.0) and np.all(acc[[2, 5]] == 0.0)
    _derivatives_consistent(traj)


def test_move_longer_than_half_a_period_is_refused() -> None:
    with pytest.raises(ConfigError, match="move_s"):       # at load: check and run refuse it alike
        load_config(PAPER, ["trajectory.kind=point_to_point", "trajectory.point_to_point.move_s=1.5"])


def _write_sine_csv(path, with_velocity: bool = False) -> None:
    t = np.arange(2000) * 0.001
    cols = [t, 45 * np.sin(math.pi * t), 30 * np.sin(math.pi * t)]
    header = "t_s,theta_d_deg_1,theta_d_deg_2"
    if with_velocity:
        cols += [45 * math.pi * np.cos(math.pi * t), 30 * math.pi * np.cos(math.pi * t)]
        header += ",theta_dot_d_deg_s_1,theta_dot_d_deg_s_2"
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="")


def test_csv_trajectory_derives_velocity_and_acceleration(tmp_path) -> None:
    path = tmp_path / "traj.csv"
    _write_sine_csv(path)
    cfg = load_config(PAPER, ["trajectory.kind=csv", f"trajectory.csv.path={path}"])
    traj = Trajectory.from_config(cfg)
    assert traj.period_s == pytest.approx(2.0)
    t = np.arange(0, 4.0, 0.0007)
    pos, vel, acc = traj.sample(t)
    w, a = math.pi, np.radians([45.0, 30.0])
    np.testing.assert_allclose(pos, a * np.sin(w * t)[:, None], atol=1e-5)
    np.testing.assert_allclose(vel, a * w * np.cos(w * t)[:, None], atol=2e-3 * a.max() * w)
    np.testing.assert_allclose(acc, -a * w * w * np.sin(w * t)[:, None], atol=2e-2 * a.max() * w * w)


def test_csv_trajectory_uses_given_velocity_and_names_missing_columns(tmp_path) -> None:
    path = tmp_path / "traj.csv"
    _write_sine_csv(path, with_velocity=True)
    traj = Trajectory.from_config(load_config(PAPER, ["trajectory.kind=csv", f"trajectory.csv.path={path}"]))
    np.testing.assert_allclose(traj.sample(np.array([0.0]))[1][0], np.radians([45.0, 30.0]) * math.pi)
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,theta_d_deg_1\n0,0\n0.001,0\n0.002,0\n0.003,0\n")
    with pytest.raises(ConfigError, match="theta_d_deg_2"):
        Trajectory.from_config(load_config(PAPER, ["trajectory.kind=csv", f"trajectory.csv.path={bad}"]))


def test_infeasible_trajectory_exits_2_naming_joint_peak_and_limit(tmp_path, capsys) -> None:
    args = ["run", str(PAPER), "--trials", "0", "--quiet", "--out", str(tmp_path), "--set", "trajectory.period_s=1.0",
            "--set", "output.figures=false"]
    assert cli.main(args) == 2                      # the default refuses (issue 11)
    err = capsys.readouterr().err
    assert "joint 1 needs 25.74 V" in err and "limit is 10.00 V" in err and "--run-infeasible" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "summary.json").exists()
    assert cli.main([*args, "--run-infeasible"]) == 1          # run anyway: it runs and trips
    import json
    assert json.loads((tmp_path / "summary.json").read_text())["trajectory_feasible"] is False
    assert cli.main([*args, "--set", "trajectory.feasibility=warn"]) == 1    # the same as a setting


def test_the_paper_trajectory_is_feasible(paper_cfg) -> None:
    from stack.feasibility import peak_voltage
    from stack.robot import robot_model_from_config
    cfg = paper_cfg()
    peak = peak_voltage(robot_model_from_config(cfg["robot"]), Trajectory.from_config(cfg), 0.001)
    assert np.all(peak < 10.0) and peak[0] == pytest.approx(6.83, abs=0.01)
