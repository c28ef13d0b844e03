"""servostack's pytest plugin (entry point ``pytest11: servostack_hil``): HIL fixtures.

Adapter authors get these fixtures in their own test suites just by installing servostack:

* ``servostack_config`` - a loader: ``servostack_config(path=None, *overrides)`` returns a validated
  config (default: the paper simulation);
* ``sim_servo`` - an opened-and-closed :class:`drivers.sim.SimServoIO` for the default robot;
* ``servo_contract`` - a checker that runs the ServoIO contract checks against any ServoIO.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import pytest

from stack.config import load_config
from stack.servoio import ServoIO

_DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "paper_simulation.yaml"


def default_config_path() -> Path:
    """The paper-simulation config of a source checkout (or ``SERVOSTACK_CONFIG``)."""
    import os
    return Path(os.environ.get("SERVOSTACK_CONFIG", _DEFAULT_CONFIG))


@pytest.fixture
def servostack_config() -> Callable[..., dict]:
    def load(path: str | Path | None = None, *overrides: str) -> dict:
        return load_config(path or default_config_path(), list(overrides))
    return load


@pytest.fixture
def sim_servo(servostack_config) -> Iterator[ServoIO]:
    from drivers.sim import SimServoIO
    io = SimServoIO(servostack_config()["robot"])
    try:
        yield io
    finally:
        io.disable()
        io.close()


@pytest.fixture
def servo_contract() -> Callable[[ServoIO], None]:
    from stack.testing.contract import check_servo_contract
    return check_servo_contract
