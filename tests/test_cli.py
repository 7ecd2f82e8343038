"""The command line: simulate writes the documented files; diagram exports; errors are clear."""

import json
import pathlib

import numpy as np
import pytest

from drake_aic import export
from drake_aic.cli import main
from drake_aic.config import load_scenario
from drake_aic.diagram import build_diagram

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_simulate_writes_trajectory_and_summary(tmp_path):
    assert main(["simulate", "msd", "--set", "duration=0.5", "--set", "tau_inv=2", "--out", str(tmp_path)]) == 0
    data = np.load(tmp_path / "trajectory.npz")
    n, N = 1, 501
    shapes = {
        "t": (N,),
        "q": (n, N),
        "v": (n, N),
        "observation": (2 * n, N),
        "target": (n, N),
        "belief": (3 * n, N),
        "actuation": (n, N),
        "sensory_precision": (2 * n, N),
        "tau_inverse": (n, N),
        "free_energy": (N,),
        "prediction_errors": (4 * n, N),
    }
    for key, shape in shapes.items():
        assert data[key].shape == shape, key
    np.testing.assert_allclose(np.diff(data["t"]), 1e-3, atol=1e-12)
    # Column 0 is the state before the first update: the scenario's initial belief and plant state.
    np.testing.assert_allclose(data["belief"][:, 0], [0.0, -1.5, 0.0])
    np.testing.assert_allclose([data["q"][0, 0], data["v"][0, 0]], [-0.5, -1.0])
    np.testing.assert_allclose(data["tau_inverse"], 2.0)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("mae", "overshoot", "settling_time", "final_error", "clipped_steps", "config"):
        assert key in summary
    assert summary["config"]["tau_inv"] == [2.0]
    assert summary["mae"] == pytest.approx(np.mean(np.abs(data["target"] - data["q"])))


def test_bad_value_is_a_clear_error(tmp_path, capsys):
    assert main(["simulate", "msd", "--set", "sigma_o_inv=-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "sigma_o_inv" in err and "0 < precision" in err


def test_config_file_merges_over_shipped_scenario(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("tau_inv: 3\nkappa_a: [400]\n")
    s = load_scenario("msd", ["kappa_mu=10"], config_file=str(cfg))
    assert s.tau_inv == [3.0] and s.kappa_a == [400.0] and s.kappa_mu == [10.0]
    assert s.sigma_o_inv == [1.4]  # untouched fields keep the shipped values


@pytest.mark.parametrize("plant", ["msd", "panda"])
def test_committed_diagram_matches_builder(plant):
    committed = REPO / "diagrams" / f"{plant}.dot"
    built = export.diagram_dot(build_diagram(load_scenario(plant), loggers=False).diagram)
    assert committed.read_text() == built, f"regenerate with: drake-aic diagram {plant} --out diagrams/{plant}.svg"


def test_diagram_wiring_shows_the_three_blocks():
    text = export.diagram_dot(build_diagram(load_scenario("msd"), loggers=False).diagram)
    for name in ("name=plant", "name=estimator", "name=controller", "name=learner", "name=sensor", "name=target"):
        assert name in text
    for port in ("belief", "prediction_errors", "free_energy", "sensory_precision", "tau_inverse", "equivalent_pid_gains"):
        assert f">{port}<" in text


def test_diagram_without_graphviz_names_the_package(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(export.shutil, "which", lambda name: None)
    assert main(["diagram", "msd", "--out", str(tmp_path / "d.svg")]) == 3
    assert (tmp_path / "d.dot").exists() and not (tmp_path / "d.svg").exists()
    assert "graphviz" in capsys.readouterr().err


def test_diagram_dot_is_deterministic():
    a = export.diagram_dot(build_diagram(load_scenario("msd"), loggers=False).diagram)
    b = export.diagram_dot(build_diagram(load_scenario("msd"), loggers=False).diagram)
    assert a == b


def test_simulate_writes_a_meshcat_replay(tmp_path):
    replay = tmp_path / "msd.html"
    code = main(["simulate", "msd", "--set", "duration=0.2", "--out", str(tmp_path / "out"), "--html", str(replay)])
    assert code == 0 and replay.stat().st_size > 100_000
    assert (tmp_path / "out" / "summary.json").is_file()
