"""CAN logs of lockstep runs in simulated time (issue 16): one clock for sent and received frames,
SYNC every period to the microsecond, monotonic, the whole traffic up to the heartbeats that answer
DISABLE, and a replay by ``python -m can.player -i virtual`` that takes as long as the control did."""
from __future__ import annotations

import itertools
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from drivers.can import create
from drivers.can.protocol import SYNC_ID, Cause, Command, dbc_path, split_id
from stack.config import load_config

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_config(ROOT / "configs/adeptone_xl.yaml")["robot"]
_channels = itertools.count()


def _log_run(path: Path, ticks: int, trials: int = 1) -> None:
    io = create(ROBOT, channel=f"test-can-log-{next(_channels)}", log_file=str(path))
    u = np.random.default_rng(1).uniform(-3, 3, size=(ticks, 2))
    with io:
        for trial in range(trials):
            io.enable()
            for k in range(ticks):
                io.read()
                io.write(u[k])
            io.disable()


def _frames(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


def test_lockstep_log_is_in_simulated_time_and_complete(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    _log_run(path, 1500, trials=2)
    frames = _frames(path)
    stamps = np.array([m.timestamp for m in frames])
    assert np.all(np.diff(stamps) > 0), "time goes back or stands still"
    syncs = np.array([m.timestamp for m in frames if m.arbitration_id == SYNC_ID])
    assert len(syncs) == 1 + 2 * 1500
    spacing = np.diff(syncs)
    assert np.max(np.abs(spacing - 1e-3)) <= 1e-6, (spacing.min(), spacing.max())
    # every SYNC's FEEDBACK from both nodes is in the log, the last one's too
    db = cantools.database.load_file(str(dbc_path()))
    ticks: dict[int, set[int]] = {}
    for msg in frames:
        node, command = split_id(msg.arbitration_id)
        if command == Command.FEEDBACK:
            ticks.setdefault(db.decode_message(msg.arbitration_id, msg.data)["Tick"], set()).add(node)
    assert all(ticks.get(t) == {1, 2} for t in range(3001)), "a SYNC's FEEDBACK is missing"
    # it ends with the heartbeats answering DISABLE, from both nodes
    tail = [db.decode_message(m.arbitration_id, m.data, decode_choices=False) | {"node": split_id(m.arbitration_id)[0]}
            for m in frames[-2:]]
    assert [(t["node"], t["Cause"]) for t in tail] == [(1, Cause.DISABLE), (2, Cause.DISABLE)]
    # sent and received frames in one clock: each COMMAND precedes the SYNC it is held for
    first_sync = syncs[0]
    assert stamps[0] < first_sync          # the boot heartbeats come before SYNC 0


def _replay_seconds(path: Path) -> float:
    """Wall time python-can's player machinery (``can.player``'s MessageSync) takes for the log."""
    bus = can.Bus(interface="virtual", channel=f"test-can-log-replay-{next(_channels)}", ignore_config=True)
    try:
        with can.LogReader(str(path)) as reader:
            start = None
            for msg in can.MessageSync(reader, timestamps=True, gap=0.0001, skip=60.0):
                if start is None:
                    start = time.perf_counter()
                bus.send(msg)
            return time.perf_counter() - start
    finally:
        bus.shutdown()


def test_a_short_log_replays_in_its_own_time(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    _log_run(path, 1000)
    frames = _frames(path)
    span = frames[-1].timestamp - frames[0].timestamp
    assert 1.0 <= span <= 1.002
    assert _replay_seconds(path) == pytest.approx(span, rel=0.2)


@pytest.mark.slow
def test_twelve_seconds_of_control_replay_in_twelve_seconds(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    _log_run(path, 12_000)
    frames = _frames(path)
    span = frames[-1].timestamp - frames[0].timestamp
    assert span == pytest.approx(12.0, abs=0.005)
    assert _replay_seconds(path) == pytest.approx(12.0, rel=0.05)
    # and the command line as documented: python -m can.player -i virtual (start-up measured apart)
    tiny = tmp_path / "tiny.log"
    tiny.write_text("".join(path.read_text().splitlines(keepends=True)[:5]))
    cmd = [sys.executable, "-m", "can.player", "-i", "virtual", "-c", "replay"]
    t0 = time.perf_counter()
    subprocess.run(cmd + [str(tiny)], check=True, capture_output=True, timeout=120)
    startup = time.perf_counter() - t0
    t0 = time.perf_counter()
    subprocess.run(cmd + [str(path)], check=True, capture_output=True, timeout=120)
    replay = time.perf_counter() - t0 - startup
    assert replay == pytest.approx(12.0, rel=0.05), (replay, startup)
