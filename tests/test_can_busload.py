"""Bus-load arithmetic with worst-case stuffing, and the default set-up's budget."""
from __future__ import annotations

from pathlib import Path

import pytest

from drivers.can import create
from drivers.can.busload import WARNING_PCT, cyclic_load, frame_bits
from drivers.can.protocol import DLC, Command
from stack.config import load_config

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_config(ROOT / "configs/adeptone_xl.yaml")["robot"]


@pytest.mark.parametrize("dlc, extended, stuffing, bits", [
    (8, False, False, 111), (8, False, True, 135), (0, False, False, 47), (0, False, True, 55),
    (8, True, False, 131), (8, True, True, 160),
])
def test_frame_bits_match_the_reference_figures(dlc: int, extended: bool, stuffing: bool, bits: int) -> None:
    assert frame_bits(dlc, extended, stuffing) == bits


def test_stuffing_adds_floor_of_n_minus_one_over_four() -> None:
    for dlc in range(9):
        n = 19 + 8 * dlc + 16
        assert frame_bits(dlc) - frame_bits(dlc, stuffing=False) == (n - 1) // 4


def test_default_two_joint_1khz_setup_is_at_most_half_the_bus() -> None:
    io = create(ROBOT)
    stats = io.stats()
    assert stats["bus_load_pct"] <= 50.0
    assert stats["bus_load_warning"] is False
    assert stats["bus_load_pct"] == pytest.approx(
        100 * (frame_bits(2) + 2 * (frame_bits(3) + frame_bits(7)) + 2 * 10 * frame_bits(6) * 1e-3) / 1e3)
    assert (DLC[Command.SYNC], DLC[Command.COMMAND], DLC[Command.FEEDBACK], DLC[Command.HEARTBEAT]) == (2, 3, 7, 6)


def test_warning_above_seventy_percent() -> None:
    slow = cyclic_load(2, 0.001, 500_000)
    assert slow.load_pct > WARNING_PCT and slow.warning and "WARNING" in slow.describe()
    assert not cyclic_load(2, 0.001, 1_000_000).warning


def test_more_joints_than_the_bus_carries_is_a_config_error() -> None:
    """Six joints at 1 kHz do not fit classic CAN at 1 Mbit/s (worst-case stuffing); two do."""
    from drivers.can.busload import require_capacity
    from stack.errors import ConfigError

    require_capacity(cyclic_load(2, 0.001, 1_000_000))
    with pytest.raises(ConfigError, match=r"^driver.options.bitrate: 6 joints every 1 ms need 1\d\d % .*at most 4 joints fit"):
        require_capacity(cyclic_load(6, 0.001, 1_000_000))
    require_capacity(cyclic_load(6, 0.002, 1_000_000))


def test_check_refuses_what_run_refuses_six_joints_over_can(tmp_path, capsys) -> None:
    """The capacity check is part of the CAN driver's option validation, so ``servostack check``
    says what ``run`` says (it used to call the PUMA 560 over CAN "valid")."""
    pytest.importorskip("pinocchio")                 # the PUMA 560 is a URDF robot (the urdf extra)
    from stack.cli import main

    assert main(["check", "configs/puma560.yaml", "--driver", "can"]) == 2
    checked = capsys.readouterr().err
    assert main(["run", "configs/puma560.yaml", "--driver", "can", "--out", str(tmp_path / "r")]) == 2
    ran = capsys.readouterr().err
    assert "driver.options.bitrate: 6 joints every 1 ms need" in checked and checked == ran
    assert not (tmp_path / "r").exists()
    assert main(["check", "configs/puma560.yaml", "--driver", "can", "--set", "robot.period_s=0.002"]) == 0
