"""Honest real-time figures (issue 9): the lateness at wake is taken when ``time.sleep`` returns, before
the spin to the deadline; compute time runs from the tick's start to its write; overruns above 0.1 %
of the ticks end a real-time run with a warning; ``run --realtime`` over CAN runs the simulated
drive on its own thread.  The clock is faked: these tests time nothing."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stack import pacing
from stack.pacing import OVERRUN_WARN_FRACTION, DeadlinePacer, lateness_figures, realtime_line


class FakeClock:
    """perf_counter advances 1 µs a call; sleep(x) returns ``oversleep_s`` late (``stall`` once)."""

    def __init__(self, oversleep_s: float = 0.0, stall_at: int | None = None, stall_s: float = 0.0) -> None:
        self.now, self.oversleep_s, self.sleeps = 100.0, oversleep_s, 0
        self.stall_at, self.stall_s = stall_at, stall_s

    def perf_counter(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds + self.oversleep_s
        if self.sleeps == self.stall_at:
            self.now += self.stall_s
        self.sleeps += 1

    def work(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch):
    def install(**kwargs) -> FakeClock:
        fake = FakeClock(**kwargs)
        monkeypatch.setattr(pacing.time, "perf_counter", fake.perf_counter)
        monkeypatch.setattr(pacing.time, "sleep", fake.sleep)
        return fake
    return install


def paced(fake: FakeClock, ticks: int, work_s: float = 0.0002, period_s: float = 0.001) -> DeadlinePacer:
    pacer = DeadlinePacer(period_s, ticks, spin_s=0.0003)
    pacer.start()
    for _ in range(ticks):
        pacer.wait()
        fake.work(work_s)
        pacer.done()
    return pacer


def test_lateness_at_wake_is_the_oversleep_not_the_spin(clock) -> None:
    fake = clock(oversleep_s=0.0002)              # the OS wakes us 200 µs late; the spin margin is 300 µs
    r = paced(fake, 200).report()
    assert r["wake_lateness_p50_us"] == pytest.approx(200.0, abs=5.0)      # measured at wake
    assert r["lateness_p99_us"] < 5.0                                       # the spin hid it
    assert r["compute_p50_us"] == pytest.approx(200.0, abs=5.0) and r["overruns"] == 0


def test_a_wake_up_later_than_the_spin_margin_shows_in_both(clock) -> None:
    fake = clock(oversleep_s=0.0005)
    r = paced(fake, 200, work_s=0.0001).report()
    assert r["wake_lateness_p50_us"] == pytest.approx(500.0, abs=5.0)
    assert r["lateness_p50_us"] == pytest.approx(200.0, abs=5.0)           # 500 - 300 µs margin


def test_a_stall_is_counted_as_overruns_and_the_run_warns(clock) -> None:
    fake = clock(stall_at=100, stall_s=0.0035)   # one 3.5 ms stall: the next ticks start > 1 period late
    r = paced(fake, 1000).report()
    assert r["overruns"] >= 2 and r["overrun_fraction"] > OVERRUN_WARN_FRACTION and r["overrun_warning"]
    assert r["wake_lateness_max_us"] >= 3500.0
    line = realtime_line(r)
    assert f"overruns {r['overruns']}" in line and "WARNING" in line and "lateness at wake p99" in line


def test_no_warning_at_or_below_a_tenth_of_a_percent() -> None:
    period = 0.001
    lateness = np.zeros(2000)
    lateness[:2] = 2 * period                     # 2 overruns in 2000 ticks: 0.1 %, not above
    r = lateness_figures(lateness, period, wake_lateness_s=lateness, compute_s=np.zeros(2000))
    assert r["overruns"] == 2 and not r["overrun_warning"] and "WARNING" not in realtime_line(r)
    lateness[2] = 2 * period                      # 3 in 2000: above
    r = lateness_figures(lateness, period, wake_lateness_s=lateness, compute_s=np.zeros(2000))
    assert r["overrun_warning"] and "WARNING" in realtime_line(r)


def test_run_realtime_over_can_runs_the_drive_on_its_own_thread_and_prints_the_figures(
        capsys, monkeypatch, tmp_path: Path) -> None:
    pytest.importorskip("can")
    from drivers.serving import DriveThread
    from stack.cli import main
    started = []
    real_start = DriveThread.start
    monkeypatch.setattr(DriveThread, "start", lambda self: (started.append(self), real_start(self))[1])
    status = main(["run", "virtual", "--trials", "1", "--out", str(tmp_path), "--realtime", "--quiet",
                   "--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
                   "--set", "trajectory.period_s=0.2", "--set", "trajectory.amplitude_deg=[1, 1]",
                   "--set", "trajectory.feasibility=warn",
                   # generous deadlines: this machine is loaded, and the test is about the wiring
                   "--set", "driver.options.feedback_timeout_s=0.5", "--set", "driver.options.watchdog_s=1.0",
                   "--set", "driver.options.watchdog_max_s=1.0"])
    out = capsys.readouterr().out
    assert len(started) == 1                      # the simulated drive ran on its own thread
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["realtime"] is True and status in (0, 1)
    run = summary["realtime_run"]
    assert f"real time: {run['ticks']} ticks, overruns {run['overruns']}" in out
    assert "lateness at wake p99" in out and "compute p99" in out
