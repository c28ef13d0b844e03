"""Options of the learning controller beyond the paper (issue 11): the linear path and the rate schedule."""
from __future__ import annotations

import numpy as np
import pytest

from stack.controllers import make_controller

LINEAR = ["controller.network.input=desired", "controller.network.linear=true"]


def _tick(ctl, qd: list[float], ad: list[float]) -> np.ndarray:
    ctl.qd[:] = qd
    ctl.ad[:] = ad
    ctl.e[:] = 0.0
    ctl.command(0, np.array(qd[:2]), np.array(qd[2:]), 0.001, True)
    return ctl.u_n.copy()


def test_the_paper_network_has_no_linear_path(paper_cfg) -> None:
    ctl = make_controller(paper_cfg(), 2, 0.001)
    assert set(ctl.state()) == {"W", "V"} and ctl.C.shape == (0, 2)


def test_the_linear_path_adds_c_times_the_scaled_input(paper_cfg) -> None:
    ctl = make_controller(paper_cfg(*LINEAR), 2, 0.001)
    assert set(ctl.state()) == {"W", "V", "C"} and ctl.C.shape == (6, 2)
    pos = np.array([[0.5, -0.25], [-0.5, 0.25]])
    ctl.plan(pos, 2 * pos, 4 * pos)                       # peaks 0.5/0.25, 1/0.5, 2/1: scale to 1
    ctl.C[:] = np.arange(12.0).reshape(6, 2)
    u = _tick(ctl, [0.5, 0.25, 1.0, 0.5], [2.0, 1.0])     # every scaled input is 1; V = 0 at start
    np.testing.assert_allclose(u, ctl.C.sum(axis=0))


def test_the_linear_path_learns_by_the_output_layers_gradient(paper_cfg) -> None:
    ctl = make_controller(paper_cfg(*LINEAR, "controller.network.linear_rate=2.0"), 2, 0.001)
    pos = np.array([[0.5, -0.25], [-0.5, 0.25]])
    ctl.plan(pos, 2 * pos, 4 * pos)
    _tick(ctl, [0.5, 0.25, 1.0, 0.5], [2.0, 1.0])
    ctl.e[:] = [0.0, 0.0, 0.01, -0.02]                    # a velocity error: the gradient is not 0
    theta = np.array([0.5, 0.25])
    assert ctl.adapt(0, theta, np.array([1.0, 0.5]), 0.001)
    g = ctl.network._g                                    # g_k = eᵀ b_k of eqs. (15)-(16)
    expected = 2.0 * np.outer(ctl.network.x, ctl.network.gamma * g)
    assert np.abs(g).min() > 0
    np.testing.assert_allclose(ctl.C, expected, rtol=1e-12)


def test_the_linear_path_is_saved_and_loaded(paper_cfg, tmp_path) -> None:
    ctl = make_controller(paper_cfg(*LINEAR), 2, 0.001)
    ctl.C[:] = np.linspace(-1, 1, 12).reshape(6, 2)
    ctl.save(tmp_path / "weights.json", config_hash="x", trials_learned=3)
    other = make_controller(paper_cfg(*LINEAR), 2, 0.001)
    assert other.load(tmp_path / "weights.json") == 3
    np.testing.assert_array_equal(other.C, ctl.C)
    np.testing.assert_array_equal(other.network.W, ctl.network.W)


@pytest.mark.parametrize("tau", [0.0, 4.0])
def test_the_rate_schedule_and_the_guards_factor(paper_cfg, tau) -> None:
    ctl = make_controller(paper_cfg(f"controller.network.anneal_trials={tau}"), 2, 0.001)
    gamma0, lam0 = ctl.network.gamma.copy(), ctl.network.lam
    for k in range(1, 6):
        ctl.begin_trial(k, 10, True)
        want = 1.0 / (1.0 + (k - 1) / tau) if tau else 1.0
        np.testing.assert_allclose(ctl.network.gamma, gamma0 * want)
        assert ctl.network.lam == pytest.approx(lam0 * want)
    ctl.scale_learning_rate(0.5)                          # the regression guard's factor multiplies in
    np.testing.assert_allclose(ctl.network.gamma, gamma0 * 0.5 * (1.0 / (1.0 + 4 / tau) if tau else 1.0))


def test_a_non_finite_linear_path_stops_learning_on_any_robot_model(paper_cfg, monkeypatch) -> None:
    """The linear path's step is one kernel for the closed form and for any RobotModel: on both a
    C that is no longer finite makes ``adapt`` report it (the RobotModel path used to ignore C)."""
    for closed in (True, False):
        ctl = make_controller(paper_cfg(*LINEAR), 2, 0.001)
        monkeypatch.setattr(ctl.model, "closed_form", closed)
        pos = np.array([[0.5, -0.25], [-0.5, 0.25]])
        ctl.plan(pos, 2 * pos, 4 * pos)
        _tick(ctl, [0.5, 0.25, 1.0, 0.5], [2.0, 1.0])
        ctl.e[:] = [0.0, 0.0, 0.01, -0.02]
        ctl.C[0, 0] = np.inf
        assert not ctl.adapt(0, np.array([0.5, 0.25]), np.array([1.0, 0.5]), 0.001), closed
