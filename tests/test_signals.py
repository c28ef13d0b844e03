"""SIGINT / SIGTERM during ``servostack run`` (a subprocess): safe stop, results flushed, exit 130 / 143."""
from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest

from conftest import CONFIGS, ROOT

FAST = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0"]


def _run_and_signal(signum: int, config, out, *extra: str) -> tuple[int, str]:
    cmd = [sys.executable, "-m", "stack.cli", "run", str(config), "--trials", "500", "--out", str(out),
           *FAST, *extra]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = []
    try:
        for line in proc.stderr:                     # wait for the first trial line, then signal
            err.append(line)
            if line.startswith("trial 0"):
                proc.send_signal(signum)
                break
        rest_out, rest_err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, "".join(err) + rest_err


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_safely_and_writes_the_results(signum, status, tmp_path):
    out = tmp_path / "out"
    code, err = _run_and_signal(signum, CONFIGS / "paper_simulation.yaml", out)
    assert code == status, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["faults"][0]["code"] == "interrupted"
    assert signal.Signals(signum).name in summary["faults"][0]["detail"]
    assert summary["completed"] is False
    assert 1 <= len(summary["trials"]) < 501
    for trial in summary["trials"]:                  # every trial's time series is complete
        rows = (out / f"trial_{trial['trial']}.csv").read_text().strip().splitlines()
        assert len(rows) == 1 + trial["ticks"]
    assert not (out / "weights.json").exists()       # an interrupted run is a failed run


def test_sigterm_over_can_leaves_the_drives_disabled_at_zero_volts(tmp_path):
    pytest.importorskip("drivers.can")
    from drivers.can.protocol import Command
    out, log = tmp_path / "out", tmp_path / "bus.log"
    code, err = _run_and_signal(signal.SIGTERM, CONFIGS / "virtual.yaml", out, "--can-log", str(log))
    assert code == 143, err
    assert json.loads((out / "summary.json").read_text())["faults"][0]["code"] == "interrupted"
    frames = [line.split()[2] for line in log.read_text().splitlines() if line.strip()]
    ids = [int(f.split("#")[0], 16) for f in frames]
    last_disable = {node: max(i for i, a in enumerate(ids) if a == node << 5 | Command.DISABLE) for node in (1, 2)}
    for node, at in last_disable.items():
        commands = [frames[i] for i, a in enumerate(ids) if a == node << 5 | Command.COMMAND and i > at - 4]
        assert commands and commands[-1].split("#")[1][:4] == "0000"  # 0 V (DacCounts), then DISABLE
        assert not any(a == node << 5 | Command.ENABLE for a in ids[at:])


# the start-up sweep: the child blocks SIGINT/SIGTERM (a signal during the interpreter's own
# start-up reaches no Python code at all), imports the CLI, says READY and calls main(), whose first
# line installs the handlers and unblocks; a signal at each delay after READY lands somewhere in
# start-up (argument parsing, config, driver, JIT load, enable, lead-in) or early in trial 0
# (blocked before the imports: threads they start, e.g. BLAS workers, inherit the mask, so the
# signal can only reach the main thread once main() unblocks it there)
_CHILD = ("import signal, sys; signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGINT, signal.SIGTERM]); "
          "from stack import cli; print('READY', flush=True); sys.exit(cli.main(sys.argv[1:]))")
STARTUP_DELAYS_S = (0.0, 0.02, 0.1, 0.3, 0.8, 1.5)


def _signal_during_startup(signum: int, delay_s: float, out) -> tuple[int, str]:
    import time
    cmd = [sys.executable, "-c", _CHILD, "run", str(CONFIGS / "paper_simulation.yaml"), "--trials", "500",
           "--out", str(out), *FAST]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY"
        time.sleep(delay_s)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_anywhere_in_start_up_is_never_lost(signum, status, tmp_path):
    for delay in STARTUP_DELAYS_S:
        out = tmp_path / f"out-{delay}"
        code, err = _signal_during_startup(signum, delay, out)
        assert code == status, f"delay {delay} s: exit {code}\n{err}"
        assert "Traceback" not in err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["completed"] is False, f"delay {delay} s"
        assert summary["faults"][0]["code"] == "interrupted"
        assert not (out / "weights.json").exists(), f"delay {delay} s: weights written"
