"""Weights that survive: atomic save with metadata, resume, and damaged files / configs refused cleanly."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stack import cli
from stack.errors import WeightsError
from stack.weights import load_weights, save_weights

from conftest import CONFIGS

PAPER = CONFIGS / "paper_simulation.yaml"
FAST = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0"]
SHAPE, BIAS = [4, 4, 2], True          # the paper's 4-4-2 network, with bias


def run(*args: str) -> int:
    return cli.main(["run", str(PAPER), "--quiet", *FAST, *args])


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    assert run("--trials", "1", "--out", str(out)) == 0
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10 ** 6), scale=st.floats(1e-300, 1e300), trials=st.integers(0, 10 ** 6))
def test_save_load_round_trip_is_exact(tmp_path_factory, seed, scale, trials):
    rng = np.random.default_rng(seed)
    W, V = rng.standard_normal((5, 4)) * scale, rng.standard_normal((5, 2)) * scale
    path = tmp_path_factory.mktemp("w") / "w.json"
    save_weights(path, W, V, shape=SHAPE, bias=BIAS, config_hash="abc", trials_learned=trials)
    doc = load_weights(path, shape=SHAPE, bias=BIAS)
    assert np.array_equal(doc["W"], W) and np.array_equal(doc["V"], V)
    assert doc["trials_learned"] == trials and doc["config_hash"] == "abc" and doc["servostack"]
    assert [p.name for p in path.parent.iterdir()] == ["w.json"]      # no temporary left behind


def _damaged(good: dict, text: str) -> dict[str, str | bytes]:
    def edit(**changes) -> str:
        return json.dumps({**good, **changes})
    nan_w = [[float("nan")] * 4] + good["W"][1:]
    return {
        "empty": "",
        "truncated": text[: len(text) // 2],
        "bad_json": text.replace(":", ";", 3),
        "binary": b"\x00\xff\xfe\x89PNG\r\n",
        "not_an_object": "[1, 2, 3]",
        "wrong_format": edit(format="something-else"),
        "wrong_version": edit(version=99),
        "bad_checksum": edit(checksum="0" * 64),
        "altered_weight": edit(W=[[w + 1e-9 for w in row] for row in good["W"]]),
        "nan_weight": edit(W=nan_w).replace("NaN", "NaN"),
        "shape_mismatch": edit(shape=[4, 6, 2]),
        "matrix_shape_mismatch": edit(W=good["W"][:-1]),
        "strings_in_matrix": edit(V=[["a", "b"]] * 5),
        "negative_trials": edit(trials_learned=-3),
        "missing_W": json.dumps({k: v for k, v in good.items() if k != "W"}),
    }


def test_damaged_weights_files_are_refused_with_one_line_exit_2(good_run, tmp_path, capsys):
    text = (good_run / "weights.json").read_text()
    good = json.loads(text)
    for name, content in _damaged(good, text).items():
        path = tmp_path / f"{name}.json"
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        with pytest.raises(WeightsError):
            load_weights(path, shape=SHAPE, bias=BIAS)
        assert run("--trials", "1", "--out", str(tmp_path / f"out_{name}"), "--weights", str(path)) == 2, name
        err = one_line_error(capsys)
        assert "--weights" in err and str(path) in err, (name, err)
    for path in (tmp_path / "missing.json", tmp_path):                # not there; a directory
        assert run("--weights", str(path), "--out", str(tmp_path / "o")) == 2
        one_line_error(capsys)


DAMAGED_CONFIGS = {
    "syntax": "name: x\ntrials: {count: [\n",
    "not_a_mapping": "- 1\n- 2\n",
    "unknown_key": "extends: paper_simulation.yaml\ntrails: {count: 2}\n",
    "wrong_type": "extends: paper_simulation.yaml\ntrials: {count: many}\n",
    "nan_gain": "extends: paper_simulation.yaml\ncontroller: {pid: {kp: [.nan, 0.1]}}\n",
    "inf_limit": "extends: paper_simulation.yaml\nsafety: {weight_norm_max: .inf}\n",
    "wrong_length": "extends: paper_simulation.yaml\ncontroller: {pid: {kv: [1, 2, 3]}}\n",
    "missing_parent": "extends: no_such_file.yaml\n",
    "extends_loop": "extends: extends_loop.yaml\n",
    "budget_out_of_range": "extends: paper_simulation.yaml\nsafety: {nn_budget_fraction: 1.5}\n",
    "unknown_driver": "extends: paper_simulation.yaml\ndriver: {name: no_such_driver}\n",
    "bad_driver_option": "extends: paper_simulation.yaml\ndriver: {name: sim, options: {substeps: -1}}\n",
    "yaml_tag": "extends: paper_simulation.yaml\nname: !!python/object/apply:os.system ['true']\n",
    "binary": "\x00\x01\x02",
}


@pytest.mark.parametrize("name", sorted(DAMAGED_CONFIGS))
def test_damaged_configs_never_give_a_traceback(name, tmp_path, capsys):
    (tmp_path / "paper_simulation.yaml").write_text(f"extends: {PAPER}\n")
    path = tmp_path / f"{name}.yaml"
    path.write_text(DAMAGED_CONFIGS[name])
    status = cli.main(["run", str(path), "--quiet", "--out", str(tmp_path / "out")])
    assert status == 2
    one_line_error(capsys)
    assert not (tmp_path / "out").exists()


def test_a_failed_run_never_overwrites_the_last_good_weights(good_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert run("--trials", "1", "--out", str(out)) == 0
    before = (out / "weights.json").read_bytes()
    mtime = os.stat(out / "weights.json").st_mtime_ns
    # same directory, a run that faults in its learning trial (a following-error bound it cannot meet)
    assert run("--trials", "1", "--out", str(out), "--set", "safety.following_error.min_deg=[0.5, 0.5]",
               "--set", "safety.following_error.per_speed_s=0") == 1
    assert json.loads((out / "summary.json").read_text())["faults"][0]["code"] == "following_error"
    assert (out / "weights.json").read_bytes() == before and os.stat(out / "weights.json").st_mtime_ns == mtime
    capsys.readouterr()


def test_resume_carries_the_weights_and_the_trials_learned(good_run, tmp_path):
    first = json.loads((good_run / "weights.json").read_text())
    assert first["trials_learned"] == 1
    out = tmp_path / "resumed"
    assert run("--trials", "2", "--out", str(out), "--weights", str(good_run / "weights.json")) == 0
    second = json.loads((out / "weights.json").read_text())
    assert second["trials_learned"] == 3 and second["shape"] == first["shape"]
    assert second["W"] != first["W"]                      # it kept learning from there
    # with no learning trial the resumed weights come back out exactly, and the count is carried
    out0 = tmp_path / "resumed0"
    assert run("--trials", "0", "--out", str(out0), "--weights", str(good_run / "weights.json")) == 0
    same = json.loads((out0 / "weights.json").read_text())
    assert (same["W"], same["V"], same["trials_learned"]) == (first["W"], first["V"], 1)
