"""SIGKILL at random moments of ``servostack run --trials 20``: the results folder is always wholly
the old run or wholly the new one, and every file in it parses (stack.outdir).

Seeded: half the kills land at a uniformly random time of the whole run (start-up included), half
a random few milliseconds after a random trial's progress line (trials and results writing).
10 kills in the default suite, 60 in the slow tier; both into a fresh and into an existing folder.
"""
from __future__ import annotations

import csv
import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stack.weights import load_weights
from tests.conftest import CONFIGS, ROOT

PAPER = CONFIGS / "paper_simulation.yaml"
TRIALS = 20
SHORT = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
         "--set", "trajectory.period_s=0.1", "--set", "trajectory.amplitude_deg=[2, 2]",
         "--set", "trajectory.feasibility=warn"]       # short saturating runs on purpose
FILES = {"config.yaml", "summary.json", "weights.json"} | {f"trial_{k}.csv" for k in range(TRIALS + 1)}


def command(out: Path, seed: int, trials: int = TRIALS) -> list[str]:
    return [sys.executable, "-m", "stack.cli", "run", str(PAPER), "--trials", str(trials), "--out", str(out),
            *SHORT, "--set", f"controller.network.seed={seed}"]


def complete_run(out: Path, seed: int, trials: int = TRIALS) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(command(out, seed, trials), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return time.perf_counter() - t0


def snapshot(folder: Path) -> dict[str, bytes] | None:
    if not folder.exists():
        return None
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def assert_complete(folder: Path, seed: int, trials: int = TRIALS) -> None:
    """Wholly one run: exactly its files, each parses, all from the run with this seed."""
    names = {p.name for p in folder.iterdir()}
    expected = {"config.yaml", "summary.json", "weights.json"} | {f"trial_{k}.csv" for k in range(trials + 1)}
    assert names == expected, sorted(names ^ expected)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["completed"] and summary["resolved_config"]["controller"]["network"]["seed"] == seed
    assert [t["trial"] for t in summary["trials"]] == list(range(trials + 1))
    for t in summary["trials"]:
        with open(folder / f"trial_{t['trial']}.csv", newline="") as fh:
            rows = list(csv.reader(fh))
        assert rows[0][0] == "t_s" and len(rows) == 1 + t["ticks"]
        assert all(len(r) == len(rows[0]) for r in rows) and float(rows[-1][0]) >= 0
    w = load_weights(folder / "weights.json", shape=[4, 4, 2], bias=False)
    assert w["trials_learned"] == trials
    assert "seed: " + str(seed) in (folder / "config.yaml").read_text()


def kill_at_random(out: Path, seed: int, rng: random.Random, duration: float) -> None:
    proc = subprocess.Popen(command(out, seed), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        if rng.random() < 0.3:                     # anywhere in the run, start-up included
            time.sleep(rng.uniform(0.0, duration * 1.05))
        else:                                      # during the trials, often around the swap at the end
            target = rng.choice([TRIALS, TRIALS, rng.randrange(TRIALS + 1)])
            for line in proc.stderr:
                if line.startswith(f"trial {target} "):
                    break
            time.sleep(rng.uniform(0.0, 0.3))
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
        proc.stderr.close()


def campaign(tmp_path: Path, kills: int, seed: int) -> dict[str, int]:
    rng = random.Random(seed)
    old_seed, new_seed = 1, 2
    outcome = {"fresh: none": 0, "fresh: new": 0, "existing: old": 0, "existing: new": 0}
    old = tmp_path / "old"
    duration = complete_run(old, old_seed)
    assert_complete(old, old_seed)
    for i in range(kills):
        existing = i % 2 == 1
        out = tmp_path / f"run{i}"
        if existing:
            shutil.copytree(old, out)
        before = snapshot(out)
        kill_at_random(out, new_seed, rng, duration)
        after = snapshot(out)
        if after is None:
            assert not existing, "the existing results folder vanished"
            outcome["fresh: none"] += 1
        elif existing and after == before:
            outcome["existing: old"] += 1
        else:
            assert_complete(out, new_seed)
            outcome["fresh: new" if not existing else "existing: new"] += 1
    # the partial directories killed runs left are removed by the next run into the same folder
    partial = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    for name in {n.split(".")[1] for n in partial}:
        complete_run(tmp_path / name, 3, trials=1)
        assert_complete(tmp_path / name, 3, trials=1)
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers
    return outcome


def test_sigkill_leaves_old_or_new_results_never_a_mix(tmp_path):
    outcome = campaign(tmp_path, kills=10, seed=10)
    print(outcome)
    assert sum(outcome.values()) == 10


@pytest.mark.slow
def test_sigkill_campaign_60_kills(tmp_path):
    outcome = campaign(tmp_path, kills=60, seed=60)
    print(outcome)
    assert sum(outcome.values()) == 60
    # the campaign reached both sides of the swap, in both kinds of folder
    assert outcome["existing: old"] and outcome["existing: new"] and outcome["fresh: none"]
