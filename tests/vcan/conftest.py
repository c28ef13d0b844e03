"""Fixtures for the vcan tier: the ``servostack`` command, a bus observer on vcan0, drive processes.

The process-level tests start ``servostack drive`` and ``servostack run`` as separate OS processes on
the real SocketCAN ``vcan0`` (inside the ``tools/vcan-vm`` VM where the host kernel has no CAN).
They skip -- with the reason -- only while ``stack.cli`` or ``drivers.can`` cannot be imported yet.
"""
from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = Path(os.environ.get("SERVOSTACK_VCAN_CONFIG", REPO / "configs" / "vcan.yaml"))
CHANNEL = "vcan0"
STARTUP_S = 180.0      # process start-up under TCG emulation (imports, first ticks) is slow


def _importable(module: str) -> str | None:
    """None if ``module`` imports, else why not (one line)."""
    try:
        importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - any failure means "not ready yet"
        return f"{type(exc).__name__}: {exc}"
    return None


@pytest.fixture(scope="session")
def servostack() -> list[str]:
    """argv prefix of the ``servostack`` command; skips while the CLI or the CAN driver is missing."""
    for module in ("stack.cli", "drivers.can"):
        why = _importable(module)
        if why is not None:
            pytest.skip(f"{module} is not importable yet ({why})")
    script = shutil.which("servostack", path=f"{Path(sys.executable).parent}{os.pathsep}"
                                              f"{os.environ.get('PATH', '')}")
    if script is None:
        pytest.skip("the servostack console script is not installed (pip install -e .)")
    return [script]


@pytest.fixture(scope="session")
def node_ids() -> list[int]:
    """The drive node ids configs/vcan.yaml puts on the bus."""
    from drivers.can.options import validate
    from stack.config import load_config

    cfg = load_config(CONFIG)
    return list(validate(dict(cfg["driver"]["options"]), cfg["robot"])["node_ids"])


@pytest.fixture
def observer() -> Iterator[can.BusABC]:
    """A passive SocketCAN socket on vcan0 that sees every frame the processes exchange."""
    bus = can.Bus(interface="socketcan", channel=CHANNEL, ignore_config=True)
    try:
        yield bus
    finally:
        bus.shutdown()


def wait_for_frame(bus: can.BusABC, accept: Callable[[can.Message], bool], timeout_s: float,
                   alive: Callable[[], bool] = lambda: True) -> can.Message | None:
    """The first frame ``accept`` takes within ``timeout_s``; None on timeout or once ``alive()`` fails."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and alive():
        msg = bus.recv(timeout=0.2)
        if msg is not None and accept(msg):
            return msg
    return None


class Process:
    """One ``servostack`` OS process, its output captured in a file for failure messages."""

    def __init__(self, argv: list[str], log_path: Path) -> None:
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "w")
        self.popen = subprocess.Popen(argv, cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def describe(self) -> str:
        return f"$ {' '.join(self.argv)}\n(exit {self.popen.poll()})\n{self.output()[-4000:]}"

    def signal(self, signum: int) -> None:
        if self.alive():
            self.popen.send_signal(signum)

    def wait(self, timeout_s: float) -> int:
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"process still running after {timeout_s:g} s:\n{self.describe()}")

    def stop(self) -> None:
        """SIGTERM, then SIGKILL: never leave a process behind."""
        if self.alive():
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._log.close()


@pytest.fixture
def start(tmp_path: Path) -> Iterator[Callable[[str, list[str]], Process]]:
    """``start(name, argv)`` runs a process for this test; all are stopped at teardown."""
    started: list[Process] = []

    def _start(name: str, argv: list[str]) -> Process:
        process = Process(argv, tmp_path / f"{name}.out")
        started.append(process)
        return process

    yield _start
    for process in reversed(started):
        process.stop()


@pytest.fixture
def drive(servostack: list[str], start: Callable[[str, list[str]], Process],
          observer: can.BusABC, node_ids: list[int]) -> Process:
    """``servostack drive configs/vcan.yaml`` on vcan0, up and heard (a heartbeat) on the bus."""
    from drivers.can.protocol import Command, split_id

    process = start("drive", [*servostack, "drive", str(CONFIG), "--interface", "socketcan",
                              "--channel", CHANNEL])
    heard = wait_for_frame(observer, lambda m: split_id(m.arbitration_id) == (node_ids[0], Command.HEARTBEAT),
                           STARTUP_S, process.alive)
    if heard is None:
        pytest.fail(f"the drive process sent no heartbeat on {CHANNEL}:\n{process.describe()}")
    return process
