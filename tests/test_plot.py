"""``servostack plot``: figures from results folders (one, and a comparison of two), in png, svg
and pdf, opened and checked; any number of joints; a clear line without matplotlib."""
from __future__ import annotations

import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from stack.cli import main

FAST = ["--set", "output.figures=false", "--set", "trials.lead_in_periods=0",
        "--set", "trajectory.period_s=0.5", "--set", "trajectory.amplitude_deg=[5, 4]",
        "--set", "trajectory.feasibility=warn"]       # short saturating runs on purpose
FIGURES = ["fig7_positions", "fig8_velocities", "errors", "fig9_inputs_joint1", "fig10_inputs_joint2",
           "learning_curves"]


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for name, trials, kp in (("pd_gain_a", "2", "[0.6, 0.1]"), ("pd_gain_b", "1", "[0.3, 0.05]")):
        assert main(["run", "paper_simulation", "--trials", trials, "--out", str(root / name), "--quiet",
                     "--set", f"controller.pid.kp={kp}", *FAST]) == 0
    return root / "pd_gain_a", root / "pd_gain_b"


def _open(path: Path) -> None:
    """Open a figure file the way a viewer would and check there is a drawing in it."""
    if path.suffix == ".png":
        import matplotlib.image as mpimg
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
        assert img[..., :3].std() > 0.05                      # not a blank page
    elif path.suffix == ".svg":
        root = ET.parse(path).getroot()
        assert root.tag.endswith("svg")
        assert len([e for e in root.iter() if e.tag.endswith("path")]) > 20
    else:
        data = path.read_bytes()
        assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
        assert b"/Type /Page" in data


def test_plot_compares_two_results_folders_in_png_svg_pdf(two_runs, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    a, b = two_runs
    out = tmp_path / "cmp"
    assert main(["plot", str(a), str(b), "--format", "png,svg,pdf", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    expected = {f"{stem}.{fmt}" for stem in FIGURES for fmt in ("png", "svg", "pdf")}
    assert set(doc["figures"]) == expected
    for name in expected:
        _open(out / name)
    # both folders and their trials are in the comparison (labels in the svg text)
    svg = (out / "fig7_positions.svg").read_text()
    assert "pd_gain_a: trial 2" in svg and "pd_gain_b: trial 1" in svg and "planned" in svg
    assert "pd_gain_a: trial 1" not in svg          # comparing: trial 0 and the last of each


def test_plot_one_folder_with_chosen_trials_writes_into_it(two_runs, capsys):
    pytest.importorskip("matplotlib")
    a, _ = two_runs
    assert main(["plot", str(a), "--trials", "1,last", "--format", "svg"]) == 0
    svg = (a / "errors.svg").read_text()
    assert "trial 1 (learning)" in svg and "trial 2 (learning)" in svg and "trial 0" not in svg


def test_plot_bad_arguments_are_one_line_exit_2(two_runs, tmp_path, capsys):
    a, _ = two_runs
    assert main(["plot", str(tmp_path)]) == 2
    assert main(["plot", str(a), "--format", "gif"]) == 2
    assert main(["plot", str(a), "--trials", "7"]) == 2
    err = capsys.readouterr().err
    assert "no summary.json" in err and "--format" in err and "no trial 7" in err and "Traceback" not in err


def test_one_panel_per_joint_for_three_joints(tmp_path):
    pytest.importorskip("matplotlib")
    from stack.figures import TrialData, draw_trials
    t = np.linspace(0, 1, 50)
    cols = {name: np.sin(np.outer(t, [1, 2, 3])) for name in
            ("theta_d", "theta", "theta_dot_d", "theta_dot", "u_l", "u_n", "u")}
    written = draw_trials(tmp_path, [TrialData("", 0, False, t, cols), TrialData("", 1, True, t, cols)], ["svg"])
    assert "fig11_inputs_joint3.svg" in written
    svg = (tmp_path / "fig7_positions.svg").read_text()
    assert "joint 3 [deg]" in svg


def test_without_matplotlib_plot_says_how_to_get_it(two_runs, monkeypatch, capsys, caplog, tmp_path):
    a, _ = two_runs
    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)         # import matplotlib -> ImportError
    assert main(["plot", str(a), "--out", str(tmp_path)]) == 1
    assert "servostack[plots]" in capsys.readouterr().err
    caplog.set_level("WARNING")
    assert main(["run", "paper_simulation", "--trials", "0", "--out", str(tmp_path / "r"), "--quiet",
                 *FAST, "--set", "output.figures=true"]) == 0
    assert "figures not written" in caplog.text and "servostack[plots]" in caplog.text
