"""The Comedi driver against a fake libcomedi (drivers/comedi/fake.py) behind its ctypes seam.

No kernel and no comedilib needed: the fake stands in for ``drivers.comedi.lib.load()``.  The same
checks run on the real comedi_test device in the comedi tier (tests/comedi, tools/comedi-vm).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import drivers.comedi.lib as comedi_lib
from drivers.comedi import create
from drivers.comedi.convert import from_phys, to_phys
from drivers.comedi.fake import FakeComedilib, comedi_test_subdevices
from drivers.comedi.lib import Range
from stack import cli
from stack.config import load_config
from stack.errors import ConfigError, DriveError
from stack.servoio import FaultCode

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "comedi_test.yaml"
CFG = load_config(CONFIG)
ROBOT, OPTIONS = CFG["robot"], CFG["driver"]["options"]
LSB = 20.0 / 0xFFFF
ZERO_CODE = 32768                       # comedi_from_phys(0 V) on 16 bits over ±10 V
SHORT = ["--trials", "1", "--set", "trajectory.period_s=0.5", "--set", "trials.lead_in_periods=0",
         "--set", "trajectory.amplitude_deg=[4.5,3.0]", "--set", "trajectory.feasibility=warn",
         "--set", "output.figures=false", "--set", "output.timeseries=false", "--quiet"]


def robot_with_limit(limit: float) -> dict:
    return {**ROBOT, "volt_limit_V": [limit, limit]}


def servo(fake: FakeComedilib, robot: dict = ROBOT, **changes: object):
    from drivers.comedi.options import validate
    options = validate({**OPTIONS, **changes}, robot)
    from drivers.comedi.servo import ComediServoIO
    return ComediServoIO(robot, options, lib=fake)


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> FakeComedilib:
    """A comedi_test look-alike put behind drivers.comedi.lib.load() (so the CLI finds it too)."""
    device = FakeComedilib()
    monkeypatch.setattr(comedi_lib, "load", lambda: device)
    return device


def last_codes(fake: FakeComedilib, subdevice: int = 1) -> dict[int, int]:
    out: dict[int, int] = {}
    for sub, channel, code in fake.writes:
        if sub == subdevice:
            out[channel] = code
    return out


# ---------------------------------------------------------------- open: what is checked
def test_missing_device_exits_3_with_a_clear_message(fake: FakeComedilib, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    status = cli.main(["run", str(CONFIG), "--out", str(tmp_path), "--set",
                       "driver.options.device=/dev/comedi9", *SHORT])
    err = capsys.readouterr().err
    assert status == 3, err
    assert "/dev/comedi9 cannot be opened" in err and "driver.options.device" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("setting, words", [
    ("driver.options.ao.subdevice=5", ["no subdevice 5", "driver.options.ao.subdevice"]),
    ("driver.options.ao.subdevice=0", ["analog input, not analog output"]),
    ("driver.options.ao.ranges=[0,3]", ["no range 3", "driver.options.ao.ranges[1]"]),
    ("driver.options.ao.channels=[0,8]", ["8 channels, no channel 8", "driver.options.ao.channels[1]"]),
    ("driver.options.encoder.ai_channels=[0,9]", ["no channel 9", "ai_channels[1]"]),
    ("driver.options.encoder={source: counter}", ["no counter subdevice for joint 1", "loopback_fixture",
                                                  "driver.options.encoder.subdevices[0]"]),
    ("driver.options.encoder={source: counter, subdevices: [1, 1]}",
     ["subdevice 1 is analog output, not a counter", "driver.options.encoder.subdevices[0]"]),
    ("driver.options.encoder.ai_subdevice=1", ["subdevice 1 is analog output, not analog input",
                                               "driver.options.encoder.ai_subdevice"]),
    ("driver.options.encoder.ai_subdevice=7", ["no subdevice 7 (the device has", "encoder.ai_subdevice"]),
])
def test_missing_subdevice_channel_or_range_exits_3(fake: FakeComedilib, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture, setting: str,
                                                    words: list[str]) -> None:
    status = cli.main(["run", str(CONFIG), "--out", str(tmp_path), "--set", setting, *SHORT])
    err = capsys.readouterr().err
    assert status == 3, err
    for word in words:
        assert word in err, err
    assert fake.opened == 0, "the device was left open"


def test_a_range_narrower_than_the_voltage_limit_is_refused_at_open() -> None:
    fake = FakeComedilib(subdevices=comedi_test_subdevices([Range(-10.0, 10.0, 0), Range(-5.0, 5.0, 0)]))
    io = servo(fake, ao={**OPTIONS["ao"], "ranges": [0, 1]})
    with pytest.raises(DriveError, match=r"\[-5, 5\] V, narrower than robot.volt_limit_V\[1\] = ±10 V"):
        io.open()
    assert fake.opened == 0
    servo(fake, robot_with_limit(5.0), ao={**OPTIONS["ao"], "ranges": [0, 1]}).open()   # a 5 V limit fits


@pytest.mark.parametrize("rng, why", [(Range(0.0, 10.0, 0), "narrower"), (Range(1.0, 10.0, 0), "cannot put out 0 V"),
                                      (Range(-20.0, 20.0, 1), "not in volts")])
def test_unipolar_ranges_without_0_V_and_current_ranges_are_refused(rng: Range, why: str) -> None:
    fake = FakeComedilib(subdevices=comedi_test_subdevices([rng]))
    with pytest.raises(DriveError, match=why):
        servo(fake).open()


def test_bad_options_are_config_errors_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"driver.options.encoder.source: expected one of counter, loopback_fixture"):
        create(ROBOT, **{**OPTIONS, "encoder": {"source": "loopback"}})
    with pytest.raises(ConfigError, match=r"driver.options.ao.channels: expected one distinct channel per joint"):
        create(ROBOT, **{**OPTIONS, "ao": {"channels": [1, 1]}})
    with pytest.raises(ConfigError, match=r"driver.options.ao.chanels"):
        create(ROBOT, **{**OPTIONS, "ao": {"chanels": [0, 1]}})


# ---------------------------------------------------------------- writes: clipping, NaN, 0 V
def test_open_enable_and_disable_put_out_the_0_V_code() -> None:
    fake = FakeComedilib()
    io = servo(fake)
    io.open()
    assert last_codes(fake) == {0: ZERO_CODE, 1: ZERO_CODE}
    io.enable()
    io.write(np.array([3.0, -2.0]))
    assert last_codes(fake) == {0: from_phys(3.0, -10, 10, 0xFFFF), 1: from_phys(-2.0, -10, 10, 0xFFFF)}
    io.disable()
    assert last_codes(fake) == {0: ZERO_CODE, 1: ZERO_CODE}
    assert all(abs(fake.ao_volts(ch)) <= LSB / 2 for ch in (0, 1))
    io.write(np.array([3.0, -2.0]))            # disabled: still 0 V
    assert last_codes(fake) == {0: ZERO_CODE, 1: ZERO_CODE}
    io.close()
    assert fake.opened == 0


def test_nan_puts_out_0_V_and_latches_a_fault() -> None:
    fake = FakeComedilib()
    with servo(fake) as io:
        io.enable()
        io.write(np.array([4.0, 4.0]))
        io.write(np.array([math.nan, 1.0]))
        assert last_codes(fake) == {0: ZERO_CODE, 1: ZERO_CODE}
        assert io.read().fault.code == FaultCode.NON_FINITE
        io.write(np.array([4.0, 4.0]))        # latched: 0 V until reset_fault()
        assert last_codes(fake) == {0: ZERO_CODE, 1: ZERO_CODE}


@pytest.mark.parametrize("limit", [10.0, 6.0, 2.5])
def test_no_code_beyond_the_voltage_limit_ever_reaches_the_device(limit: float) -> None:
    fake = FakeComedilib()
    rng = np.random.default_rng(4)
    with servo(fake, robot_with_limit(limit)) as io:
        io.enable()
        for volts in rng.uniform(-3 * limit, 3 * limit, size=(300, 2)):
            io.write(volts)
            io.read()
        io.write(np.array([1e9, -1e9]))
        beyond = min(1.4 * limit, 9.99)       # inside the device's range, beyond the limit (if it can be)
        io._write(np.array([beyond, -beyond]))  # past the base class's clip: the driver's own code check
    volts_out = [to_phys(code, -10.0, 10.0, 0xFFFF) for sub, _, code in fake.writes if sub == 1]
    assert max(volts_out) <= limit and min(volts_out) >= -limit
    assert max(volts_out) > limit - LSB and min(volts_out) < -limit + LSB     # the limit is reachable


# ---------------------------------------------------------------- a device that goes away
class VanishingComedilib(FakeComedilib):
    """Unplugged after ``after`` D/A writes."""

    def __init__(self, after: int) -> None:
        super().__init__()
        self.after = after

    def data_write(self, handle, subdevice, channel, rng, aref, code) -> None:
        if subdevice == 1 and len(self.writes) >= self.after:
            self.vanish()
        super().data_write(handle, subdevice, channel, rng, aref, code)


def test_a_device_that_vanishes_mid_run_faults_and_stops_safely(monkeypatch: pytest.MonkeyPatch,
                                                               tmp_path: Path,
                                                               capsys: pytest.CaptureFixture) -> None:
    fake = VanishingComedilib(after=150)
    monkeypatch.setattr(comedi_lib, "load", lambda: fake)
    status = cli.main(["run", str(CONFIG), "--out", str(tmp_path), *SHORT])
    err = capsys.readouterr().err
    assert status == 1, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    faults = summary["faults"]
    assert faults and faults[0]["code"] == "bus" and "No such device" in faults[0]["detail"], faults
    assert summary["trials"][0]["ticks"] < 100
    assert fake.opened == 0                    # closed after the safe stop, no exception escaped


def test_vanished_device_read_back_faults_and_disable_does_not_raise() -> None:
    fake = FakeComedilib()
    io = servo(fake)
    io.open()
    io.enable()
    io.write(np.array([1.0, 1.0]))
    assert io.read().fault is None
    fake.vanish()
    io.write(np.array([1.0, 1.0]))
    fault = io.read().fault
    assert fault is not None and fault.code == FaultCode.BUS
    io.disable()
    io.close()
    with pytest.raises(DriveError):            # latched: enable refused until reset_fault()
        io.enable()


# ---------------------------------------------------------------- the counter path
def counter_fake(bits: int = 32) -> FakeComedilib:
    subs = comedi_test_subdevices(counters=2)
    for sub in subs[2:]:
        sub.maxdata = (1 << bits) - 1
    return FakeComedilib(subdevices=subs)


def test_counters_are_put_in_quadrature_x4_hardware_up_down_and_read_every_tick() -> None:
    fake = counter_fake()
    io = servo(fake, encoder={"source": "counter", "pfi_a": [8, 3], "pfi_b": [10, 11]})
    io.open()
    modes = [(sub, data) for sub, data in fake.configs if data[0] == comedi_lib.INSN_CONFIG_SET_COUNTER_MODE]
    assert modes == [(2, [4097, (3 << 16) | (2 << 24)]), (3, [4097, (3 << 16) | (2 << 24)])]
    other = [data for sub, data in fake.configs if sub == 2 and data[0] == comedi_lib.INSN_CONFIG_SET_OTHER_SRC]
    assert other == [[2005, 0, 0x1 + 8], [2005, 1, 0xB + 10]]       # A on PFI8, B on PFI10 (comedi.h)
    assert [data[0] for sub, data in fake.configs if sub == 3][-1] == comedi_lib.INSN_CONFIG_ARM
    fake.subdevices[2].values[0] = 123
    fake.subdevices[3].values[0] = (1 << 32) - 5                   # wrapped below zero
    io.enable()
    fb = io.read()
    assert list(fb.counts) == [123, (1 << 32) - 5]
    io.close()


def test_a_counter_narrower_than_robot_counter_bits_is_refused() -> None:
    with pytest.raises(DriveError, match=r"24 bits wide .* robot.encoder.counter_bits is 32: set it to 24"):
        servo(counter_fake(24), encoder={"source": "counter"}).open()


# ---------------------------------------------------------------- the loopback fixture
def test_loopback_fixture_run_matches_sim_and_reads_back_within_one_lsb(fake: FakeComedilib,
                                                                     tmp_path: Path) -> None:
    assert cli.main(["run", str(CONFIG), "--out", str(tmp_path / "comedi"), *SHORT]) == 0
    assert cli.main(["run", str(CONFIG), "--driver", "sim", "--out", str(tmp_path / "sim"), *SHORT]) == 0
    comedi = json.loads((tmp_path / "comedi" / "summary.json").read_text())["trials"]
    sim = json.loads((tmp_path / "sim" / "summary.json").read_text())["trials"]
    for c, s in zip(comedi, sim):
        assert c["ticks"] == s["ticks"] and c["faults"] == []
        stats = c["driver_stats"]
        assert stats["loopback_ticks"] == c["ticks"]
        assert stats["readback_max_error_lsb"] <= 0.5 + 1e-6
        bound = [LSB / kp for kp in CFG["controller"]["pid"]["kp"]]   # docs/comedi.md: DC gain of the PD loop
        for j in range(2):
            assert abs(c["rms_position_error_deg"][j] - s["rms_position_error_deg"][j]) <= bound[j]


def test_a_readback_that_differs_from_the_command_is_a_fault() -> None:
    fake = FakeComedilib(ai_follows_ao=False)    # AI stuck: nothing reads back
    with servo(fake) as io:
        io.enable()
        io.write(np.array([2.0, 0.0]))
        fault = io.read().fault
    assert fault is not None and fault.code == FaultCode.DRIVE_INTERNAL and "LSB apart" in fault.detail
