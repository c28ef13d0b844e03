"""Config keys of the control laws (``controller.*``), defined beside them and imported by
``stack.schema``.  The paper's reading is every default: ``kind: nn``, ``velocity_error: direct``,
``network.input: measured``, the regression guard off."""
from __future__ import annotations

from typing import Any

from stack.config import Bool, Choice, ConfigError, Mapping, Number, Spec, String, Vector


class NumberList(Spec):
    """A non-empty list of numbers of any length (each checked by ``item``)."""

    def __init__(self, item: Number, default: Any, doc: str = "") -> None:
        super().__init__(default, doc)
        self.item = item

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, (list, tuple)) or not value:
            raise ConfigError(f"expected a non-empty list of numbers, got {value!r}", path)
        return [self.item.validate(v, f"{path}[{i}]", ctx) for i, v in enumerate(value)]


KIND = Choice(["nn", "pd", "computed_torque", "idff", "ilc", "slotine_li"], "nn",
              doc="the control law (stack.controllers)")

VELOCITY_ERROR = Choice(["direct", "lag_matched"], "direct",
                        doc="direct: θ̇d(t) − θ̇est (paper); lag_matched: θ̇d delayed by the estimator's "
                            "own lag − θ̇est, for every controller")

NETWORK_INPUT = Choice(["measured", "desired"], "measured",
                       doc="fig4's input: measured [θ, θ̇] (paper) or desired [θd, θ̇d, θ̈d], scaled")

NETWORK_ANNEAL = Number(0.0, min=0.0, max=1e6,
                        doc="learning-rate schedule over trials: rates × 1/(1 + k/τ) in learning trial "
                            "k + 1 (τ in trials; 0 = constant rates, the paper)")

NETWORK_LINEAR = Bool(False, doc="a linear path beside the hidden layer: u_n = V f(W q) + C q, C learned "
                                  "by the same gradient (off: the paper's network)")
NETWORK_LINEAR_RATE = Number(1.0, min=0.0, doc="C's rate as a multiple of the output layer's γ_k")

DYNAMICS_MODEL = Choice(["exact", "nominal"], "exact",
                        doc="model of computed_torque / idff / slotine_li's start: the robot's own "
                            "parameters, or the nominal model (controller.model_error applied)")

COMPUTED_TORQUE = Mapping({
    "gains_from_pd": Bool(True, doc="outer loop = controller.pid divided by the model's inertia at θ2 = 0"),
    "kp_per_s2": Vector(Number(min=0.0), "joints", [100.0, 100.0], doc="used if gains_from_pd is false"),
    "kv_per_s": Vector(Number(min=0.0), "joints", [20.0, 20.0], doc="used if gains_from_pd is false"),
})

ILC = Mapping({
    "learning_gain": Number(1.0, min=0.0, doc="Φ = g·kp, Γ = g·kv: a multiple of controller.pid"),
    "q_cutoff_hz": Number(20.0, positive=True, doc="zero-phase Butterworth Q filter cut-off"),
    "q_order": Number(2, integer=True, min=1, max=8),
    "lead_ticks": Number(0, integer=True, min=0, max=1000, doc="phase lead of the update, ticks"),
})

SLOTINE_LI = Mapping({
    "gamma": Number(0.02, min=0.0, doc="adaptation gain Γ = gamma·I on the normalised parameters"),
    "lambda_per_s": Vector(Number(min=0.0), "joints", [0.0, 0.0],
                           doc="Λ of s = ė + Λe; 0 = kp/kv of controller.pid (u_l is then K_D s)"),
    "initial": Choice(["model", "zero"], "model", doc="â at start: controller.dynamics_model's values"),
})

REGRESSION_GUARD = Mapping({
    "enabled": Bool(False, doc="restore the best learned state when a trial regresses (off: paper)"),
    "threshold": Number(0.1, min=0.0, doc="a trial worse than the best by more than this fraction acts"),
    "action": Choice(["lower_rate", "stop"], "lower_rate"),
    "rate_factor": Number(0.5, positive=True, max=1.0, doc="learning rates multiplied by this"),
    "max_restores": Number(2, integer=True, min=1,
                           doc="at this many restores learning stops, frozen at the best state"),
    "grace_trials": Number(0, integer=True, min=0, doc="the first learning trials are judged but never acted on"),
    "frozen": Choice(["replay", "hold"], "replay",
                     doc="once stopped: every trial starts again from the best state (replay; a replay "
                         "that ends worse than the threshold re-baselines and learning resumes) or the "
                         "best state is held with no learning (hold)"),
})

# trajectory keys added by issue 11 (stack.trajectory, stack.feasibility)
TRAJECTORY_KEYS = {
    "multi_sine": Mapping({
        "harmonics": NumberList(Number(positive=True), [1, 2, 3, 5], doc="harmonic numbers k_i"),
        "weights": NumberList(Number(), [1.0, 0.6, 0.4, 0.25], doc="weights w_i"),
        "phases_deg": NumberList(Number(), [0.0, 40.0, 110.0, 200.0], doc="phases φ_i"),
        "joint_phase_deg": Number(90.0, doc="extra phase per joint index (decorrelates the joints)"),
    }),
    "point_to_point": Mapping({"move_s": Number(0.8, positive=True, doc="duration of each minimum-jerk move")}),
    "csv": Mapping({
        "path": String("", doc="CSV of t_s, theta_d_deg_<j> [, theta_dot_d_deg_s_<j>, theta_ddot_d_deg_s2_<j>]"),
        "smoothing_s": Number(0.02, positive=True, doc="Savitzky–Golay window for missing derivatives"),
    }),
    "feasibility": Choice(["warn", "check", "off"], "check",
                          doc="robot model's voltage along θd above the limit: check (default: refused, "
                              "exit 2), warn (run anyway: a progress line and summary.json's "
                              "trajectory_feasible; `run --run-infeasible`) or off"),
}
