"""Control laws behind one interface (:class:`Controller`), chosen by ``controller.kind``.

=====================  ==========================================================================
kind                   law (module)
=====================  ==========================================================================
``nn`` (default)       the paper's PD + online-learning network, Figs. 3/4 (``neural``)
``pd``                 PD/PID alone, eq. (9) (``pd``)
``computed_torque``    computed torque with the exact or the nominal model (``computed_torque``)
``idff``               inverse-dynamics feed-forward + PD (``idff``)
``ilc``                PD-type Arimoto ILC with a zero-phase Q filter, trial to trial (``ilc``)
``slotine_li``         Slotine–Li adaptive control in voltage form (``slotine_li``)
=====================  ==========================================================================
"""
from __future__ import annotations

import importlib

from stack.controllers.base import OUTPUT_SIGNALS, Controller
from stack.robot import RobotModel

KINDS = {
    "nn": ("stack.controllers.neural", "NeuralNetworkController"),
    "pd": ("stack.controllers.pd", "PDController"),
    "computed_torque": ("stack.controllers.computed_torque", "ComputedTorqueController"),
    "idff": ("stack.controllers.idff", "InverseDynamicsFeedforward"),
    "ilc": ("stack.controllers.ilc", "IterativeLearningController"),
    "slotine_li": ("stack.controllers.slotine_li", "SlotineLiController"),
}


def controller_class(kind: str) -> type[Controller]:
    module, name = KINDS[kind]
    return getattr(importlib.import_module(module), name)


def make_controller(cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> Controller:
    """The controller a validated config's ``controller.kind`` names (``robot_model``: the robot's
    model, built from ``cfg["robot"]`` if not given)."""
    return controller_class(cfg["controller"]["kind"])(cfg, joints, period_s, robot_model)


__all__ = ["Controller", "KINDS", "OUTPUT_SIGNALS", "controller_class", "make_controller"]
