"""servostack's pytest plugin (entry point ``pytest11: servostack_hil``): HIL fixtures.

Adapter authors get these fixtures in their own test suites just by installing servostack:

* ``servostack_config`` - a loader: ``servostack_config(path=None, *overrides)`` returns a validated
  config; ``path`` is a file or a shipped config's name (default: ``$SERVOSTACK_CONFIG``, else
  ``paper_simulation``); each override is a ``"dotted.key=VALUE"`` string (VALUE read as YAML,
  as ``--set`` on the command line), e.g. ``servostack_config(None, "trials.count=1")``;
* ``sim_servo`` - a :class:`drivers.sim.SimServoIO` for the default robot (disabled and closed after);
* ``can_servo`` - a factory ``can_servo(**options)`` for a :class:`drivers.can.CanServoIO` talking to a
  simulated drive on python-can's ``virtual`` bus (a fresh channel per call, so tests never share a
  bus); the test is skipped, with the reason, when the CAN driver cannot be imported;
* ``fault_injector`` - a factory ``fault_injector(io=None, plan=None, seed=0, **plan_fields)``
  wrapping any ServoIO (default: a new simulated servo) in a seeded
  :class:`stack.testing.faults.FaultInjectingServoIO`;
* ``control_loop`` - a factory ``control_loop(io, cfg=None)`` for a :class:`stack.loop.ControlLoop`
  on that io (default config: the paper simulation);
* ``servo_contract`` - a checker that runs the ServoIO contract checks against any ServoIO.

Every ServoIO a factory handed out is disabled and closed at the end of the test.
"""
from __future__ import annotations

import itertools
import os
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

from drivers.registry import create_driver, load_factory
from stack.config import load_config
from stack.errors import ServostackError
from stack.servoio import ServoIO

_channels = itertools.count()


def default_config_path() -> Path:
    """``$SERVOSTACK_CONFIG`` (a path or a shipped config's name), else the shipped paper simulation
    (package data: works from a wheel as from a checkout)."""
    from stack.catalog import resolve
    return resolve(os.environ.get("SERVOSTACK_CONFIG", "paper_simulation"), "SERVOSTACK_CONFIG")


def _release(opened: list[ServoIO]) -> None:
    for io in reversed(opened):
        try:
            io.disable()
        finally:
            io.close()


@pytest.fixture
def servostack_config() -> Callable[..., dict]:
    def load(path: str | Path | None = None, *overrides: str) -> dict:
        return load_config(path or default_config_path(), list(overrides))
    return load


@pytest.fixture
def sim_servo(servostack_config) -> Iterator[ServoIO]:
    io = create_driver("sim", servostack_config()["robot"], {})
    try:
        yield io
    finally:
        _release([io])


@pytest.fixture
def can_servo(servostack_config) -> Iterator[Callable[..., ServoIO]]:
    """``can_servo(**options)``: a CanServoIO + in-process simulated drive on a private virtual bus."""
    try:
        load_factory("can")
    except ServostackError as exc:  # python-can or the CAN driver missing
        pytest.skip(f"the CAN driver is not available: {exc}")
    opened: list[ServoIO] = []
    robot = servostack_config()["robot"]

    def make(**options: Any) -> ServoIO:
        opts = {"interface": "virtual", "channel": f"servostack-hil-{os.getpid()}-{next(_channels)}",
                "simulated_drive": True, **options}
        io = create_driver("can", robot, opts)
        opened.append(io)
        return io

    try:
        yield make
    finally:
        _release(opened)


@pytest.fixture
def fault_injector(servostack_config) -> Iterator[Callable[..., ServoIO]]:
    """``fault_injector(io=None, plan=None, seed=0, **plan_fields)`` -> FaultInjectingServoIO."""
    from stack.testing.faults import FaultInjectingServoIO, FaultPlan
    opened: list[ServoIO] = []

    def make(io: ServoIO | None = None, plan: FaultPlan | None = None, seed: int = 0,
             **plan_fields: Any) -> FaultInjectingServoIO:
        inner = io if io is not None else create_driver("sim", servostack_config()["robot"], {})
        wrapped = FaultInjectingServoIO(inner, plan or FaultPlan(**plan_fields), seed=seed)
        opened.append(wrapped)
        return wrapped

    try:
        yield make
    finally:
        _release(opened)


@pytest.fixture
def control_loop(servostack_config) -> Callable[..., Any]:
    """``control_loop(io, cfg=None)`` -> a ControlLoop (not started) on ``io``."""
    from stack.loop import ControlLoop

    def make(io: ServoIO, cfg: dict | None = None) -> ControlLoop:
        return ControlLoop(cfg or servostack_config(), io)
    return make


@pytest.fixture
def servo_contract() -> Callable[[ServoIO], None]:
    from stack.testing.contract import check_servo_contract
    return check_servo_contract
