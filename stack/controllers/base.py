"""The ``Controller`` interface: every control law of the core is a peer behind it.

A controller turns one tick's desired state (θd, θ̇d, θ̈d), the loop's error vector
e = [θd − θ; θ̇d,cmp − θ̇] (θ̇d,cmp is θ̇d delayed by the velocity estimator's lag when
``controller.velocity_error: lag_matched``) and the estimated state (θ, θ̇) into two named output
signals (recorded, and read by the metrics):

* ``u_l`` - the feedback term (the PD/PID of eq. 9 for every PD-based law);
* ``u_n`` - the learned or model-based term (the network's eq. 10, an ILC feed-forward, a
  Slotine–Li regressor term, a computed-torque model term).

The loop sums them (eq. 8); the safety supervisor, the budget on ``u_n``, dead-zone compensation
and the voltage limit stay outside every controller (``stack.loop``) and apply to all.

The public methods here do the work common to every law and call small protected hooks
(python-can's ``BusABC`` is the model):

=============================  =============================================  ===================
public (do not override)       what the base does                             hook
=============================  =============================================  ===================
``bind(qd, ad, e)``            keeps the loop's per-tick input arrays          -
``reset()``                    clears the PID integrator (enable, re-enable)   ``_reset()``
``plan(pos, vel, acc)``        one period of the desired trajectory, before    ``_plan()``
                               the run (input scaling, table sizes)
``begin_trial(trial, ticks,    start of a trial                                ``_begin_trial()``
learning)``
``command(k, theta, vel, dt,   with the output off: the configured PD only     ``_command()``,
                                                                               ``_observe()``
on)``                          (trial 0 and the lead-in are the same PD for
                               every kind); on: the law's u_l, u_n
``adapt(k, theta, vel, dt)``   one learning step; the learned state is kept    ``_adapt()``
                               in its bound; False if it is not finite
``end_trial(learn)``           learning across trials (ILC)                    ``_end_trial()``
``state()`` / ``load_state()`` the learned state as named arrays               ``_state()`` ...
``save(path)`` / ``load(path)``  atomically written JSON (the network: its     -
                               weights file, ``stack.weights``)
=============================  =============================================  ===================

Everything a tick touches is allocated once; ``command`` and ``adapt`` allocate nothing.
"""
from __future__ import annotations

import abc
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from stack.atomic import write_json_atomic
from stack.errors import WeightsError
from stack.pid import PID
from stack.robot import RobotModel, robot_model_from_config
from stack.weights import numeric_array, read_json_bounded, trials_learned

#: the controller's output signals, in recording order (``stack.loop.SIGNALS`` holds them)
OUTPUT_SIGNALS = {"u_l": "feedback term (PD/PID, eq. 9), V",
                  "u_n": "learned or model-based term (network eq. 10, ILC, adaptive, model), V"}
STATE_FORMAT = "servostack-controller-state"


class Controller(abc.ABC):
    """Base class of every control law (see the module docstring for the contract)."""

    #: the ``controller.kind`` that selects it
    kind: str = ""
    #: True if the law has learned state worth saving and restoring (regression guard, --weights)
    learns: bool = False
    #: True if the law needs every tick's errors, output on or off (``_observe``; ILC)
    observes: bool = False
    #: file name of the learned state in a run's output directory
    state_file: str = "controller_state.json"

    def __init__(self, cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> None:
        ctl = cfg["controller"]
        self.cfg = cfg
        #: the robot's model (stack.robot) and the nominal one (controller.model_error applied)
        self.robot_model = robot_model_from_config(cfg["robot"]) if robot_model is None else robot_model
        self.nominal_model = self.robot_model.perturbed(ctl["model_error"])
        self.n = joints
        self.period_s = float(period_s)
        self.u_l = np.zeros(joints)
        self.u_n = np.zeros(joints)
        self.pid = PID(ctl["pid"], ctl["gain_units"], out=self.u_l)
        self.norm_max = float(cfg["safety"]["weight_norm_max"])
        self.bind(np.zeros(2 * joints), np.zeros(joints), np.zeros(2 * joints))

    # ------------------------------------------------------------------ public: common work

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """The named output signals (arrays updated in place every tick)."""
        return {"u_l": self.u_l, "u_n": self.u_n}

    def bind(self, qd: np.ndarray, ad: np.ndarray, e: np.ndarray) -> None:
        """Use the loop's per-tick arrays: qd = [θd; θ̇d], ad = θ̈d, e = [θd − θ; θ̇d,cmp − θ̇]."""
        n = self.n
        self.qd, self.ad, self.e = qd, ad, e
        self._e_pos, self._e_vel, self._vd = e[:n], e[n:], qd[n:]
        self._bound_inputs()

    def reset(self) -> None:
        """Re-sync on enable / re-enable: integrators cleared (learned state is kept)."""
        self.pid.reset()
        self._reset()

    def plan(self, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
        """One period of the desired trajectory (ticks × joints), given once before the run."""
        self._plan(pos, vel, acc)

    def begin_trial(self, trial: int, ticks: int, learning: bool) -> None:
        """A trial of ``ticks`` ticks starts (learning on or off)."""
        self._begin_trial(trial, ticks, learning)

    def command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float, on: bool) -> None:
        """Tick ``k``: u_l and u_n from the bound desired state and errors and the estimated state.

        With ``on`` false (trial 0, the lead-in) every kind is the configured PD/PID and u_n = 0."""
        if self.observes:
            self._observe(k)
        if on:
            self._command(k, theta, vel, dt)
        else:
            self.pid.update(self._e_pos, self._e_vel, self._vd, dt)

    def adapt(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> bool:
        """One learning step after the safety checks passed; then the learned state is kept in its
        bound (``safety.weight_norm_max``).  Returns False if it is no longer finite."""
        return self._adapt(k, theta, vel, dt, self.norm_max)

    def end_trial(self, learn: bool) -> None:
        """A trial ended without a fault; ``learn``: learning across trials may update now."""
        self._end_trial(learn)

    def state(self) -> dict[str, np.ndarray]:
        """Copies of the learned state, by name."""
        return {k: np.array(v, dtype=np.float64, copy=True) for k, v in self._state().items()}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore learned state taken with :meth:`state` (shapes must match)."""
        own = self._state()
        for name, value in state.items():
            if name not in own or np.shape(own[name]) != np.shape(value):
                raise WeightsError(f"learned state {name!r} of shape {list(np.shape(value))} does not fit "
                                   f"this {self.kind} controller", "--weights")
        self._load_state(state)

    def learned_norm(self) -> float:
        """Euclidean norm of the learned state (the network's weight norm ‖[W, V]‖); inf for a state
        that overflowed (the fault that stopped learning says so; no warning on top)."""
        with np.errstate(over="ignore", invalid="ignore"):
            return float(math.sqrt(sum(float(np.sum(np.square(v))) for v in self._state().values())))

    def scale_learning_rate(self, factor: float) -> None:
        """Multiply every learning rate by ``factor`` (the regression guard lowers it)."""
        self._scale_rate(float(factor))

    def save(self, path: Path | str, *, config_hash: str, trials_learned: int, meta: dict | None = None) -> None:
        """Write the learned state atomically (JSON with a checksum); ``meta``: extra top-level
        fields (the robot and controller sections it was learned with: ``stack.weights.mismatch``)."""
        state = {k: v.tolist() for k, v in self.state().items()}
        doc = {"format": STATE_FORMAT, "version": 1, "kind": self.kind, "config_hash": config_hash,
               "trials_learned": int(trials_learned), "state": state,
               "checksum": hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest(),
               **(meta or {})}
        write_json_atomic(Path(path), doc)

    def load(self, path: Path | str) -> int:
        """Read a state file written by :meth:`save`; returns the trials it had learned."""
        doc = read_json_bounded(path)         # a regular file, bounded, UTF-8 JSON (stack.weights)
        path = Path(path)
        if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT or doc.get("kind") != self.kind:
            raise WeightsError(f"{path}: not a state file of a {self.kind!r} controller", "--weights")
        state = doc.get("state", {})
        if not isinstance(state, dict):
            raise WeightsError(f"{path}: field 'state' is not a mapping of arrays", "--weights")
        if doc.get("checksum") != hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest():
            raise WeightsError(f"{path}: checksum mismatch (the state was altered or damaged)", "--weights")
        arrays = {k: numeric_array(v, path, f"state.{k}") for k, v in state.items()}
        if not all(np.isfinite(a).all() for a in arrays.values()):
            raise WeightsError(f"{path}: the state holds NaN or inf", "--weights")
        trials = trials_learned(doc, path)
        self.load_state(arrays)
        return trials

    # ------------------------------------------------------------------ protected hooks

    def _bound_inputs(self) -> None:
        """The loop's arrays were bound (make views of them here)."""

    def _reset(self) -> None:
        """Extra re-sync on enable."""

    def _plan(self, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
        """Look at one period of the desired trajectory."""

    def _begin_trial(self, trial: int, ticks: int, learning: bool) -> None:
        """Start of a trial."""

    def _observe(self, k: int) -> None:
        """See tick ``k``'s errors (called before ``_command`` when ``observes`` is set)."""

    @abc.abstractmethod
    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        """Fill ``self.u_l`` and ``self.u_n`` for tick ``k`` (output on)."""

    def _adapt(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float, norm_max: float) -> bool:
        """One online learning step (nothing for a fixed law) that keeps the learned state's norm
        within ``norm_max``; False if the learned state is not finite."""
        return True

    def _end_trial(self, learn: bool) -> None:
        """Learning across trials."""

    def _state(self) -> dict[str, np.ndarray]:
        """The learned state, by name (the live arrays; ``state()`` copies them)."""
        return {}

    def _load_state(self, state: dict[str, np.ndarray]) -> None:
        own = self._state()
        for name, value in state.items():
            own[name][...] = value

    def _scale_rate(self, factor: float) -> None:
        """Scale the learning rates."""
