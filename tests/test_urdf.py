"""URDF robots through Pinocchio: the checks on the file, the compiled chain kernels against
Pinocchio, the planar 2-link URDF against the AdeptOne closed form, the 3-link against the planar 3R closed
form, and n-joint runs."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from drivers.sim.plant import SimPlant  # noqa: E402
from stack.config import load_config  # noqa: E402
from stack.errors import ConfigError  # noqa: E402
from stack.robot import Actuators, robot_model_from_config  # noqa: E402
from stack.robot.urdf import UrdfRobot, chain_from_pinocchio, load_urdf  # noqa: E402
from stack.runner import run_experiment  # noqa: E402
from tests.conftest import CONFIGS  # noqa: E402

ROBOTS = CONFIGS / "robots"
PLANAR2 = str(ROBOTS / "planar2_adeptone.urdf")


def _states(n: int, count: int = 25, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-np.pi, np.pi, n), rng.uniform(-4, 4, n), rng.uniform(-20, 20, n)


@pytest.fixture
def adeptone() -> dict:
    return load_config(CONFIGS / "adeptone_xl.yaml")["robot"]


@pytest.mark.parametrize("dynamics", ["compiled", "pinocchio"])
def test_planar_urdf_equals_the_closed_form(adeptone: dict, dynamics: str) -> None:
    """Same M, h and forward dynamics as the AdeptOne closed form, to 1e-9, over random states."""
    closed = robot_model_from_config(adeptone)
    urdf = UrdfRobot(PLANAR2, Actuators.from_config(adeptone), dynamics=dynamics)
    for q, qd, tau in _states(2):
        np.testing.assert_allclose(urdf.mass_matrix(q), closed.mass_matrix(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(urdf.bias(q, qd), closed.bias(q, qd), rtol=0, atol=1e-9)
        np.testing.assert_allclose(urdf.forward_dynamics(q, qd, tau), closed.forward_dynamics(q, qd, tau),
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(urdf.inverse_voltage(q, qd, tau), closed.inverse_voltage(q, qd, tau),
                                   rtol=0, atol=1e-9)


def test_planar_urdf_runs_like_the_closed_form(paper_cfg) -> None:
    """Whole runs (PD trial and a learning trial) agree to 1e-9: plant, nominal model, learning."""
    closed = run_experiment(paper_cfg("trials.lead_in_periods=0"), trials=1)
    urdf = run_experiment(paper_cfg("trials.lead_in_periods=0", f"robot.model.urdf={PLANAR2}"), trials=1)
    for a, b in zip(closed["trials"], urdf["trials"]):
        for key in ("rms_position_error_deg", "max_position_error_deg", "rms_velocity_error_deg_s",
                    "nn_effort_share", "rms_voltage"):
            np.testing.assert_allclose(b[key], a[key], rtol=1e-9, atol=1e-12, err_msg=key)
    assert closed["trials"][1]["rms_position_error_deg"][0] > 0.1      # something was compared


def test_planar_urdf_plant_steps_like_the_compiled_closed_form(adeptone: dict) -> None:
    fast = SimPlant(adeptone)
    r = copy.deepcopy(adeptone)
    r["model"] = {"urdf": PLANAR2, "dynamics": "compiled"}
    urdf = SimPlant(r)
    for k in range(1000):
        u = np.array([4.0 * np.sin(0.004 * k), -3.0 * np.cos(0.006 * k)])
        fast.step(u)
        urdf.step(u)
    assert np.abs(fast.x[:2]).max() > 0.5
    np.testing.assert_allclose(urdf.x, fast.x, rtol=0, atol=1e-9)


def _planar_3r(q: np.ndarray, lengths, coms, masses, inertias, gravity: np.ndarray) -> tuple:
    """M(q) and g(q) of a planar 3R arm of rods in the x-z plane (axes along y), in closed form:
    M = Σ m_i J_viᵀ J_vi + I_i J_ωiᵀ J_ωi and g_j = −Σ m_i gᵀ ∂p_i/∂q_j (Spong, Hutchinson &
    Vidyasagar 2006, eqs. 7.48, 7.55), with link i along d(φ_i) = (cos φ_i, 0, −sin φ_i),
    φ_i = q_1 + ... + q_i (a positive turn about y takes x towards −z)."""
    phi = np.cumsum(q)
    dd = np.stack([-np.sin(phi), np.zeros(3), -np.cos(phi)], axis=1)       # ∂d_k/∂φ_k
    M, g = np.zeros((3, 3)), np.zeros(3)
    for i in range(3):
        Jv = np.zeros((3, 3))
        for j in range(i + 1):
            for k in range(j, i + 1):
                Jv[:, j] += (coms[i] if k == i else lengths[k]) * dd[k]
        Jw = np.array([1.0 if j <= i else 0.0 for j in range(3)])
        M += masses[i] * Jv.T @ Jv + inertias[i] * np.outer(Jw, Jw)
        g -= masses[i] * Jv.T @ gravity
    return M, g


def test_three_link_urdf_equals_the_planar_3r_closed_form() -> None:
    """The 3-link arm where it coincides with a closed form (a planar 3R arm of rods): M to 1e-12,
    h = C(q, q̇) q̇ + g(q) with C from the Christoffel symbols of the closed-form M (central
    differences) to 1e-7, over random states."""
    model = robot_model_from_config(load_config(CONFIGS / "three_link.yaml")["robot"])
    armature = model.chain.armature
    args = ([0.5, 0.4, 0.3], [0.25, 0.2, 0.15], [8.0, 5.0, 2.0], [8.0 * 0.25 / 12, 5.0 * 0.16 / 12,
                                                                   2.0 * 0.09 / 12], model.chain.gravity)
    assert np.linalg.norm(model.chain.gravity) == pytest.approx(9.81, rel=1e-3)
    eps = 1e-6
    for q, qd, _ in _states(3):
        M, g = _planar_3r(q, *args)
        np.testing.assert_allclose(model.mass_matrix(q), M + np.diag(armature), rtol=0, atol=1e-12)
        dM = np.zeros((3, 3, 3))                 # dM[k] = ∂M/∂q_k
        for k in range(3):
            step = np.zeros(3)
            step[k] = eps
            dM[k] = (_planar_3r(q + step, *args)[0] - _planar_3r(q - step, *args)[0]) / (2 * eps)
        coriolis = np.array([sum(0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * qd[i] * qd[j]
                                 for i in range(3) for j in range(3)) for k in range(3)])
        np.testing.assert_allclose(model.bias(q, qd), coriolis + g, rtol=0, atol=1e-7)


def _assert_chain_equals_pinocchio(model, chain) -> None:
    """The compiled kernels' CRBA, RNEA (h and τ) and forward dynamics against Pinocchio's CRBA,
    non-linear effects, RNEA and ABA, to 1e-9, over random states."""
    data = model.createData()
    n = model.nv
    M, h, out = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    for q, qd, x in _states(n):
        chain.mass_matrix(q, M)
        np.testing.assert_allclose(M, pin.crba(model, data, q), rtol=0, atol=1e-9)
        chain.bias(q, qd, h)
        np.testing.assert_allclose(h, pin.nonLinearEffects(model, data, q, qd), rtol=0, atol=1e-9)
        chain.inverse_dynamics(q, qd, x, out)
        np.testing.assert_allclose(out, pin.rnea(model, data, q, qd, x), rtol=0, atol=1e-9)
        chain.forward_dynamics(q, qd, x, out)
        np.testing.assert_allclose(out, pin.aba(model, data, q, qd, x), rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["three_link", "puma560"])
def test_compiled_chain_equals_pinocchio(name: str) -> None:
    """RNEA, CRBA and forward dynamics of the compiled kernels against Pinocchio's RNEA, CRBA, ABA."""
    model, _ = load_urdf(ROBOTS / f"{name}.urdf", None, np.linspace(0.1, 0.6, pin.buildModelFromUrdf(
        str(ROBOTS / f"{name}.urdf")).nv))
    _assert_chain_equals_pinocchio(model, chain_from_pinocchio(model))


def test_compiled_chain_with_prismatic_and_unaligned_joints_equals_pinocchio(tmp_path: Path) -> None:
    """A revolute-prismatic-revolute-prismatic chain with tilted axes, rotated origins, offset
    centres of mass and full inertia tensors: the compiled kernels' prismatic and unaligned branches
    against Pinocchio (the shipped robots are all revolute)."""
    def inertial(m: float, c: str) -> str:
        return (f'<inertial><origin xyz="{c}" rpy="0.1 -0.2 0.3"/><mass value="{m}"/><inertia ixx="0.03" '
                f'ixy="0.004" ixz="-0.002" iyy="0.02" iyz="0.003" izz="0.025"/></inertial>')

    joints = [("revolute", "0 0 1", "0 0 0.2", "0 0 0"), ("prismatic", "0.6 0 0.8", "0.3 0.1 0", "0.2 0 -0.1"),
              ("revolute", "1 0 0", "0 0.25 0.05", "-0.3 0.4 0.1"), ("prismatic", "0 1 0", "0.1 0 0.15", "0 0.5 0")]
    body, parent = "", "base"
    for i, (kind, axis, xyz, rpy) in enumerate(joints):
        body += (f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
                 f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
                 '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
                 f'<link name="l{i}">{inertial(1.0 + i, f"0.05 {0.02 * i} -0.03")}</link>')
        parent = f"l{i}"
    path = _write(tmp_path, body)
    model, _ = load_urdf(path, 4, np.array([0.1, 0.2, 0.3, 0.4]))
    chain = chain_from_pinocchio(model)
    assert list(chain.prismatic) == [False, True, False, True]
    _assert_chain_equals_pinocchio(model, chain)


def test_gravity_of_the_puma_is_the_published_load() -> None:
    """Stretched-out shoulder (q = 0 in the AKB frames): joint 2 holds about 37 N·m (AKB 1986)."""
    model, _ = load_urdf(ROBOTS / "puma560.urdf", 6)
    g = pin.computeGeneralizedGravity(model, model.createData(), np.zeros(6))
    assert 35.0 < abs(g[1]) < 39.0 and abs(g[0]) < 1e-12


# ----------------------------------------------------------------------------- refused files

def _write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "arm.urdf"
    path.write_text(f'<?xml version="1.0"?>\n<robot name="arm">\n<link name="base"/>\n{body}\n</robot>\n')
    return path


def _joint(name: str, parent: str, child: str, kind: str = "revolute", axis: str = "0 0 1") -> str:
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind in ("revolute", "prismatic") else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="{axis}"/>{limit}</joint>')


def _link(name: str, inertial: bool = True) -> str:
    body = ('<inertial><origin xyz="0.05 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" '
            'iyy="0.01" iyz="0" izz="0.01"/></inertial>') if inertial else ""
    return f'<link name="{name}">{body}</link>'


@pytest.mark.parametrize("body, joints, message", [
    (_joint("j1", "base", "a") + _link("a") + _joint("spin", "a", "b", "continuous") + _link("b"), 2,
     r"joint 'spin' is continuous"),
    (_joint("j1", "base", "a") + _link("a") + _joint("j2", "a", "b") + _link("b", inertial=False), 2,
     r"link 'b' \(moved by joint 'j2'\) has no inertial data"),
    (_joint("j1", "base", "a") + _link("a") + _joint("j2", "a", "b") + _link("b")
     + _joint("j3", "a", "c") + _link("c"), 3, r"not a serial chain: joint 'j3'"),
    (_joint("j1", "base", "a") + _link("a") + _joint("j2", "a", "b") + _link("b"), 3,
     r"robot.joints: arm.urdf has 2 joints \(j1, j2\), robot.joints is 3"),
    ("<link", 2, r"arm.urdf"),
])
def test_bad_urdf_files_are_refused_naming_the_joint_or_link(tmp_path: Path, body: str, joints: int,
                                                             message: str) -> None:
    path = _write(tmp_path, body)
    with pytest.raises(ConfigError, match=message):
        load_config(CONFIGS / "paper_simulation.yaml", [f"robot.model.urdf={path}", f"robot.joints={joints}"])


def test_a_urdf_config_without_its_per_joint_data_says_what_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text(f"robot: {{model: {{urdf: {ROBOTS / 'three_link.urdf'}}}}}\n")
    with pytest.raises(ConfigError, match=r"robot.kinematics.joint_limits_deg: required for robot.joints = 3"):
        load_config(path)


# ----------------------------------------------------------------------------- n-joint runs

@pytest.mark.parametrize("name, joints", [("three_link", 3), ("puma560", 6)])
def test_n_joint_configs_run_pd_and_learning_without_a_fault(name: str, joints: int) -> None:
    cfg = load_config(CONFIGS / f"{name}.yaml", ["output.figures=false", "trials.lead_in_periods=0"])
    summary = run_experiment(cfg, trials=1)
    assert not summary["faults"]
    assert [t["learning"] for t in summary["trials"]] == [False, True]
    for t in summary["trials"]:
        assert len(t["rms_position_error_deg"]) == joints and t["ticks"] == 2000
    assert summary["trials"][1]["nn_effort_share"][0] > 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["three_link", "puma560"])
def test_learning_lowers_every_joints_error_by_trial_10(name: str) -> None:
    cfg = load_config(CONFIGS / f"{name}.yaml", ["output.figures=false"])
    summary = run_experiment(cfg, trials=10)
    assert not summary["faults"]
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    for j in range(len(rms[0])):
        assert rms[10][j] < rms[0][j], f"joint {j + 1}: trial 10 {rms[10][j]:.3f} vs PD {rms[0][j]:.3f}"


@pytest.mark.parametrize("coupled", [True, False])
def test_compiled_inverse_inertia_equals_the_base_class(coupled: bool) -> None:
    """L̄⁻¹ = M⁻¹ K r of the compiled chain (the learning law's hot path) against the base formula."""
    raw = load_config(CONFIGS / "puma560.yaml")["robot"]
    model = robot_model_from_config(raw)
    assert model.chain is not None
    from stack.robot.base import RobotModel
    for q, _, _ in _states(6, count=10):
        np.testing.assert_allclose(model.inverse_inertia(q, coupled), RobotModel.inverse_inertia(model, q, coupled),
                                   rtol=1e-10, atol=1e-12)


def test_three_joints_over_can_run_as_in_process() -> None:
    """One simulated drive node per joint on the virtual bus: the same PD trial as the sim driver."""
    base = ["output.figures=false", "trials.lead_in_periods=0"]
    sim = run_experiment(load_config(CONFIGS / "three_link.yaml", base), trials=0)
    can = run_experiment(load_config(CONFIGS / "three_link.yaml", base + ["driver.name=can"]), trials=0)
    assert not can["faults"] and len(can["trials"][0]["rms_position_error_deg"]) == 3
    np.testing.assert_allclose(can["trials"][0]["rms_position_error_deg"], sim["trials"][0]["rms_position_error_deg"],
                               rtol=1e-12)
