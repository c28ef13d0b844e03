"""Deadline pacing for real-time runs: wake at k·period, measure how late each wake-up was.

A wake-up sleeps until ``spin_s`` before the deadline and then spins on ``perf_counter``, which is
what keeps the lateness p99 in the tens of microseconds on a stock kernel.  A wake-up more than
one period late is an overrun (that tick's deadline was missed altogether): the schedule is not
shifted (the next deadline stays at (k+1)·period), so lateness shows it and the loop catches up.  One pacer serves a whole run (its
schedule is anchored once), so the work between two trials shows as lateness instead of silently
stretching a period; ``report(since)`` gives the figures of one stretch of ticks.
"""
from __future__ import annotations

import time

import numpy as np


class DeadlinePacer:
    """Paces a loop at ``period_s``; ``lateness_s`` holds one value per tick (preallocated)."""

    def __init__(self, period_s: float, capacity: int, spin_s: float = 0.0003) -> None:
        self.period_s = float(period_s)
        self.spin_s = float(spin_s)
        self.lateness_s = np.zeros(capacity)
        self.count = 0
        self._start = 0.0
        self.started = False

    def start(self) -> None:
        """Anchor the schedule at now (only the first call: later calls keep the schedule)."""
        if not self.started:
            self._start = time.perf_counter()
            self.count = 0
            self.started = True

    def wait(self) -> None:
        """Block until the next deadline and record the lateness of this wake-up."""
        deadline = self._start + self.count * self.period_s
        now = time.perf_counter()
        if now <= deadline + self.period_s:       # else: an overrun, go on at once and catch up
            remaining = deadline - now - self.spin_s
            if remaining > 0:
                time.sleep(remaining)
            while time.perf_counter() < deadline:
                pass
            now = time.perf_counter()
        if self.count < self.lateness_s.shape[0]:
            self.lateness_s[self.count] = now - deadline
        self.count += 1

    @property
    def overruns(self) -> int:
        return lateness_figures(self.lateness_s[:min(self.count, self.lateness_s.shape[0])],
                                self.period_s)["overruns"]

    def report(self, since: int = 0) -> dict:
        """Lateness p50 / p99 / max (µs) and the overrun count of the ticks from ``since`` on."""
        end = min(self.count, self.lateness_s.shape[0])
        return lateness_figures(self.lateness_s[since:end], self.period_s)


def lateness_figures(lateness_s: np.ndarray, period_s: float) -> dict:
    """Lateness p50 / p99 / max (µs), a histogram, and the overruns: wake-ups more than one period
    late (the tick's deadline was missed altogether)."""
    if lateness_s.size == 0:
        return {"ticks": 0, "lateness_p50_us": 0.0, "lateness_p99_us": 0.0,
                "lateness_max_us": 0.0, "overruns": 0}
    us = lateness_s * 1e6
    hist, edges = np.histogram(us, bins=[0, 10, 20, 50, 100, 200, 500, 1000, 1e9])
    return {"ticks": int(us.size),
            "lateness_p50_us": float(np.percentile(us, 50)),
            "lateness_p99_us": float(np.percentile(us, 99)),
            "lateness_max_us": float(us.max()),
            "overruns": int((lateness_s > period_s).sum()),
            "lateness_histogram_us": {f"<{int(e) if e < 1e9 else 'inf'}": int(c)
                                      for e, c in zip(edges[1:], hist)}}
