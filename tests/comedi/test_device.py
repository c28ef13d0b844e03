"""comedilib through our ctypes wrapper on the real comedi_test device: what the driver relies on."""
from __future__ import annotations

import time

import pytest

from drivers.comedi import lib as comedi
from drivers.comedi.convert import from_phys, to_phys

pytestmark = pytest.mark.comedi


def test_comedi_test_has_ai_and_ao_16_bit_plus_minus_10_V(lib, handle) -> None:
    ai = lib.find_subdevice_by_type(handle, comedi.SUBD_AI, 0)
    ao = lib.find_subdevice_by_type(handle, comedi.SUBD_AO, 0)
    assert (ai, ao) == (0, 1), lib.board(handle)
    assert lib.find_subdevice_by_type(handle, comedi.SUBD_COUNTER, 0) is None
    for sub in (ai, ao):
        assert lib.n_channels(handle, sub) == 8
        assert lib.maxdata(handle, sub, 0) == 0xFFFF
        assert lib.get_range(handle, sub, 0, 0) == comedi.Range(-10.0, 10.0, comedi.UNIT_VOLT)


@pytest.mark.parametrize("volts", [-7.5, 0.0, 3.25, 9.99])
def test_ao_reads_back_on_ai_within_half_an_lsb(lib, handle, volts: float) -> None:
    code = from_phys(volts, -10.0, 10.0, 0xFFFF)
    for channel in (0, 1, 7):
        lib.data_write(handle, 1, channel, 0, 0, code)
        back = lib.data_read(handle, 0, channel, 0, 0)
        assert back == code
        assert abs(to_phys(back, -10.0, 10.0, 0xFFFF) - volts) <= 0.5 * 20.0 / 0xFFFF + 1e-12


def test_a_missing_subdevice_is_an_error_not_a_crash(lib, handle) -> None:
    with pytest.raises(comedi.ComediError):
        lib.data_write(handle, 7, 0, 0, 0, 0)


def test_write_plus_read_cost(lib, handle, record_property) -> None:
    """The per-tick cost of the driver's D/A write + read-back, two joints (reported, not judged)."""
    n = 2000
    t0 = time.perf_counter()
    for i in range(n):
        lib.data_write(handle, 1, 0, 0, 0, i)
        lib.data_write(handle, 1, 1, 0, 0, i)
        lib.data_read(handle, 0, 0, 0, 0)
        lib.data_read(handle, 0, 1, 0, 0)
    per_tick_us = (time.perf_counter() - t0) / n * 1e6
    record_property("write_read_2_joints_us", per_tick_us)
    print(f"comedi write + read, 2 joints: {per_tick_us:.1f} us per tick")
