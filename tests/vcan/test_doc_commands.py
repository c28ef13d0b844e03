"""The vcan blocks of README.md and docs/*.md (``<!-- run: vcan -->``), run on a real vcan0
(tools/vcan-vm); blocks with the same commands in two documents run once.

Where the kernel has CAN natively (tools/vcan-vm runs the tier directly) the commands run exactly as
written.  Under the VM's software emulation (TCG; ``SERVOSTACK_TIER_VM`` set by tools/vcan-vm) they
cannot: two Python processes miss the shipped configs' 20 ms feedback deadline (measured: the
documented ``servostack run configs/vcan.yaml`` stops in the lead-in on ``drive_timeout``), and a
full-length run takes about 10 minutes a block there.  So under emulation each ``servostack run``
gets the tier's two-process allowances (its timeouts and its one short trial, ``TOLERANT`` and
``SHORT`` of test_two_processes.py / test_cia402_two_processes.py), printed with the command."""
from doccommands import tier_test

from .test_cia402_two_processes import SHORT as CIA402_SHORT
from .test_cia402_two_processes import TOLERANT as CIA402_TOLERANT
from .test_two_processes import SHORT as CAN_SHORT
from .test_two_processes import TOLERANT as CAN_TOLERANT


def _emulation_allowances(command: str) -> list[str]:
    if not command.startswith("servostack run "):
        return []
    if "cia402" in command:     # and a longer master-heartbeat timeout: the drive saw a 2 s gap once
        return [*CIA402_TOLERANT, *CIA402_SHORT, "--set", "driver.options.master_timeout_ms=10000"]
    return [*CAN_TOLERANT, *CAN_SHORT]


test_a_documented_vcan_block_runs_as_written = tier_test("vcan", _emulation_allowances)
