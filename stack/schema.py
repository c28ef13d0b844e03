"""The config schema: every key servostack reads, its type, unit and default.

Sections owned by a block of the core (velocity estimators, dead-zone compensation, safety) are
defined beside that block and imported here, so one file does not have to know them all.
Units are in the key names (``_deg``, ``_s``, ``_V``) or documented beside the key.
"""
from __future__ import annotations

from typing import Any

from stack.config import (_MISSING, Any_, Bool, Choice, ConfigError, FileName, Mapping, Number,
                          String, Tagged, Vector)
from stack.controllers import schema as controllers_schema
from stack.deadzone import SCHEMA as DEADZONE_SCHEMA
from stack.robot import joint_count
from stack.safety import SCHEMA as SAFETY_SCHEMA
from stack.velocity import SCHEMA as VELOCITY_SCHEMA


def _per_joint(default: Any = None, **number: Any) -> Vector:
    return Vector(Number(**number), "joints", _MISSING if default is None else default)


def _check_dac(section: dict, path: str) -> None:
    lo, hi = section["range_V"]
    if not lo < hi:
        raise ConfigError(f"expected [low, high] with low < high, got {section['range_V']}",
                          f"{path}.range_V")


def _check_limits(section: dict, path: str) -> None:
    for j, (lo, hi) in enumerate(section["joint_limits_deg"]):
        if not lo < hi:
            raise ConfigError(f"expected [low, high] with low < high, got {[lo, hi]}",
                              f"{path}.joint_limits_deg[{j}]")


ROBOT = Mapping({
    "name": String("robot"),
    "joints": Number(lambda ctx: ctx["joints"], integer=True, min=1, max=16,
                     doc="2 for the AdeptOne closed form; a URDF arm's joint count by default"),
    "period_s": Number(0.001, positive=True, max=1.0, doc="control period"),
    "kinematics": Mapping({
        "l1_m": Number(0.425, positive=True),
        "l2_m": Number(0.375, positive=True),
        "joint_limits_deg": Vector(Vector(Number(), 2), "joints", [[-150, 150], [-147, 147]]),
    }, check=_check_limits),
    "dynamics": Mapping({
        # M = [[a1 + 2 a3 cos θ2, a2 + a3 cos θ2], [a2 + a3 cos θ2, a2]]  (two-link SCARA, g = 0)
        "a1_kgm2": Number(7.61, positive=True),
        "a2_kgm2": Number(1.27, positive=True),
        "a3_kgm2": Number(1.62, min=0.0),
    }),
    "actuator": Mapping({
        "torque_per_volt_Nm_per_V": _per_joint([15.0, 5.0], positive=True),       # K = a/R
        "back_emf_V_s_per_rad": _per_joint([0.3, 0.1], min=0.0),                  # f_v, eq. (3)
        "electrical_time_constant_s": _per_joint([0.002, 0.002], min=0.0),        # L/R
        "coulomb_V": _per_joint([0.4, 0.4], min=0.0),                             # D(θ̇), eq. (3)
        "stribeck_V": _per_joint([0.0, 0.0], min=0.0, doc="break-away excess over Coulomb"),
        "stribeck_velocity_rad_s": _per_joint([0.05, 0.05], positive=True),
        "friction_smoothing_rad_s": _per_joint([0.002, 0.002], positive=True,
                                               doc="tanh width of the Coulomb term"),
        "viscous_Nms_per_rad": _per_joint([2.0, 0.5], min=0.0),
        "gear_ratio": _per_joint([1.0, 1.0], positive=True, doc="joint torque / motor torque; 1: direct drive"),
        "rotor_inertia_kgm2": _per_joint([0.0, 0.0], min=0.0, doc="J_m at the motor; r² J_m at the joint"),
    }),
    # which RobotModel (stack.robot): the AdeptOne closed form (robot.dynamics) unless a URDF is named
    "model": Mapping({
        "urdf": String("", doc="URDF file of a serial arm (Pinocchio, servostack[urdf]); "
                               "relative to the config file that names it"),
        "dynamics": Choice(["compiled", "pinocchio"], "compiled",
                           doc="URDF arms: compiled RNEA/CRBA kernels, or Pinocchio's ABA/CRBA calls"),
    }),
    "deadband": Mapping({
        # non-symmetric amplifier dead band (Tao & Kokotović 1994): output m_r (v - b_r) above b_r,
        # 0 inside, m_l (v - b_l) below b_l.  right_V >= 0, left_V <= 0.
        "right_V": _per_joint([0.0, 0.0], min=0.0),
        "left_V": _per_joint([0.0, 0.0], max=0.0),
        "slope_right": _per_joint([1.0, 1.0], positive=True),
        "slope_left": _per_joint([1.0, 1.0], positive=True),
    }),
    "dac": Mapping({
        "range_V": Vector(Number(), 2, [-10.0, 10.0]),
        "bits": Number(12, integer=True, min=2, max=24),
    }, check=_check_dac),
    "encoder": Mapping({
        "counts_per_rev": _per_joint([262144, 262144], integer=True, min=4),
        "counter_bits": Number(32, integer=True, min=8, max=64),
    }),
    "volt_limit_V": _per_joint([10.0, 10.0], positive=True, doc="servo command limit"),
})

TRAJECTORY = Mapping({
    # the paper's "triangle functions" are trigonometric (三角関数): sine is the default
    "kind": Choice(["sine", "one_minus_cos", "triangle", "multi_sine", "point_to_point", "csv"], "sine"),
    "amplitude_deg": _per_joint([45.0, 30.0]),
    "offset_deg": _per_joint([0.0, 0.0]),
    "period_s": Number(2.0, positive=True),
    "harmonics": Number(7, integer=True, min=1, max=99, doc="odd harmonics of the band-limited triangle"),
    **controllers_schema.TRAJECTORY_KEYS,
})

PID = Mapping({
    # eq. (9): u_l = -kv (θ̇ - θ̇d) - kp (θ - θd) - ki ∫(θ - θd) dt, plus LinuxCNC-style extras
    "kp": _per_joint([0.6, 0.1], min=0.0),
    "kv": _per_joint([0.8, 0.3], min=0.0),
    "ki": _per_joint([0.0, 0.0], min=0.0),
    "velocity_feedforward": _per_joint([0.0, 0.0], min=0.0, doc="FF1: volts per unit of θ̇d"),
    "integrator_limit_V": _per_joint([2.0, 2.0], min=0.0, doc="bound on |ki ∫e|"),
    "output_limit_V": _per_joint([10.0, 10.0], positive=True, doc="maxoutput"),
    "conditional_integration": Bool(True, doc="stop integrating while the output is saturated"),
})

NETWORK = Mapping({
    "hidden": Number(4, integer=True, min=1, max=256),
    "activation": Choice(["sigmoid", "tanh"], "tanh",
                         doc="hidden layer: logistic sigmoid (paper) or bipolar sigmoid tanh"),
    "bias": Bool(False, doc="bias inputs on the hidden and output layers (the paper has none)"),
    "gamma": _per_joint([0.07, 0.04], min=0.0, doc="output-layer rates γ_jk per output k, eq. (12)"),
    "lambda": Number(0.01, min=0.0, doc="input-layer rate λ_ij, eq. (13)"),
    "init_scale": Number(0.5, min=0.0, doc="W ~ U(-s, s); V starts at 0"),
    "seed": Number(0, integer=True, min=0),
    "input": controllers_schema.NETWORK_INPUT,
    "anneal_trials": controllers_schema.NETWORK_ANNEAL,
    "linear": controllers_schema.NETWORK_LINEAR,
    "linear_rate": controllers_schema.NETWORK_LINEAR_RATE,
})

SENSITIVITY = Tagged({
    # eq. (27): b = ∂q/∂u_n ≈ Σ (t_i - t_{i-1}) B(θ_i)
    "literal": Mapping({}),                                   # sum from the trial's start: grows as t·B
    "one_step": Mapping({}),                                  # b = Δt·B
    "window": Mapping({"window_s": Number(0.25, positive=True)}),   # sum over the last window_s
    "window_position": Mapping({"window_s": Number(0.25, positive=True)}),  # + position block w²/2·L̄⁻¹
}, "window_position")

MODEL_ERROR = Mapping({
    # relative errors of the nominal model L̄ = M/K used by the learning law (0.3 = +30 %)
    "a1": Number(0.0, min=-0.9, max=10.0),
    "a2": Number(0.0, min=-0.9, max=10.0),
    "a3": Number(0.0, min=-0.9, max=10.0),
    "torque_per_volt": _per_joint([0.0, 0.0], min=-0.9, max=10.0),
    "inertia": Number(0.0, min=-0.9, max=10.0, doc="all of M and h scaled (any robot model)"),
})

CONTROLLER = Mapping({
    "kind": controllers_schema.KIND,
    "structure": Choice(["fig4", "fig3"], "fig4",
                        doc="fig4: network input q = [θ, θ̇]; fig3: network input is the tracking error"),
    "gain_units": Choice(["deg", "rad"], "deg", doc="units of the errors the PID gains act on"),
    "pid": PID,
    "network": NETWORK,
    "sensitivity": SENSITIVITY,
    "model_error": MODEL_ERROR,
    "model_coupling": Choice(["coupled", "decoupled"], "decoupled",
                             doc="L̄ of the learning law: full M(θ)/K, or its diagonal only"),
    "velocity": VELOCITY_SCHEMA,
    "deadzone": DEADZONE_SCHEMA,
    "velocity_error": controllers_schema.VELOCITY_ERROR,
    "dynamics_model": controllers_schema.DYNAMICS_MODEL,
    "computed_torque": controllers_schema.COMPUTED_TORQUE,
    "ilc": controllers_schema.ILC,
    "slotine_li": controllers_schema.SLOTINE_LI,
    "regression_guard": controllers_schema.REGRESSION_GUARD,
})

TRIALS = Mapping({
    "count": Number(4, integer=True, min=0, max=1000, doc="learning trials after the PD-only trial 0"),
    "periods_per_trial": Number(1, integer=True, min=1, max=1000),
    "lead_in_periods": Number(1, integer=True, min=0, max=100,
                              doc="PD-only periods run before trial 0 and not recorded"),
})

OUTPUT = Mapping({
    "timeseries": Bool(True),
    "figures": Bool(True),
    "decimate": Number(1, integer=True, min=1, doc="keep every n-th tick in the time series"),
})

DRIVER = Mapping({
    "name": String("sim"),
    "options": Any_({}),
})

TOP = Mapping({
    "name": FileName("servostack", doc="the run's name: results go to results/<name>"),
    "robot": ROBOT,
    "trajectory": TRAJECTORY,
    "controller": CONTROLLER,
    "trials": TRIALS,
    "safety": SAFETY_SCHEMA,
    "output": OUTPUT,
    "driver": DRIVER,
})


def validate(raw: dict) -> dict:
    """Validate a merged raw config against the schema; returns it with every default filled."""
    if not isinstance(raw, dict):
        raise ConfigError(f"expected a mapping at the top level, got {type(raw).__name__}")
    ctx = {"joints": joint_count(raw.get("robot"))}
    period = raw.get("robot", {}).get("period_s", 0.001) if isinstance(raw.get("robot"), dict) else 0.001
    ctx["period_s"] = Number(positive=True, max=1.0).validate(period, "robot.period_s", {})
    if not isinstance(raw.get("driver", {}), dict) or not isinstance(
            raw.get("driver", {}).get("options", {}) or {}, dict):
        raise ConfigError("expected a mapping", "driver.options")
    return TOP.validate(raw, "", ctx)
