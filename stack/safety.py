"""Safety supervisor: the last stage of every tick, after every controller term, on every driver.

(First version: voltage limit and non-finite detection; extended by the safety issue.)
"""
from __future__ import annotations

import numpy as np

from stack.config import Mapping, Number

SCHEMA = Mapping({
    "nn_budget_fraction": Number(1.0, min=0.0, max=1.0,
                                 doc="|u_n| at most this fraction of the joint's voltage limit"),
})
