"""Each trajectory's θ̇d and θ̈d are the derivatives of its θd."""
from __future__ import annotations

import numpy as np
import pytest

from stack.trajectory import Trajectory


@pytest.mark.parametrize("kind", ["sine", "one_minus_cos", "triangle"])
def test_derivatives_are_consistent(kind: str) -> None:
    traj = Trajectory({"kind": kind, "amplitude_deg": [45.0, 30.0], "offset_deg": [5.0, -5.0],
                       "period_s": 2.0, "harmonics": 7})
    t = np.linspace(0.0, 4.0, 40001)
    pos, vel, acc = traj.sample(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(pos, dt, axis=0)[1:-1], vel[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(vel, dt, axis=0)[1:-1], acc[1:-1], atol=2e-3)
    # periodic, and the excursion is the configured amplitude (peak-to-peak 2A)
    np.testing.assert_allclose(pos[0], pos[20000], atol=1e-9)
    span = pos.max(axis=0) - pos.min(axis=0)
    np.testing.assert_allclose(span, np.radians([90.0, 60.0]), rtol=0.02 if kind == "triangle" else 1e-6)


def test_one_minus_cos_starts_at_rest() -> None:
    traj = Trajectory({"kind": "one_minus_cos", "amplitude_deg": [45.0, 30.0], "offset_deg": [0.0, 0.0],
                       "period_s": 2.0, "harmonics": 7})
    pos, vel, _ = traj.sample(np.zeros(1))
    assert np.all(pos == 0.0) and np.all(vel == 0.0)
