"""Progress of a run on the terminal: trial k/N, ETA and the last trial's RMS error.

On a terminal (stderr is a TTY) with ``tqdm`` installed (the ``progress`` extra) a bar is drawn
and the runner's messages are written above it.  Otherwise - a pipe, a CI log, no tqdm - every
trial is one plain line (``[k/N] trial ... ETA 3.1 s``): nothing that needs a terminal.

tqdm rather than rich: one pure-Python package with no dependencies, and it only draws the bar;
rich would bring a markup and rendering stack for one line of output.
"""
from __future__ import annotations

import sys
import time
from typing import IO


def _fmt_s(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m} min {s:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


def trial_text(summary: dict) -> str:
    """The one-line account of a trial: RMS error, network share, faults, real-time figures."""
    s = summary
    text = (f"trial {s['trial']} ({'learning' if s['learning'] else 'PD only'}): "
            f"rms error {', '.join(f'{v:.4f}' for v in s['rms_position_error_deg'])} deg, "
            f"nn share {', '.join(f'{v:.2f}' for v in s['nn_effort_share'])}")
    rt = s.get("realtime")
    if rt:
        text += f", lateness p99 {rt['lateness_p99_us']:.1f} µs, {rt['overruns']} overruns"
    if s.get("faults"):
        text += "  FAULT " + "; ".join(f["message"] for f in s["faults"])
    return text


class TrialProgress:
    """``progress(msg)`` for free messages; ``on_trial(done, total, summary)`` after each trial."""

    def __init__(self, stream: IO[str] | None = None, *, bar: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        if bar is None:
            bar = bool(getattr(self.stream, "isatty", lambda: False)())
        self._tqdm = None
        self._want_bar = bar
        self._bar = None
        if bar:
            try:
                from tqdm import tqdm
            except ImportError:
                self._want_bar = False
            else:
                self._tqdm = tqdm

    def __call__(self, msg: str) -> None:
        if self._bar is not None:
            self._bar.write(msg, file=self.stream)
        else:
            print(msg, file=self.stream, flush=True)

    def eta_s(self, done: int, total: int) -> float:
        elapsed = time.perf_counter() - self.t0
        return elapsed / done * (total - done) if done else float("nan")

    def on_trial(self, done: int, total: int, summary: dict) -> None:
        text = trial_text(summary)
        rms = ", ".join(f"{v:.4f}" for v in summary["rms_position_error_deg"])
        if self._want_bar and self._tqdm is not None:
            if self._bar is None:
                self._bar = self._tqdm(total=total, unit="trial", file=self.stream, dynamic_ncols=True,
                                       leave=True)
            self._bar.write(text, file=self.stream)
            self._bar.set_postfix_str(f"last rms {rms} deg", refresh=False)
            self._bar.update(done - self._bar.n)
            return
        eta = "" if done >= total else f", ETA {_fmt_s(self.eta_s(done, total))}"
        print(f"{text}  [{done}/{total}{eta}]", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def realtime_text(summary: dict) -> str:
    """The real-time figures of a ``--realtime`` run (lateness p50/p99/max, overruns), per trial
    and for the whole run; '' for a run in simulated time."""
    run = summary.get("realtime_run")
    if not run:
        return ""
    rows = ["real time: trial  lateness p50 [µs]  p99 [µs]  max [µs]  overruns"]
    for t in summary["trials"]:
        rt = t.get("realtime")
        if rt:
            rows.append(f"           {t['trial']:>5}  {rt['lateness_p50_us']:16.1f}  {rt['lateness_p99_us']:8.1f}  "
                        f"{rt['lateness_max_us']:8.1f}  {rt['overruns']:8d}")
    rows.append(f"           whole run: p99 {run['lateness_p99_us']:.1f} µs, max {run['lateness_max_us']:.1f} µs, "
                f"{run['overruns']} overruns in {run['ticks']} ticks (an overrun: a wake-up more than one "
                "period late)")
    return "\n".join(rows)
