"""Inside the ``tools/vcan-vm`` VM there is no network device besides loopback and vcan.

This proves that ``-nic none`` held: whatever the tests send can only reach ``vcan0``.  The VM is
recognised by its kernel command line (``vcanvm.work=``, set by tools/vcan-vm); on a host that runs
the tier directly (its own NICs exist by design) the test skips.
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


def inside_vcan_vm() -> bool:
    try:
        return "vcanvm.work=" in Path("/proc/cmdline").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not inside_vcan_vm(), reason="not inside the tools/vcan-vm VM (host NICs expected)")
def test_only_loopback_and_vcan_devices_exist() -> None:
    devices = sorted(Path("/sys/class/net").iterdir())
    kinds = {device.name: link_kind(device) for device in devices}
    assert "vcan0" in kinds, f"vcan0 missing; devices: {kinds}"
    assert kinds["vcan0"] == "vcan"
    others = {name: kind for name, kind in kinds.items() if kind not in ALLOWED_KINDS}
    assert others == {}, f"network devices other than loopback and vcan exist: {others}"
