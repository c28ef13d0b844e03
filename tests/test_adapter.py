"""A third-party adapter (examples/servostack-example-adapter), pip-installed into a temporary target,
is found through the ``servostack.drivers`` entry point and runs ``servostack run`` unchanged."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import CONFIGS, ROOT

EXAMPLE = ROOT / "examples" / "servostack-example-adapter"
FAST = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """pip install the example (a copy: the source tree stays clean) into a target dir; its path."""
    work = tmp_path_factory.mktemp("adapter")
    src, target = work / "src", work / "site"
    shutil.copytree(EXAMPLE, src)
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-input",
                           "--disable-pip-version-check", "--target", str(target), str(src)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.skip(f"cannot build the example adapter here (pip: {proc.stderr.strip().splitlines()[-1:]})")
    return target


def servostack(installed, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(installed), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", "stack.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_example_adapter_runs_servostack_unchanged(installed, tmp_path):
    out = tmp_path / "out"
    proc = servostack(installed, "run", str(CONFIGS / "paper_simulation.yaml"), "--driver", "example_loopback",
                      "--trials", "1", "--out", str(out), *FAST)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["driver"] == "example_loopback" and summary["completed"]
    assert [t["trial"] for t in summary["trials"]] == [0, 1]
    assert (out / "weights.json").exists() and (out / "trial_1.csv").exists()


def test_example_adapter_selected_in_yaml_with_options_and_its_drive_fault_mapped(installed, tmp_path):
    config = tmp_path / "loopback.yaml"
    config.write_text(f"extends: {CONFIGS / 'paper_simulation.yaml'}\n"
                      "driver: {name: example_loopback, options: {drive_fault_after_s: 1.5}}\n")
    out = tmp_path / "out"
    proc = servostack(installed, "run", str(config), "--trials", "1", "--out", str(out), *FAST)
    assert proc.returncode == 1, proc.stderr
    fault = json.loads((out / "summary.json").read_text())["faults"][0]
    assert fault["code"] == "over_voltage" and "0x21" in fault["detail"]


def test_example_adapter_bad_option_is_one_line_exit_2(installed, tmp_path):
    proc = servostack(installed, "run", str(CONFIGS / "paper_simulation.yaml"), "--driver", "example_loopback",
                      "--set", "driver.options.inertia_kgm2=[1, -2]", "--out", str(tmp_path / "o"), *FAST)
    assert proc.returncode == 2
    assert "driver.options.inertia_kgm2" in proc.stderr and "Traceback" not in proc.stderr


def test_example_adapter_keeps_the_servo_contract(installed):
    code = ("import sys; from stack.testing.contract import check_servo_contract; "
            "from stack.config import load_config; from drivers.registry import create_driver; "
            f"cfg = load_config({str(CONFIGS / 'paper_simulation.yaml')!r}, []); "
            "check_servo_contract(create_driver('example_loopback', cfg['robot'], {})); print('ok')")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(installed), str(ROOT)])}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
