"""The Comedi driver on the real comedi_test device: the default suite's fake-libcomedi checks
(tests/test_comedi_driver.py), now through comedilib and the kernel, the voltage read back on AI."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.comedi.convert import to_phys
from drivers.comedi.options import validate
from drivers.comedi.servo import ComediServoIO
from stack.config import load_config
from stack.errors import DriveError
from stack.servoio import FaultCode

from .conftest import CONFIG, DEVICE

pytestmark = pytest.mark.comedi

CFG = load_config(CONFIG, [f"driver.options.device={DEVICE}"])
ROBOT, OPTIONS = CFG["robot"], CFG["driver"]["options"]
LSB = 20.0 / 0xFFFF
AO, AI = 1, 0


def make(limit: float = 10.0, **changes: object) -> ComediServoIO:
    robot = {**ROBOT, "volt_limit_V": [limit, limit]}
    return ComediServoIO(robot, validate({**OPTIONS, **changes}, robot))


def read_back(lib, handle) -> list[float]:
    """The voltage each joint's AO channel holds, read back through comedi_test's AI loopback."""
    return [to_phys(lib.data_read(handle, AI, ch, 0, 0), -10.0, 10.0, 0xFFFF) for ch in (0, 1)]


def test_disable_reads_back_0_V(lib, handle) -> None:
    with make() as io:
        io.enable()
        io.write(np.array([5.0, -7.25]))
        assert read_back(lib, handle) == pytest.approx([5.0, -7.25], abs=LSB / 2)
        io.disable()
        assert all(abs(v) <= LSB / 2 for v in read_back(lib, handle)), read_back(lib, handle)


def test_nan_reads_back_0_V_and_faults(lib, handle) -> None:
    with make() as io:
        io.enable()
        io.write(np.array([4.0, 4.0]))
        io.write(np.array([math.nan, 4.0]))
        assert io.read().fault.code == FaultCode.NON_FINITE
        assert all(abs(v) <= LSB / 2 for v in read_back(lib, handle))


def test_beyond_the_limit_never_reaches_the_device(lib, handle) -> None:
    with make(limit=6.0) as io:
        io.enable()
        for volts in ([9.0, -9.0], [1e6, -1e6], [6.0, -6.0]):
            io.write(np.array(volts))
            back = read_back(lib, handle)
            assert back[0] <= 6.0 and back[1] >= -6.0, back
            assert back[0] > 6.0 - LSB and back[1] < -6.0 + LSB, back


def test_a_range_narrower_than_the_voltage_limit_is_refused_at_open(lib) -> None:
    io = make(limit=12.0)                  # comedi_test's AO range is ±10 V
    with pytest.raises(DriveError, match=r"\[-10, 10\] V, narrower than robot.volt_limit_V\[0\] = ±12 V"):
        io.open()


@pytest.mark.parametrize("changes, words", [
    ({"device": "/dev/comedi5"}, "/dev/comedi5 cannot be opened"),
    ({"ao": {"subdevice": 4}}, "no subdevice 4"),
    ({"ao": {"subdevice": 0}}, "not analog output"),
    ({"ao": {"ranges": [0, 2]}}, "no range 2"),
    ({"ao": {"ranges": [0, 1]}}, r"\[-5, 5\] V, narrower than robot.volt_limit_V\[1\]"),   # range 1: ±5 V
    ({"encoder": {"source": "counter"}}, "no counter subdevice"),
])
def test_missing_device_subdevice_range_or_counter_is_a_drive_error(lib, changes: dict, words: str) -> None:
    with pytest.raises(DriveError, match=words):
        make(**changes).open()
