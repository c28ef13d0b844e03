"""``servostack run`` on the real comedi_test device with the loopback fixture, as OS processes.

* the paper's trials (configs/comedi_test.yaml = configs/paper_simulation.yaml with the D/A on
  /dev/comedi0) complete, with RMS errors equal to ``--driver sim`` within the 16-bit quantisation
  bound of docs/comedi.md (LSB / kp_j per joint), and every tick's read-back within one LSB;
* a missing device exits 3; the device detached mid-run (``comedi_config -r``) faults the run
  (bus fault, exit 1, results written) and the device is attached again afterwards.
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from drivers.comedi.lib import load
from stack.config import load_config

from .conftest import CONFIG, DEVICE, attach, detach

pytestmark = pytest.mark.comedi

RUN_S = 1800.0
LSB = 20.0 / 0xFFFF
ZERO_CODE = 32768


def run(servostack: list[str], out: Path, *extra: str, timeout: float = RUN_S) -> subprocess.CompletedProcess:
    device = [] if "sim" in extra else ["--set", f"driver.options.device={DEVICE}"]   # sim: no such option
    return subprocess.run([*servostack, "run", str(CONFIG), "--out", str(out), "--set", "output.figures=false",
                           *device, *extra],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def paper_runs(servostack: list[str], tmp_path_factory: pytest.TempPathFactory) -> dict:
    base = tmp_path_factory.mktemp("paper")
    t0 = time.monotonic()
    comedi = run(servostack, base / "comedi")
    t1 = time.monotonic()
    sim = run(servostack, base / "sim", "--driver", "sim")
    t2 = time.monotonic()
    assert comedi.returncode == 0, comedi.stdout + comedi.stderr
    assert sim.returncode == 0, sim.stdout + sim.stderr
    print(f"\npaper trials: comedi {t1 - t0:.1f} s, sim {t2 - t1:.1f} s wall\n{comedi.stdout}\n{sim.stdout}")
    return {name: json.loads((base / name / "summary.json").read_text()) for name in ("comedi", "sim")}


def test_paper_trials_match_sim_within_the_quantisation_bound(paper_runs: dict) -> None:
    comedi, sim = paper_runs["comedi"], paper_runs["sim"]
    assert comedi["completed"] and comedi["driver"] == "comedi" and sim["driver"] == "sim"
    kp = load_config(CONFIG)["controller"]["pid"]["kp"]
    bound = [LSB / k for k in kp]
    assert len(comedi["trials"]) == len(sim["trials"]) == 5
    for c, s in zip(comedi["trials"], sim["trials"]):
        diff = [abs(a - b) for a, b in zip(c["rms_position_error_deg"], s["rms_position_error_deg"])]
        print(f"trial {c['trial']}: rms comedi {c['rms_position_error_deg']} sim {s['rms_position_error_deg']} "
              f"|diff| {diff} bound {bound}; {c['driver_stats']}")
        assert c["ticks"] == s["ticks"] and c["faults"] == []
        for j in range(2):
            assert diff[j] <= bound[j], (c["trial"], j, diff, bound)


def test_every_tick_reads_back_within_one_lsb(paper_runs: dict) -> None:
    for trial in paper_runs["comedi"]["trials"]:
        stats = trial["driver_stats"]
        # every tick was read back and checked (trial 0's figure also counts the lead-in's ticks)
        assert stats["loopback_ticks"] >= trial["ticks"] > 0
        assert stats["readback_max_error_lsb"] <= 1.0, stats


def test_paper_config_with_counters_on_comedi_test_exits_3(servostack: list[str], tmp_path: Path) -> None:
    done = subprocess.run([*servostack, "run", str(CONFIG.parent / "paper_simulation.yaml"), "--driver", "comedi",
                           "--set", f"driver.options.device={DEVICE}", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 3, done.stderr
    assert "no counter subdevice" in done.stderr and "loopback_fixture" in done.stderr


def test_missing_device_exits_3(servostack: list[str], tmp_path: Path) -> None:
    done = subprocess.run([*servostack, "run", str(CONFIG), "--set", "driver.options.device=/dev/comedi5",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 3, done.stderr
    assert "/dev/comedi5 cannot be opened" in done.stderr


def test_device_detached_mid_run_faults_the_run(servostack: list[str], tmp_path: Path) -> None:
    lib = load()
    watch = lib.open(DEVICE)
    process = subprocess.Popen([*servostack, "run", str(CONFIG), "--out", str(tmp_path), "--trials", "20",
                                "--set", f"driver.options.device={DEVICE}", "--set", "output.figures=false",
                                "--set", "output.timeseries=false"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 600
        while lib.data_read(watch, 0, 0, 0, 0) in (0, ZERO_CODE):    # not yet driving the D/A
            assert process.poll() is None and time.monotonic() < deadline, process.stdout.read()
            time.sleep(0.2)
        detach()
        output, _ = process.communicate(timeout=600)
        assert process.returncode == 1, output
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert [f["code"] for f in summary["faults"]] == ["bus"], summary["faults"]
        assert "No such device" in summary["faults"][0]["detail"]
    finally:
        if process.poll() is None:
            process.kill()
        lib.close(watch)
        attach()
    check = lib.open(DEVICE)            # attached again: the device answers (and holds 0 V)
    try:
        assert lib.n_subdevices(check) == 2
    finally:
        lib.close(check)
