"""Serial arms from URDF through Pinocchio (the optional extra ``servostack[urdf]``: ``pip install pin``).

``robot.model: {urdf: PATH}`` names the file; ``robot.actuator`` and ``robot.encoder`` give the
per-joint actuator (eqs. 2-3: K, gear ratio, rotor inertia, T_e, friction) and encoder data, as for
the AdeptOne.  Pinocchio (Carpentier et al., "The Pinocchio C++ library", SII 2019) parses the file
and builds the model; the rigid-body dynamics are then evaluated by

* ``robot.model.dynamics: compiled`` (default): the compiled serial-chain kernels of
  ``stack.robot.chain`` (RNEA, CRBA, Cholesky) on the parameters Pinocchio read: the hot path,
  checked against Pinocchio to 1e-9 in the tests;
* ``robot.model.dynamics: pinocchio``: Pinocchio itself, forward dynamics by ABA, M by CRBA,
  h by its non-linear-effects RNEA (a reference; each call crosses into C++ from Python).

The rotor inertias r² J_m are Pinocchio's ``armature``.  Refused with a :class:`ConfigError` naming
the joint or link (exit 2): a joint that is not revolute or prismatic (continuous, floating,
planar, ...), a tree instead of a chain, a moving link without inertial data, and a joint count
different from ``robot.joints``.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from stack.errors import ConfigError
from stack.robot.base import Actuators, RobotModel
from stack.robot.chain import ChainParams

KEY = "robot.model.urdf"

# Pinocchio's joint models for the axes a URDF revolute / prismatic joint can have
_AXES = {"RX": (1.0, 0.0, 0.0), "RY": (0.0, 1.0, 0.0), "RZ": (0.0, 0.0, 1.0),
         "PX": (1.0, 0.0, 0.0), "PY": (0.0, 1.0, 0.0), "PZ": (0.0, 0.0, 1.0)}


def _pinocchio():
    try:
        import pinocchio
    except ImportError:
        raise ConfigError("URDF robots need Pinocchio: pip install 'servostack[urdf]' (PyPI 'pin')",
                          KEY) from None
    return pinocchio


def _child_links(path: Path) -> dict[str, str]:
    """joint name → child link name, from the URDF text (Pinocchio merges fixed joints away)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{path}: not valid XML ({exc})", KEY) from None
    out = {}
    for joint in root.iter("joint"):
        child = joint.find("child")
        if child is not None:
            out[joint.get("name", "?")] = child.get("link", "?")
    return out


def load_urdf(path: str | os.PathLike, joints: int | None, rotor_armature: np.ndarray | None = None):
    """Build and check the Pinocchio model of a serial arm; returns (model, joint names).
    ``joints`` (when given) must equal the file's joint count."""
    pin = _pinocchio()
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"file not found: {path}", KEY)
    children = _child_links(path)
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{path.name}: Pinocchio cannot read it ({first})", KEY) from None
    names = [model.names[i] for i in range(1, model.njoints)]
    for i in range(1, model.njoints):
        kind = model.joints[i].shortname().replace("JointModel", "")
        name = model.names[i]
        if kind not in _AXES and kind not in ("RevoluteUnaligned", "PrismaticUnaligned"):
            what = {"RUBX": "continuous", "RUBY": "continuous", "RUBZ": "continuous",
                    "RevoluteUnboundedUnaligned": "continuous", "FreeFlyer": "floating",
                    "Planar": "planar", "Spherical": "spherical"}.get(kind, kind)
            raise ConfigError(f"{path.name}: joint {name!r} is {what}; only revolute and prismatic "
                              "joints (with limits) are supported", KEY)
        if model.parents[i] != i - 1:
            raise ConfigError(f"{path.name}: not a serial chain: joint {name!r} hangs from "
                              f"{model.names[model.parents[i]]!r}, not from {model.names[i - 1]!r}", KEY)
        inertia = model.inertias[i]
        if not inertia.mass > 0.0:
            link = children.get(name, "?")
            raise ConfigError(f"{path.name}: link {link!r} (moved by joint {name!r}) has no inertial "
                              "data (mass 0)", KEY)
        eig = np.linalg.eigvalsh(inertia.inertia)
        if eig.min() < 0.0:
            link = children.get(name, "?")
            raise ConfigError(f"{path.name}: link {link!r} has an inertia tensor that is not positive "
                              f"semi-definite (eigenvalues {np.round(eig, 6).tolist()})", KEY)
    if model.nv == 0:
        raise ConfigError(f"{path.name}: no revolute or prismatic joint", KEY)
    if joints is not None and model.nv != joints:
        raise ConfigError(f"{path.name} has {model.nv} joints ({', '.join(names) or 'none'}), "
                          f"robot.joints is {joints}", "robot.joints")
    if rotor_armature is not None:
        model.armature[:] = rotor_armature
    return model, names


def chain_from_pinocchio(model) -> ChainParams:
    """The compiled kernels' parameters (``stack.robot.chain``) read off a checked Pinocchio model."""
    n = model.nv
    rot, pos, axis = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    prismatic = np.zeros(n, dtype=bool)
    mass, com, inertia = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
    for i in range(1, model.njoints):
        joint = model.joints[i]
        kind = joint.shortname().replace("JointModel", "")
        placement = model.jointPlacements[i]
        rot[i - 1], pos[i - 1] = placement.rotation, placement.translation
        if kind in _AXES:
            axis[i - 1] = _AXES[kind]
        else:
            axis[i - 1] = np.asarray(joint.extract().axis, dtype=np.float64)
        prismatic[i - 1] = kind.startswith("P")
        body = model.inertias[i]
        mass[i - 1], com[i - 1], inertia[i - 1] = body.mass, body.lever, body.inertia
    return ChainParams(rot, pos, axis, prismatic, mass, com, inertia,
                       np.asarray(model.armature, dtype=np.float64).copy(),
                       np.asarray(model.gravity.linear, dtype=np.float64).copy())


class UrdfRobot(RobotModel):
    """A serial arm from a URDF file: Pinocchio's model, compiled kernels or Pinocchio's own."""

    def __init__(self, path: str | os.PathLike, actuators: Actuators, name: str = "urdf",
                 dynamics: str = "compiled") -> None:
        super().__init__(name, actuators)
        self.path = Path(path)
        self.pin_model, self.joint_names = load_urdf(self.path, actuators.joints, actuators.armature_kgm2)
        self.dynamics = dynamics
        self._pin = _pinocchio()
        self._data = self.pin_model.createData()
        #: the compiled serial-chain parameters; None runs every call through Pinocchio
        self.chain: ChainParams | None = chain_from_pinocchio(self.pin_model) if dynamics == "compiled" else None
        self._k = np.ascontiguousarray(actuators.joint_torque_per_volt)

    @classmethod
    def from_config(cls, robot: dict) -> "UrdfRobot":
        m = robot["model"]
        return cls(m["urdf"], Actuators.from_config(robot), robot.get("name", "urdf"),
                   m.get("dynamics", "compiled"))

    def _mass_matrix(self, q: np.ndarray, out: np.ndarray) -> None:
        if self.chain is not None:
            self.chain.mass_matrix(q, out)
        else:
            out[:, :] = self._pin.crba(self.pin_model, self._data, q)

    def _bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
        if self.chain is not None:
            self.chain.bias(q, qd, out)
        else:
            out[:] = self._pin.nonLinearEffects(self.pin_model, self._data, q, qd)

    def _inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, out: np.ndarray) -> None:
        if self.chain is not None:
            self.chain.inverse_dynamics(q, qd, qdd, out)
        else:
            out[:] = self._pin.rnea(self.pin_model, self._data, q, qd, qdd)

    def inverse_inertia(self, q: np.ndarray, coupled: bool = True, out: np.ndarray | None = None) -> np.ndarray:
        if self.chain is None:
            return super().inverse_inertia(q, coupled, out)
        out = np.zeros((self.joints, self.joints)) if out is None else out
        self.chain.inverse_inertia(q, self._k, coupled, out)
        return out

    def _forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        if self.chain is not None:
            self.chain.forward_dynamics(q, qd, tau, out)
        else:
            out[:] = self._pin.aba(self.pin_model, self._data, q, qd, tau)
