"""Deadline pacing for real-time runs: wake at k·period, measure honestly how late each wake-up was.

A wake-up sleeps until ``spin_s`` before the deadline and then spins on ``perf_counter`` up to the
deadline.  Three figures per tick, each from its own clock reading:

* **lateness at wake** (``wake_lateness_s``): the time at which ``time.sleep`` returned minus the
  time it was asked to return (deadline − ``spin_s``), taken at wake, *before* any spin.  This is
  the operating system's wake-up latency, the figure that decides whether the spin margin is
  enough; when the previous tick's work already ran past the wake target (no sleep at all), it is
  how late the loop came to the wait.
* **lateness** (``lateness_s``): the time the tick's work started minus its deadline (after the
  spin).  A spin hides a wake-up that is late by less than ``spin_s``, so this one is near zero
  whenever the margin suffices: never quote it alone as the real-time figure.
* **compute** (``compute_s``): from the tick's start (after the wait, so it includes ``read``) to
  the end of its ``write`` (:meth:`DeadlinePacer.done`).

A tick whose work starts more than one period after its deadline is an overrun (that deadline was
missed altogether): the schedule is not shifted (the next deadline stays at (k+1)·period), so
lateness shows it and the loop catches up.  One pacer serves a whole run (its schedule is anchored
once), so the work between two trials shows as lateness instead of silently stretching a period;
``report(since)`` gives the figures of one stretch of ticks.  Every array is preallocated.
"""
from __future__ import annotations

import time

import numpy as np

#: a real-time run whose overruns exceed this fraction of its ticks is reported with a warning
OVERRUN_WARN_FRACTION = 0.001


class DeadlinePacer:
    """Paces a loop at ``period_s``; per-tick figures are kept in preallocated arrays."""

    def __init__(self, period_s: float, capacity: int, spin_s: float = 0.0003) -> None:
        self.period_s = float(period_s)
        self.spin_s = float(spin_s)
        self.lateness_s = np.zeros(capacity)
        self.wake_lateness_s = np.zeros(capacity)
        self.compute_s = np.zeros(capacity)
        self.count = 0
        self._start = 0.0
        self._tick_start = 0.0
        self.started = False

    def start(self) -> None:
        """Anchor the schedule at now (only the first call: later calls keep the schedule)."""
        if not self.started:
            self._start = time.perf_counter()
            self.count = 0
            self.started = True

    def wait(self) -> None:
        """Block until the next deadline; record the lateness at wake and after the spin."""
        deadline = self._start + self.count * self.period_s
        target = deadline - self.spin_s
        now = time.perf_counter()
        wake = now
        if now <= deadline + self.period_s:       # else: an overrun, go on at once and catch up
            remaining = target - now
            if remaining > 0:
                time.sleep(remaining)
                wake = time.perf_counter()        # at wake, before any spin
            while time.perf_counter() < deadline:
                pass
            now = time.perf_counter()
        if self.count < self.lateness_s.shape[0]:
            self.lateness_s[self.count] = now - deadline
            self.wake_lateness_s[self.count] = wake - target
        self._tick_start = now
        self.count += 1

    def done(self) -> None:
        """The tick's work is written: record its compute time (from the wake-up's end)."""
        k = self.count - 1
        if 0 <= k < self.compute_s.shape[0]:
            self.compute_s[k] = time.perf_counter() - self._tick_start

    @property
    def overruns(self) -> int:
        return self.report()["overruns"]

    def report(self, since: int = 0) -> dict:
        """The figures (µs) of the ticks from ``since`` on; see :func:`lateness_figures`."""
        end = min(self.count, self.lateness_s.shape[0])
        return lateness_figures(self.lateness_s[since:end], self.period_s,
                                wake_lateness_s=self.wake_lateness_s[since:end],
                                compute_s=self.compute_s[since:end])


def _percentiles(prefix: str, seconds: np.ndarray) -> dict:
    us = seconds * 1e6
    if us.size == 0:
        return {f"{prefix}_p50_us": 0.0, f"{prefix}_p99_us": 0.0, f"{prefix}_max_us": 0.0}
    return {f"{prefix}_p50_us": float(np.percentile(us, 50)), f"{prefix}_p99_us": float(np.percentile(us, 99)),
            f"{prefix}_max_us": float(us.max())}


def lateness_figures(lateness_s: np.ndarray, period_s: float, *, wake_lateness_s: np.ndarray | None = None,
                     compute_s: np.ndarray | None = None) -> dict:
    """Lateness p50 / p99 / max (µs, after the spin) with a histogram, the overruns (ticks started
    more than one period after their deadline) and their share of the ticks, the warning flag
    (overruns above :data:`OVERRUN_WARN_FRACTION`), and, when given, the lateness at wake and the
    compute time p50 / p99 / max (µs)."""
    out = {"ticks": int(lateness_s.size), **_percentiles("lateness", lateness_s)}
    if lateness_s.size:
        us = lateness_s * 1e6
        hist, edges = np.histogram(us, bins=[0, 10, 20, 50, 100, 200, 500, 1000, 1e9])
        overruns = int((lateness_s > period_s).sum())
    else:
        hist, edges, overruns = np.zeros(8, dtype=int), np.array([0, 10, 20, 50, 100, 200, 500, 1000, 1e9]), 0
    out["overruns"] = overruns
    out["overrun_fraction"] = overruns / lateness_s.size if lateness_s.size else 0.0
    out["overrun_warning"] = out["overrun_fraction"] > OVERRUN_WARN_FRACTION
    out["lateness_histogram_us"] = {f"<{int(e) if e < 1e9 else 'inf'}": int(c) for e, c in zip(edges[1:], hist)}
    if wake_lateness_s is not None:
        out.update(_percentiles("wake_lateness", wake_lateness_s))
    if compute_s is not None:
        out.update(_percentiles("compute", compute_s))
    return out


def realtime_line(figures: dict) -> str:
    """One line for the end of a real-time run: overruns, p99 lateness at wake, compute p99, and a
    WARNING when the overruns exceed :data:`OVERRUN_WARN_FRACTION` of the ticks."""
    line = (f"real time: {figures['ticks']} ticks, overruns {figures['overruns']} "
            f"({100.0 * figures['overrun_fraction']:.3f} %), lateness at wake p99 "
            f"{figures.get('wake_lateness_p99_us', 0.0):.1f} us (max {figures.get('wake_lateness_max_us', 0.0):.1f}), "
            f"after spin p99 {figures['lateness_p99_us']:.1f} us, compute p99 {figures.get('compute_p99_us', 0.0):.1f} us")
    if figures["overrun_warning"]:
        line += (f"  WARNING: overruns above {100.0 * OVERRUN_WARN_FRACTION:g} % of the ticks: "
                 "the figures of this run are not real-time figures")
    return line
