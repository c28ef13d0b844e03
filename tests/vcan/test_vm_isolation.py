"""The machine the vcan tier runs on has no network device besides loopback and vcan.

Inside the ``tools/vcan-vm`` VM this proves that ``-nic none`` held: whatever the tests send can
only reach ``vcan0``.  On a developer's own machine this test fails by design (a real NIC exists);
run the tier there with ``--deselect`` for this test, or through the VM.
"""
from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.vcan

ALLOWED_KINDS = {"loopback", "vcan"}


def link_kind(device: Path) -> str:
    """'loopback' for ARPHRD_LOOPBACK, 'vcan' for a virtual CAN device, else the device type."""
    arp_type = int((device / "type").read_text())
    if arp_type == 772:  # ARPHRD_LOOPBACK
        return "loopback"
    if arp_type == 280 and not (device / "device").exists():  # ARPHRD_CAN with no hardware behind
        return "vcan"
    return f"arp type {arp_type}"


def test_only_loopback_and_vcan_devices_exist() -> None:
    devices = sorted(Path("/sys/class/net").iterdir())
    kinds = {device.name: link_kind(device) for device in devices}
    assert "vcan0" in kinds, f"vcan0 missing; devices: {kinds}"
    assert kinds["vcan0"] == "vcan"
    others = {name: kind for name, kind in kinds.items() if kind not in ALLOWED_KINDS}
    assert others == {}, f"network devices other than loopback and vcan exist: {others}"
