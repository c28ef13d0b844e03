"""The paper's Section 6.2 result, measured: learning takes over from the PD controller.

Criteria (issue 2): trial 4's RMS position error at most 20 % of trial 0's (PD only) for each joint;
RMS error non-increasing over trials 1-4 (2 % tolerance); the network's share of the voltage in
trial 4 above 0.5 for joint 1.  And the same with the learning law's model 30 % wrong.
"""
from __future__ import annotations

import numpy as np
import pytest

from stack.runner import run_experiment


def _check_paper_result(summary: dict) -> None:
    trials = summary["trials"]
    assert [t["trial"] for t in trials] == list(range(len(trials)))
    assert trials[0]["learning"] is False and all(t["learning"] for t in trials[1:])
    assert not summary["faults"]
    rms = [t["rms_position_error_deg"] for t in trials]
    for j in range(2):
        assert rms[4][j] <= 0.20 * rms[0][j], f"joint {j + 1}: trial 4 {rms[4][j]:.3f} vs PD {rms[0][j]:.3f}"
        for k in range(1, 4):
            assert rms[k + 1][j] <= 1.02 * rms[k][j], f"joint {j + 1}: trial {k + 1} worse than {k}: {rms}"
    assert trials[4]["nn_effort_share"][0] > 0.5
    assert trials[0]["nn_effort_share"] == [0.0, 0.0]


def test_paper_simulation_reproduces_the_learning_result(paper_cfg) -> None:
    summary = run_experiment(paper_cfg(), trials=4)
    _check_paper_result(summary)
    # PD-only tracking error is the model's (the reference's quick simulation: about 1.8° and 3.9°)
    pd = summary["trials"][0]["rms_position_error_deg"]
    assert 1.0 < pd[0] < 3.0 and 2.5 < pd[1] < 5.5


# the two corners that scale the learning law's L̄⁻¹ the most: up (×1.86) and down (×0.54)
ROUGH_MODELS = {
    "inertia -30 %, torque constant +30 %": ["controller.model_error.a1=-0.3", "controller.model_error.a2=-0.3",
                                             "controller.model_error.a3=-0.3",
                                             "controller.model_error.torque_per_volt=[0.3, 0.3]"],
    "inertia +30 %, torque constant -30 %": ["controller.model_error.a1=0.3", "controller.model_error.a2=0.3",
                                             "controller.model_error.a3=0.3",
                                             "controller.model_error.torque_per_volt=[-0.3, -0.3]"],
    "mixed per joint": ["controller.model_error.a1=0.3", "controller.model_error.a2=-0.3",
                        "controller.model_error.a3=0.3", "controller.model_error.torque_per_volt=[-0.3, 0.3]"],
}


@pytest.mark.parametrize("name", list(ROUGH_MODELS))
def test_a_rough_model_is_enough(paper_cfg, name: str) -> None:
    summary = run_experiment(paper_cfg(*ROUGH_MODELS[name]), trials=4)
    _check_paper_result(summary)


def test_the_literal_coupled_reading_does_not_learn(paper_cfg) -> None:
    """Documented in docs/reproduction.md: the literal eq. (27) with the full coupled L̄ diverges."""
    summary = run_experiment(paper_cfg("controller.sensitivity.kind=literal",
                                       "controller.model_coupling=coupled"), trials=2)
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    assert rms[2][0] > rms[0][0]


def test_fig3_structure_learns_on_the_error(paper_cfg) -> None:
    """Fig. 3: the network's input is the tracking error; it runs and takes part in the control."""
    summary = run_experiment(paper_cfg("controller.structure=fig3"), trials=2)
    assert not summary["faults"]
    assert summary["trials"][2]["nn_effort_share"][0] > 0.0


def test_start_does_not_jump(paper_cfg) -> None:
    """The lead-in starts at the measured position at rest: the first commands are tiny, and the
    voltage grows smoothly instead of stepping to the trajectory's demand."""
    from drivers.sim import SimServoIO
    from stack.loop import ControlLoop
    from stack.runner import lead_in
    from stack.trajectory import Trajectory

    cfg = paper_cfg()
    io = SimServoIO(cfg["robot"], initial_deg=[10.0, -5.0])
    loop = ControlLoop(cfg, io)
    theta0 = loop.start()
    traj = Trajectory(cfg["trajectory"])
    seg = loop.run_segment(*lead_in(traj, theta0, 2000, 0.001), nn_output=False, learning=False)
    assert seg.fault is None
    u = seg.record[:, 1 + 6 * 2:1 + 7 * 2]
    assert np.abs(u[0]).max() < 0.05
    assert np.abs(np.diff(u, axis=0)).max() < 1.5    # no step (only velocity-estimate noise through kv)
