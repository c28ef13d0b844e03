"""Fixtures for the comedi tier: comedilib and the real ``/dev/comedi0`` (comedi_test).

Run through ``tools/comedi-vm``: inside its VM, comedi.ko (one legacy minor) and comedi_test.ko
(noauto=1) are loaded and ``comedi_config /dev/comedi0 comedi_test`` has attached the device.
A test that detaches the device (a card that vanishes mid-run) attaches it again afterwards.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEVICE = os.environ.get("SERVOSTACK_COMEDI_DEVICE", "/dev/comedi0")
CONFIG = REPO / "configs" / "comedi_test.yaml"
ATTACH = ["comedi_config", DEVICE, "comedi_test", "1000000,100000"]


@pytest.fixture(scope="session")
def lib():
    """The ctypes comedilib (skips, with the reason, where libcomedi.so.0 cannot be loaded)."""
    from drivers.comedi import lib as comedi
    from stack.errors import DriveError
    try:
        return comedi.load()
    except DriveError as exc:
        pytest.skip(str(exc))


@pytest.fixture
def handle(lib) -> Iterator[int]:
    """An open handle on the device."""
    h = lib.open(DEVICE)
    try:
        yield h
    finally:
        lib.close(h)


@pytest.fixture(scope="session")
def servostack() -> list[str]:
    script = shutil.which("servostack", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    if script is None:
        pytest.skip("the servostack console script is not installed (pip install -e .)")
    return [script]


def attach() -> None:
    """(Re-)attach comedi_test to the legacy minor, as the VM's set-up did."""
    subprocess.run(ATTACH, check=True, capture_output=True, text=True)


def detach() -> None:
    """``comedi_config -r``: the device goes away under every open handle (ENODEV from then on)."""
    subprocess.run(["comedi_config", "-r", DEVICE], check=True, capture_output=True, text=True)
