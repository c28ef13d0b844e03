"""The emulated drive is a CiA 402 slave: checked with python-canopen's own master (``RemoteNode`` +
``BaseNode402``), not with servostack's driver.

The drive runs on its own thread on the wall clock (as ``servostack drive --protocol cia402`` does);
python-canopen's master has its notifier thread, its SYNC producer and a periodic RPDO (it cannot
send an RPDO phase-locked to SYNC; see reference/canopen-notes.md).
"""
from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

canopen = pytest.importorskip("canopen")
can = pytest.importorskip("can")
from canopen.profiles.p402 import BaseNode402  # noqa: E402

from drivers.cia402 import objects as ob  # noqa: E402
from drivers.cia402.drive import EDS_PATH, EmulatedDrive  # noqa: E402
from drivers.serving import DriveThread  # noqa: E402
from stack.config import load_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_config(ROOT / "configs/paper_simulation.yaml")["robot"]
_channels = itertools.count()
SYNC_S = 0.005


@pytest.fixture
def bus_pair() -> Iterator[tuple[EmulatedDrive, canopen.Network]]:
    channel = f"test-cia402-slave-{next(_channels)}"
    drive = EmulatedDrive(ROBOT, can.Bus(interface="virtual", channel=channel, ignore_config=True), [1, 2],
                          wall_clock=True)
    thread = DriveThread(drive)
    network = canopen.Network(can.Bus(interface="virtual", channel=channel, ignore_config=True))
    network.connect()
    thread.start()
    try:
        yield drive, network
    finally:
        network.disconnect()
        thread.stop()
        drive.shutdown()


def test_sdo_reads_identify_a_cia402_drive(bus_pair: tuple) -> None:
    drive, network = bus_pair
    node = network.add_node(canopen.RemoteNode(2, str(EDS_PATH)))
    assert node.sdo[0x1000].raw & 0xFFFF == 0x0192            # device profile 402
    assert node.sdo[0x6041].raw & 0x4F == 0x40                 # SWITCH ON DISABLED after power on
    assert node.sdo[0x6061].raw == 0                           # no mode yet
    assert node.sdo[0x6502].raw & (1 << 9)                     # CST supported
    node.sdo[0x6060].raw = 10
    assert node.sdo[0x6061].raw == 10                          # the display follows
    with pytest.raises(canopen.SdoAbortedError):
        node.sdo[0x6060].raw = 8                               # CSP: not supported, refused
    assert node.sdo[0x6076].raw == 25000                       # the emulated motor of joint 2


def test_state_machine_walked_with_basenode402_and_pdos_at_the_sync_rate(bus_pair: tuple) -> None:
    drive, network = bus_pair
    node = BaseNode402(1, str(EDS_PATH))
    network.add_node(node)
    node.nmt.wait_for_heartbeat(2.0)
    assert node.nmt.state == "PRE-OPERATIONAL"
    node.tpdo.read()
    node.rpdo.read()
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6041)
    node.tpdo[1].add_variable(0x6064)
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    node.tpdo[1].save()
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(0x6040)
    node.rpdo[1].add_variable(0x6071)
    node.rpdo[1].trans_type = 1
    node.rpdo[1].enabled = True
    node.rpdo[1].save()
    node.tpdo.read()                                           # python-canopen's own read-back
    assert [(v.index, v.length) for v in node.tpdo[1]] == [(0x6041, 16), (0x6064, 32)]
    node.sdo[0x6060].raw = 10
    node.setup_402_state_machine(read_pdos=False)
    node.nmt.state = "OPERATIONAL"
    received: list[float] = []
    node.tpdo[1].add_callback(lambda pdo: received.append(pdo.timestamp))
    node.rpdo[1].start(SYNC_S)
    network.sync.start(SYNC_S)
    try:
        node.tpdo[1].wait_for_reception(1.0)
        assert node.state == "SWITCH ON DISABLED"
        for target in ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"):
            node.state = target
            assert node.state == target
        assert drive.axes[0].state is ob.State.OPERATION_ENABLED
        node.rpdo[1]["Target torque"].raw = 300                 # 300 ‰ of 75 Nm = 1.5 V: it moves
        syncs0, count0 = drive.counters["syncs"], len(received)
        time.sleep(0.5)
        syncs, count = drive.counters["syncs"] - syncs0, len(received) - count0
        assert syncs > 20
        assert abs(count - syncs) <= 2, (count, syncs)         # one TPDO1 per SYNC
        assert node.tpdo[1]["Position actual value"].raw > 0
        assert drive.axes[0].torque_actual == 300
        node.state = "SWITCH ON DISABLED"                      # disable voltage (transition 9)
        assert drive.axes[0].state is ob.State.SWITCH_ON_DISABLED
    finally:
        network.sync.stop()
        node.rpdo[1].stop()


def test_emcy_and_fault_reset_seen_by_python_canopen(bus_pair: tuple) -> None:
    drive, network = bus_pair
    node = BaseNode402(1, str(EDS_PATH))
    network.add_node(node)
    node.sdo[0x6060].raw = 10
    for cw in (0x06, 0x07, 0x0F):                               # walked by SDO in PRE-OPERATIONAL
        node.sdo[0x6040].raw = cw
    assert node.sdo[0x6041].raw & 0x6F == 0x27
    drive.axes[0].trip(0x8611)
    emcy = node.emcy.wait(0x8611, timeout=2.0)
    assert emcy is not None and emcy.get_desc() == "Monitoring"
    assert node.sdo[0x6041].raw & 0x4F == 0x08 and node.sdo[0x603F].raw == 0x8611
    node.sdo[0x6040].raw = 0x00
    node.sdo[0x6040].raw = 0x80                                 # the rising edge of bit 7
    assert node.sdo[0x6041].raw & 0x4F == 0x40 and node.sdo[0x603F].raw == 0
    deadline = time.monotonic() + 2.0
    while node.emcy.active and time.monotonic() < deadline:     # the EMCY "error reset" (code 0)
        time.sleep(0.01)
    assert node.emcy.active == []


def test_a_remap_that_overflows_a_pdo_is_refused(bus_pair: tuple) -> None:
    drive, network = bus_pair
    node = network.add_node(canopen.RemoteNode(1, str(EDS_PATH)))
    node.tpdo.read()
    pdo = node.tpdo[1]
    pdo.clear()
    for index in (0x6041, 0x6064, 0x606C, 0x6077):              # 16 + 32 + 32 + 16 bits > 64
        pdo.add_variable(index)
    pdo.enabled = True
    with pytest.raises(canopen.SdoAbortedError) as err:
        pdo.save()
    assert err.value.code == 0x06040042


def test_a_bus_busy_with_syncs_does_not_starve_the_drive_heartbeat(bus_pair: tuple) -> None:
    """The drive serves frames and its clock in one loop: a flood of SYNCs must not stop its heartbeat."""
    drive, network = bus_pair
    seen: list[float] = []
    network.subscribe(0x701, lambda can_id, data, ts: seen.append(ts))
    for axis in drive.axes:
        axis.node.nmt.state = "OPERATIONAL"                 # SYNCs now step the plant: real work
    sync = can.Message(arbitration_id=0x080, is_extended_id=False, data=b"")
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        for _ in range(50):
            network.bus.send(sync)
        time.sleep(0)
    assert drive.counters["syncs"] > 100
    assert len(seen) >= 4, (len(seen), drive.counters)      # heartbeat 100 ms: ~10 in 1 s
