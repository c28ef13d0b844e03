"""The live view: the shared-memory ring (layout, wrap-around, no allocation per tick), the view's
process serving a running loop's rows, and (marked ``browser``) the page in headless chromium."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import tracemalloc
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from stack import loop as loop_mod
from stack.live.ring import SIGNALS, Ring, width_of
from stack.live.server import snapshot
from stack.live.session import Tap, parse_address, push_row

ARTEFACTS = ROOT / "tests" / "artefacts"
RUN = ["run", "paper_simulation", "--realtime", "--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
       "--set", "trajectory.period_s=1.0", "--set", "trajectory.amplitude_deg=[5, 4]"]


def test_ring_layout_matches_the_loop_and_wraps():
    assert SIGNALS == loop_mod.SIGNALS
    ring = Ring.create(joints=2, capacity=16, period_s=0.001)
    try:
        reader = Ring.attach(ring.name)
        rec = np.arange(40 * 15, dtype=float).reshape(40, 15)
        lat = np.linspace(0, 1e-3, 40)
        for k in range(40):
            push_row(ring.data, ring.header, rec, k, lat, k)
        assert reader.count == 40 and reader.width == width_of(2) == 16
        got = reader.latest(10)
        np.testing.assert_array_equal(got[:, :15], rec[30:40])      # the newest 10, oldest first
        np.testing.assert_allclose(got[:, 15], lat[30:40])
        assert len(reader.latest(100)) == 15                        # at most capacity - 1
        reader.close()
    finally:
        ring.close()


def test_the_tap_does_not_allocate_per_tick():
    class Runner:
        pacer = None
    ring = Ring.create(joints=2, capacity=1024)
    try:
        tap = Tap(ring, Runner())
        rec = np.ones((5000, 15))
        tap(rec, 0)                                      # compiled before measuring
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for k in range(5000):
            tap(rec, k)
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
        assert ring.count == 5001 and grown < 2048, grown
    finally:
        ring.close()


def test_snapshot_is_in_output_units_and_decimated():
    ring = Ring.create(joints=2, capacity=4096)
    try:
        rec = np.zeros((3000, 15))
        rec[:, 0] = np.arange(3000) * 1e-3
        rec[:, 1] = np.radians(30.0)                     # θd joint 1
        rec[:, 3] = np.radians(29.0)                     # θ joint 1
        rec[:, 13] = 2.5                                 # u joint 1
        for k in range(3000):
            push_row(ring.data, ring.header, rec, k, np.zeros(1), -1)
        doc = snapshot(ring, window_s=2.0, points=100)
        assert doc["count"] == 3000 and doc["joints"] == 2 and len(doc["t"]) <= 100
        assert doc["t"][-1] == pytest.approx(2.999) and doc["t"][0] >= 0.999
        assert doc["theta_d"][0][0] == pytest.approx(30.0) and doc["error"][0][-1] == pytest.approx(1.0)
        assert doc["u"][0][0] == 2.5 and doc["lateness_us"][0] == 0.0
    finally:
        ring.close()


def test_bad_live_address_is_exit_2(capsys):
    from stack.cli import main
    assert parse_address(":8123") == ("127.0.0.1", 8123) and parse_address("0.0.0.0:0") == ("0.0.0.0", 0)
    assert main([*RUN, "--live", "127.0.0.1:http", "--trials", "0"]) == 2
    assert "--live" in capsys.readouterr().err


def _start_live_run(trials: int, tmp_path: Path) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "stack.cli", *RUN, "--trials", str(trials), "--live",
                             "--out", str(tmp_path / "out")], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    for line in proc.stderr:
        if line.startswith("live view: "):
            return proc, line.split(": ", 1)[1].strip()
    proc.wait()
    raise AssertionError(f"no live view line; exit {proc.returncode}")


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def test_the_view_process_serves_the_running_loop(tmp_path):
    proc, url = _start_live_run(40, tmp_path)        # 41 trials of 1 s in real time
    try:
        first = second = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            doc = _get(url + "data.json?window=0.5&points=50")
            if doc["count"] > 50:
                if first is None:
                    first = doc
                elif doc["count"] > first["count"]:
                    second = doc
                    break
            time.sleep(0.3)
        assert first is not None and second is not None, "the ring did not fill while the loop ran"
        assert second["t"][-1] > first["t"][-1]               # it updates while the loop runs
        assert max(abs(v) for v in second["theta_d"][0]) <= 5.0 + 1e-6
        assert 0 < max(abs(v) for v in second["theta_d"][0])
        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert "data.json" in page and "servostack live view" in page
    finally:
        proc.terminate()
        proc.communicate(timeout=60)


@pytest.mark.browser
def test_the_page_in_headless_chromium_shows_the_traces(tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if chromium is None:
        pytest.skip("no chromium (apt-get install chromium)")
    proc, url = _start_live_run(40, tmp_path)
    shot = tmp_path / "live_view.png"
    try:
        time.sleep(3)                                       # the loop runs, the ring fills
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-dev-shm-usage", "--no-first-run", "--hide-scrollbars", "--window-size=1200,1000",
               f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=30000",
               f"--screenshot={shot}", url + "?frames=3"]
        shot_run = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        dom = subprocess.run([*cmd[:-2], "--dump-dom", url + "?frames=3"], capture_output=True, text=True, timeout=180).stdout
    finally:
        proc.terminate()
        proc.communicate(timeout=60)
    assert shot.is_file(), f"chromium wrote no screenshot: {shot_run.stderr[-800:]}"
    ARTEFACTS.mkdir(exist_ok=True)
    shutil.copy(shot, ARTEFACTS / "live_view.png")
    import re
    status = re.search(r'id="status">([^<]*)<', dom)
    assert status and status.group(1).startswith("ticks ") and "frames 3" in status.group(1), dom[:400]
    assert int(status.group(1).split()[1]) > 100                       # the page drew from the ring
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)[..., :3]
    blue = (np.abs(img - np.array([0x1f, 0x77, 0xb4]) / 255).sum(axis=2) < 0.15).sum()   # θ traces
    orange = (np.abs(img - np.array([0xff, 0x7f, 0x0e]) / 255).sum(axis=2) < 0.15).sum()  # u traces
    assert blue > 300 and orange > 300, (blue, orange)
