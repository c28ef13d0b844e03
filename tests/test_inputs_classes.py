"""Every class of damaged input of issue 10, one test each: exit 2, at most 3 lines, no traceback,
the key (or argument) the user wrote named in the message - and nothing hangs.

The classes that used to hang (alias bombs, FIFOs, /dev/zero) run in a subprocess with a timeout,
so a regression fails the test instead of hanging the suite.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stack.cli import main
from tests.conftest import CONFIGS, ROOT

PAPER = CONFIGS / "paper_simulation.yaml"
FAST = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
        "--set", "trajectory.period_s=0.1", "--set", "trajectory.amplitude_deg=[2, 2]",
         "--set", "trajectory.feasibility=warn"]       # short saturating runs on purpose

# ~250 bytes that expand to 9^7 = 4.8 million strings
BOMB = ("a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n"
        "b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
        "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\n"
        "d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
        "e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\n"
        "f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n")
BOMB_VALUE = "[*f, *f, *f, *f, *f, *f, *f, *f, *f]"


def assert_bad_input(status: int, output: str, key: str) -> None:
    lines = [line for line in output.splitlines() if line.strip()]
    assert status == 2, output
    assert 1 <= len(lines) <= 3, output
    assert "Traceback" not in output and "internal error" not in output, output
    assert key in output, (key, output)


def in_process(capsys, *argv: str) -> tuple[int, str]:
    status = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return status, cap.out + cap.err


def subprocess_cli(*argv: str, timeout: float = 120) -> tuple[int, str]:
    """``servostack ARGV`` in its own process; a hang is a failure (TimeoutExpired), not a hung suite."""
    proc = subprocess.run([sys.executable, "-m", "stack.cli", *map(str, argv)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    return proc.returncode, proc.stdout + proc.stderr


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ inputs that used to hang


@pytest.mark.parametrize("where, key", [
    ("name: {v}\n", "name"),
    ("trajectory: {{amplitude_deg: [{v}, 1]}}\n", "trajectory.amplitude_deg[0]"),
    ("robot: {{joints: {v}}}\n", "robot.joints"),
])
@pytest.mark.parametrize("command", ["check", "run"])
def test_alias_bomb_is_refused_without_hanging(tmp_path, where, key, command):
    cfg = write(tmp_path, f"extends: {PAPER}\n" + BOMB + where.format(v=BOMB_VALUE))
    extra = ["--out", tmp_path / "out"] if command == "run" else []
    status, out = subprocess_cli(command, cfg, *extra)
    assert_bad_input(status, out, key)
    assert "aliases" in out
    assert not (tmp_path / "out").exists()


def test_fifo_as_config_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "config.yaml"
    os.mkfifo(fifo)
    status, out = subprocess_cli("check", fifo)
    assert_bad_input(status, out, "config")
    assert "FIFO" in out


def test_fifo_as_weights_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "weights.json"
    os.mkfifo(fifo)
    status, out = subprocess_cli("run", PAPER, "--weights", fifo, "--out", tmp_path / "out", *FAST)
    assert_bad_input(status, out, "--weights")
    assert "FIFO" in out and not (tmp_path / "out").exists()


def test_dev_zero_as_config_is_refused(tmp_path):
    status, out = subprocess_cli("check", "/dev/zero")
    assert_bad_input(status, out, "config")
    assert "device" in out


def test_dev_zero_as_weights_is_refused(tmp_path):
    status, out = subprocess_cli("run", PAPER, "--weights", "/dev/zero", "--out", tmp_path / "out", *FAST)
    assert_bad_input(status, out, "--weights")


# ------------------------------------------------------------------ inputs that used to be "internal error"


@pytest.mark.parametrize("doc", ["nested: " + "[" * 5000 + "]" * 5000 + "\n",
                                 "nested:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 200)) + "  " * 200 + "x: 1\n",
                                 "nested: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n"])
def test_deep_yaml_nesting_is_refused(capsys, tmp_path, doc):
    status, out = in_process(capsys, "check", write(tmp_path, doc))
    assert_bad_input(status, out, "nested")
    assert "deeper than" in out


def test_long_extends_chain_is_refused(capsys, tmp_path):
    for i in range(1200):
        write(tmp_path, f"extends: f{i + 1}.yaml\n", f"f{i}.yaml")
    write(tmp_path, f"extends: {PAPER}\n", "f1200.yaml")
    status, out = in_process(capsys, "check", tmp_path / "f0.yaml")
    assert_bad_input(status, out, "extends")
    assert "chain of more than" in out


@pytest.mark.parametrize("digits", [400, 5000])
def test_huge_integer_in_yaml_is_refused(capsys, tmp_path, digits):
    cfg = write(tmp_path, f"extends: {PAPER}\ntrials: {{count: {'9' * digits}}}\n")
    status, out = in_process(capsys, "check", cfg)
    assert_bad_input(status, out, "trials.count")
    status, out = in_process(capsys, "check", PAPER, "--set", f"controller.network.seed={'7' * digits}")
    assert_bad_input(status, out, "controller.network.seed")


@pytest.fixture(scope="module")
def good_weights(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("good") / "res"
    assert main(["run", str(PAPER), "--trials", "1", "--out", str(out), "--quiet", *FAST]) == 0
    return out / "weights.json"


@pytest.mark.parametrize("digits", [400, 5000])
def test_huge_integer_in_weights_is_refused(capsys, tmp_path, good_weights, digits):
    doc = good_weights.read_text().replace('"trials_learned": 1', f'"trials_learned": {"9" * digits}')
    assert "9" * digits in doc
    weights = write(tmp_path, doc, "w.json")
    status, out = in_process(capsys, "run", PAPER, "--weights", weights, "--out", tmp_path / "out", "--quiet", *FAST)
    assert_bad_input(status, out, "--weights")
    assert not (tmp_path / "out").exists()


def test_nul_byte_in_name_is_refused(capsys, tmp_path):
    status, out = in_process(capsys, "check", write(tmp_path, f'extends: {PAPER}\nname: "a\\0b"\n'))
    assert_bad_input(status, out, "name")
    assert "NUL" in out
    status, out = in_process(capsys, "check", PAPER, "--set", 'name="a\\0b"')
    assert_bad_input(status, out, "name")


@pytest.mark.parametrize("argv, key", [
    (["check", "configs/a\x00b.yaml"], "config"),
    (["run", str(PAPER), "--out", "res\x00ults"], "--out"),
    (["run", str(PAPER), "--weights", "w\x00.json"], "--weights"),
    (["run", str(PAPER), "--can-log", "bus\x00.log"], "--can-log"),
])
def test_nul_byte_in_a_path_is_refused(capsys, argv, key):
    status, out = in_process(capsys, *argv)
    assert_bad_input(status, out, key)
    assert "NUL" in out


@pytest.mark.parametrize("argv, key", [
    (["--set", "robot.period_s=1.0e-9"], "robot.period_s"),                 # 7.45 GiB of buffers
    (["--set", "trajectory.period_s=1.0e+300"], "trajectory.period_s"),
    (["--set", "trials.periods_per_trial=1000", "--set", "trajectory.period_s=1000"], "trajectory.period_s"),
])
def test_run_memory_estimate_over_the_cap_is_refused(capsys, tmp_path, argv, key):
    for command in (["check", PAPER], ["run", PAPER, "--out", tmp_path / "out"]):
        status, out = in_process(capsys, *command, *argv)
        assert_bad_input(status, out, key)
        assert "MiB" in out and "cap" in out
    assert not (tmp_path / "out").exists()


def test_realtime_run_memory_estimate_blames_trials(capsys, tmp_path):
    status, out = in_process(capsys, "run", PAPER, "--trials", "1000", "--realtime", "--out", tmp_path / "out",
                             "--set", "trials.periods_per_trial=100")
    assert_bad_input(status, out, "--trials")
    assert "real time" in out and not (tmp_path / "out").exists()


# ------------------------------------------------------------------ inputs that used to be accepted


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", "---\n"])
def test_empty_config_is_refused(capsys, tmp_path, text):
    status, out = in_process(capsys, "check", write(tmp_path, text))
    assert_bad_input(status, out, "config")
    assert "empty" in out


def test_dev_null_config_is_refused(capsys):
    status, out = in_process(capsys, "run", "/dev/null")
    assert_bad_input(status, out, "config")


@pytest.mark.parametrize("doc, key", [
    ("name: a\nname: b\n", "name"),
    ("controller:\n  pid:\n    kp: [1, 1]\n    kp: [2, 2]\n", "controller.pid.kp"),
    ("trials: {count: 1, count: 2}\n", "trials.count"),
])
def test_duplicate_yaml_keys_are_refused(capsys, tmp_path, doc, key):
    status, out = in_process(capsys, "check", write(tmp_path, f"extends: {PAPER}\n" + doc))
    assert_bad_input(status, out, key)
    assert "duplicate key" in out


def test_yaml_1_2_numbers_are_numbers(capsys, tmp_path):
    """``1e-3`` and ``1.0e308`` are floats (YAML 1.2), not strings (YAML 1.1)."""
    from stack.config import load_config
    cfg = load_config(PAPER, ["robot.period_s=1e-3", "safety.weight_norm_max=1.0e308", "controller.network.seed=0x10"])
    assert cfg["robot"]["period_s"] == 0.001 and cfg["safety"]["weight_norm_max"] == 1e308
    assert cfg["controller"]["network"]["seed"] == 16
    status, out = in_process(capsys, "check", PAPER, "--set", "robot.period_s=1e-3")
    assert status == 0, out
    # a YAML 1.1 boolean spelling is a string in 1.2: refused with the key, not read as true
    status, out = in_process(capsys, "check", PAPER, "--set", "controller.network.bias=yes")
    assert_bad_input(status, out, "controller.network.bias")


def test_empty_driver_name_is_refused(capsys, tmp_path):
    status, out = in_process(capsys, "run", PAPER, "--driver", "", "--out", tmp_path / "out")
    assert_bad_input(status, out, "--driver")


@pytest.mark.parametrize("trials", ["1000000000", "1001", "-1"])
def test_trials_bounded_like_trials_count(capsys, tmp_path, trials):
    status, out = in_process(capsys, "run", PAPER, "--trials", trials, "--realtime", "--out", tmp_path / "out")
    assert_bad_input(status, out, "--trials")
    assert "[0, 1000]" in out and not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["../escaped", "/tmp/abs", "a/b", ".hidden", "..", "x" * 101])
def test_name_cannot_escape_the_results_folder(capsys, tmp_path, name):
    status, out = in_process(capsys, "check", PAPER, "--set", f"name={json.dumps(name)}")
    assert_bad_input(status, out, "name")
    status, out = in_process(capsys, "run", PAPER, "--set", f"name={json.dumps(name)}")
    assert_bad_input(status, out, "name")
    assert not (ROOT / "escaped").exists()


@pytest.mark.parametrize("driver, override, key", [
    ("sim", "driver.options.bogus=1", "driver.options.bogus"),
    ("can", "driver.options.feedback_timeout_s=-1", "driver.options.feedback_timeout_s"),
    ("can", "driver.options.bogus=1", "driver.options.bogus"),
])
def test_check_validates_driver_options_like_run(capsys, tmp_path, driver, override, key):
    for argv in (["check", PAPER], ["run", PAPER, "--out", tmp_path / "out"]):
        status, out = in_process(capsys, *argv, "--driver", driver, "--set", override)
        assert_bad_input(status, out, key)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("override, key, not_key", [
    ("robot.period_s=1.0", "robot.period_s", "driver.options.substeps:"),
    ("robot.joints=1", "robot.joints", "driver.options"),
])
def test_robot_errors_are_blamed_on_the_robot_key(capsys, override, key, not_key):
    for driver in ("sim", "can"):
        status, out = in_process(capsys, "check", PAPER, "--driver", driver, "--set", override)
        assert_bad_input(status, out, key)
        assert not_key not in out
    # the user wrote substeps: then it is blamed on substeps
    status, out = in_process(capsys, "check", PAPER, "--set", "robot.period_s=0.01",
                             "--set", "driver.options.substeps=2")
    assert_bad_input(status, out, "driver.options.substeps")


def test_can_log_with_the_sim_driver_blames_can_log(capsys, tmp_path):
    status, out = in_process(capsys, "run", PAPER, "--can-log", tmp_path / "bus.log", "--out", tmp_path / "out")
    assert_bad_input(status, out, "--can-log")
    assert "log_file: unknown key" not in out and not (tmp_path / "out").exists()


def test_robotless_config_is_refused_on_hardware_drivers(capsys, tmp_path):
    hardware = write(tmp_path, "name: bare\ndriver: {name: can, options: {interface: socketcan, channel: can0, "
                               "simulated_drive: false}}\n")
    for argv in (["check", hardware], ["run", hardware, "--out", tmp_path / "out"]):
        status, out = in_process(capsys, *argv)
        assert_bad_input(status, out, "robot")
        assert "not a simulator" in out
    # on a simulator the defaults are fine
    status, out = in_process(capsys, "check", write(tmp_path, "name: bare\n", "sim.yaml"))
    assert status == 0, out
    status, out = in_process(capsys, "check", write(tmp_path, "name: bare\ndriver: {name: can}\n", "virt.yaml"))
    assert status == 0, out


# ------------------------------------------------------------------ --out


@pytest.mark.parametrize("kind", ["file", "dev_null", "symlink", "under_a_file", "foreign_dir"])
def test_bad_out_is_refused_before_the_run(capsys, tmp_path, kind):
    target = {"file": tmp_path / "f", "dev_null": Path("/dev/null"), "symlink": tmp_path / "link",
              "under_a_file": tmp_path / "f" / "sub", "foreign_dir": tmp_path / "home"}[kind]
    (tmp_path / "f").write_text("precious")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "notes.txt").write_text("precious")
    status, out = in_process(capsys, "run", PAPER, "--out", target, *FAST)
    assert_bad_input(status, out, "--out")
    assert {"file": "not a directory", "dev_null": "not a directory", "symlink": "symbolic link",
            "under_a_file": "ot a directory", "foreign_dir": "not a results folder"}[kind] in out, out
    assert "trial" not in out                                   # refused before any trial ran
    assert (tmp_path / "f").read_text() == "precious" and not any((tmp_path / "real").iterdir())
    assert (tmp_path / "home" / "notes.txt").read_text() == "precious"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_read_only_out_is_refused_before_the_run(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    status, out = in_process(capsys, "run", PAPER, "--out", ro / "res", *FAST)
    assert_bad_input(status, out, "--out")
