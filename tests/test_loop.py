"""ControlLoop behaviour that the trial runner relies on."""
from __future__ import annotations

import numpy as np

from drivers.sim import SimServoIO
from stack.loop import ControlLoop


def test_warm_up_leaves_every_state_untouched(paper_cfg) -> None:
    cfg = paper_cfg()
    loop = ControlLoop(cfg, SimServoIO(cfg["robot"]))
    loop.start()
    loop.network.V[:] = 0.3
    before = [a.copy() for a in (loop.network.W, loop.network.V, loop.pid.integrator, loop.estimator.velocity,
                                 loop.encoder.theta, loop.sensitivity.b, loop.u, loop.qd, loop.e)]
    loop.warm_up()
    after = (loop.network.W, loop.network.V, loop.pid.integrator, loop.estimator.velocity, loop.encoder.theta,
             loop.sensitivity.b, loop.u, loop.qd, loop.e)
    for a, b in zip(before, after):
        assert np.array_equal(a, b)
    assert loop.io.plant.ticks == 0            # nothing written to the servo
