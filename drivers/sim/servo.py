"""``SimServoIO``: the simulated AdeptOne behind the ServoIO contract, in process.

``write()`` (after the base class's gating, NaN check and clip) quantizes the command through the D/A, holds it for one period and advances the plant
(simulated time moves only on writes, so a run is deterministic and as fast as the CPU allows).
``read()`` returns the wrapping encoder counters.  The returned :class:`Feedback` and its
``counts`` array belong to the driver and are valid until the next ``read()`` (no per-tick
allocation); copy them to keep them.
"""
from __future__ import annotations

import math

import numpy as np

from drivers.dac import DacQuantizer
from drivers.sim.plant import plant_for_driver
from stack.config import Mapping, Number, Vector, validate_options
from stack.errors import ConfigError
from stack.servoio import Feedback, ServoIO, ServoSpec

OPTIONS = Mapping({
    "substeps": Number(4, integer=True, min=1, max=1000, doc="RK4 steps per control period"),
    "noise_counts": Number(0.0, min=0.0, doc="std of additive encoder noise, counts"),
    "seed": Number(0, integer=True, min=0),
    "initial_deg": Vector(Number(), "joints", [0.0, 0.0]),
})


class SimServoIO(ServoIO):
    """In-process simulated servo: D/A quantization and saturation, full plant, wrapping encoders."""

    def __init__(self, robot: dict, substeps: int = 4, noise_counts: float = 0.0, seed: int = 0,
                 initial_deg: list[float] | None = None) -> None:
        self.robot = robot
        self.spec = ServoSpec.from_robot(robot)
        self.plant = plant_for_driver(robot, substeps, noise_counts, seed, initial_deg)
        self.dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
        n = self.spec.joints
        self._dac_counts = np.zeros(n, dtype=np.int64)
        self._volts = np.zeros(n)
        self._feedback = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None)

    def _open(self) -> None:
        pass

    def _enable(self) -> None:
        pass

    def _read(self) -> Feedback:
        fb = self._feedback
        fb.time_s = self.plant.time_s
        self.plant.read_counts(fb.counts)
        return fb

    def _write(self, volts: np.ndarray) -> None:
        # volts are finite and clipped by ServoIO.write (0 V when disabled or faulted)
        self.dac.quantize(volts, self._dac_counts, self._volts)
        self.plant.step(self._volts)

    @property
    def applied_volts(self) -> np.ndarray:
        """The voltage the D/A put out on the last write (quantized, saturated)."""
        return self._volts

    def _disable(self) -> None:
        self._volts[:] = 0.0


def check_plant(robot: dict, options: dict, given: dict) -> None:
    """What the simulated plant can model, blamed on the key the user wrote: exactly 2 joints, and
    enough RK4 sub-steps per period for the electrical time constant (period/substeps <= T_e/2)."""
    if robot["joints"] != 2 and not robot.get("model", {}).get("urdf"):
        raise ConfigError(f"the AdeptOne closed-form model has exactly 2 joints, got {robot['joints']} "
                          "(robot.model.urdf names another arm)", "robot.joints")
    lags = [t for t in robot["actuator"]["electrical_time_constant_s"] if t > 0]
    if lags:
        need = math.ceil(robot["period_s"] / (0.5 * min(lags)) - 1e-9)
        if options["substeps"] < need:
            where = "driver.options.substeps" if "substeps" in given else "robot.period_s"
            raise ConfigError(f"robot.period_s = {robot['period_s']:g} s needs driver.options.substeps >= {need} "
                              f"for the electrical time constant {min(lags):g} s (substeps: "
                              f"{options['substeps']}, at most 1000)", where)


def validate(options: dict, robot: dict) -> dict:
    """The sim driver's options, validated with defaults filled (idempotent)."""
    opts = validate_options(OPTIONS, dict(options), robot)
    check_plant(robot, opts, options)
    return opts


def create(robot: dict, **options: object) -> SimServoIO:
    """Entry point ``servostack.drivers: sim``: ``create(robot=..., **driver.options)``."""
    return SimServoIO(robot, **validate(dict(options), robot))


create.validate_options = validate      # type: ignore[attr-defined]   (drivers.registry)
create.simulator = True                 # type: ignore[attr-defined]
