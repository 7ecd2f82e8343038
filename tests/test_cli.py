"""The command line: simulate writes the documented files; diagram exports; errors are clear."""

import json
import os
import pathlib
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from drake_aic.analysis import export
from drake_aic.cli import main
from drake_aic.config import load_scenario
from drake_aic.runs.diagram import build_diagram

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_simulate_writes_trajectory_and_summary(tmp_path):
    assert main(["simulate", "msd", "--set", "run.duration=0.5", "--set", "aic.tau_inv=2", "--out", str(tmp_path)]) == 0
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
    assert summary["config"]["aic"]["tau_inv"] == [2.0]
    assert summary["mae"] == pytest.approx(np.mean(np.abs(data["target"] - data["q"])))


def test_bad_value_is_a_clear_error(tmp_path, capsys):
    assert main(["simulate", "msd", "--set", "aic.sigma_o_inv=-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "sigma_o_inv" in err and "0 < precision" in err


def test_config_file_merges_over_shipped_scenario(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("aic:\n  tau_inv: 3\n  kappa_a: [400]\n")
    s = load_scenario("msd", ["aic.kappa_mu=10"], config_file=str(cfg))
    assert s.aic.tau_inv == [3.0] and s.aic.kappa_a == [400.0] and s.aic.kappa_mu == [10.0]
    assert s.aic.sigma_o_inv == [1.4]  # untouched fields keep the shipped values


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


# ----------------------------------------------------------------------
# Every user mistake: one line on stderr, exit code 2, no traceback, nothing simulated
@pytest.fixture
def no_simulation(monkeypatch):
    import drake_aic.runs.simulate

    def refuse(*args, **kwargs):
        raise AssertionError("a user mistake must be refused before any simulation")

    monkeypatch.setattr(drake_aic.runs.simulate, "Simulator", refuse)


def _files(tmp_path):
    (tmp_path / "bad.yaml").write_text("robot.plant: msd\nkappa_mu: [1, 2\n")
    (tmp_path / "list.yaml").write_text("- kappa_mu: 1\n- kappa_a: 2\n")
    (tmp_path / "a_file").write_text("not a folder\n")
    return tmp_path


MISTAKES = [
    # (arguments, words the one line must contain)
    (["simulate", "msd", "--config", "{tmp}/bad.yaml"], ["--config", "bad.yaml", "not valid YAML", "line 3, column 1"]),
    (["simulate", "msd", "--config", "{tmp}/missing.yaml"], ["--config", "missing.yaml", "does not exist"]),
    (["simulate", "msd", "--config", "{tmp}"], ["--config", "is a folder"]),
    (["simulate", "msd", "--config", "{tmp}/list.yaml"], ["--config", "list.yaml", "not a mapping"]),
    (["simulate", "msd", "--set", "aic.kappa_mu=[1, 2"], ["--set aic.kappa_mu", "not a valid YAML value"]),
    (["simulate", "msd", "--set", "kappa_mu"], ["--set", "expected key=value"]),
    (["simulate", "msd", "--set", "robot.msd=3"], ["robot.msd:", "a mapping with the fields", "mass"]),
    (["simulate", "msd", "--set", "robot.msd.mass=abc"], ["robot.msd.mass:", "a number"]),
    (["simulate", "msd", "--set", "robot.msd.spring=3"], ["robot.msd.spring", "unknown field"]),
    (["simulate", "msd", "--set", "kappa_foo=1"], ["kappa_foo", "unknown field"]),
    (["simulate", "msd", "--set", "aic.sigma_o_inv=-1"], ["sigma_o_inv", "0 < precision"]),
    (["simulate", "msd", "--out", "{tmp}/a_file"], ["--out", "a_file", "existing file"]),
    (["simulate", "msd", "--out", "{tmp}/a_file/sub"], ["--out", "cannot write"]),
    (["diagram", "msd", "--max-depth", "-1", "--out", "{tmp}/d.dot"], ["--max-depth", "negative"]),
    (["diagram", "msd", "--out", "{tmp}/d.pdf"], ["--out", ".pdf", "not supported"]),
    (["diagram", "msd", "--out", "{tmp}"], ["--out", "is a folder"]),
    (["simulate", "msd", "--set", "run.duration=1e5"], ["run size", "GiB", "max_log_gib", "--set run.log_period="]),
    # The contradictions that are refused (the README lists them)
    (["simulate", "msd", "--set", "run.duration=1.0005"], ["run.duration:", "whole multiple of time_step"]),
    (["simulate", "msd", "--set", "gains.kp=3"], ["gains.kp:", "controller is 'aic'", "pid, pd or inverse_dynamics"]),
    (["simulate", "msd", "--set", "controller=pd", "--set", "gains.ki=3"], ["gains.ki:", "pd"]),
    (["simulate", "msd", "--set", "robot.plant=panda"], ["robot.plant:", "'panda'", "simulate panda"]),
    (["simulate", "panda", "--set", "learning.learn=[tau, sensory_precision]"], ["learns nothing", "kappa_"]),
    (["simulate", "msd", "--set", "learning.learn=[sensory_precision]"], ["kappa_sigma", "learns nothing"]),
    (["simulate"], ["SCENARIO", "required"]),
    (["simulate", "pandas"], ["scenario", "'pandas'", "msd, panda", "YAML file"]),
    (["stability", "pandas", "--out", "{tmp}/s"], ["scenario", "'pandas'", "msd, panda"]),
]


@pytest.mark.parametrize("argv, words", MISTAKES, ids=[" ".join(m[0][1:4]) for m in MISTAKES])
def test_user_mistake_is_one_line_and_exit_code_2(tmp_path, capsys, no_simulation, argv, words):
    tmp = _files(tmp_path)
    argv = [a.format(tmp=tmp) for a in argv]
    if argv[0] == "simulate" and "--out" not in argv and len(argv) > 2:
        argv += ["--out", str(tmp / "out")]
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], (word, lines[0])


def test_warned_contradictions_run_with_one_warning_line(tmp_path, capsys):
    argv = ["simulate", "msd", "--set", "run.duration=0.01", "--set", "learning.tau_inv_min=3", "--quiet", "--out", str(tmp_path)]
    assert main(argv) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drake-aic: warning: learning.tau_inv_min") and "no effect" in err[0]


def test_internal_error_keeps_its_traceback_and_exit_code_1(tmp_path):
    """A bug is not a user mistake: the traceback is printed and the exit code is 1."""
    code = (
        "import sys, drake_aic.runs.simulate as s\n"
        "def broken(*a, **k): raise RuntimeError('an internal bug')\n"
        "s.simulate = broken\n"
        "from drake_aic.cli import main\n"
        f"sys.exit(main(['simulate', 'msd', '--out', {str(tmp_path)!r}]))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "DRAKE_ALLOW_NETWORK": "none"})
    assert done.returncode == 1
    assert "Traceback" in done.stderr and "RuntimeError: an internal bug" in done.stderr


# ----------------------------------------------------------------------
# Statuses and exit codes
def test_diverged_run_is_saved_with_exit_code_4(tmp_path, capsys):
    assert main(["simulate", "msd", "--set", "aic.kappa_mu=1e6", "--set", "run.duration=1", "--quiet", "--out", str(tmp_path)]) == 4
    summary = json.loads((tmp_path / "summary.json").read_text())
    data = np.load(tmp_path / "trajectory.npz")
    assert summary["status"] == "diverged" and "non-finite" in summary["message"]
    assert data["q"].shape[1] == data["t"].shape[0] == data["belief"].shape[1] < 1001
    assert "run diverged" in capsys.readouterr().err


def _add_stop_check(monkeypatch, check):
    import drake_aic.runs.simulate

    real = drake_aic.runs.simulate.build_diagram

    def build(scenario, **kwargs):
        aic = real(scenario, **kwargs)
        aic.stop_checks.append(check)
        return aic

    monkeypatch.setattr(drake_aic.runs.simulate, "build_diagram", build)


def test_fault_stopped_run_has_exit_code_5(tmp_path, monkeypatch):
    from drake_aic.runs.simulate import StopRequest

    _add_stop_check(monkeypatch, lambda c: StopRequest("fault_stopped", "test stop") if c.get_time() >= 0.05 else None)
    assert main(["simulate", "msd", "--set", "run.duration=1", "--quiet", "--out", str(tmp_path)]) == 5
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "fault_stopped"


def test_ctrl_c_saves_the_run_with_exit_code_130(tmp_path, monkeypatch):
    sent = []

    def press_ctrl_c(context):
        if context.get_time() >= 0.05 and not sent:
            sent.append(os.kill(os.getpid(), signal.SIGINT))
        return None

    _add_stop_check(monkeypatch, press_ctrl_c)
    assert main(["simulate", "msd", "--set", "run.duration=1", "--quiet", "--out", str(tmp_path)]) == 130
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "SIGINT" in summary["message"]
    assert 0.05 <= np.load(tmp_path / "trajectory.npz")["t"][-1] < 0.1


# ----------------------------------------------------------------------
# Output folders: whole files, one run
def test_reused_out_holds_only_the_new_run(tmp_path):
    assert main(["simulate", "msd", "--set", "run.duration=0.2", "--quiet", "--out", str(tmp_path)]) == 0
    assert main(["simulate", "msd", "--set", "run.duration=0.1", "--set", "aic.tau_inv=2", "--quiet", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["config"]["run"]["duration"] == 0.1 and summary["config"]["aic"]["tau_inv"] == [2.0]
    assert np.load(tmp_path / "trajectory.npz")["t"].shape == (101,)
    assert sorted(os.listdir(tmp_path)) == ["scenario.yaml", "summary.json", "trajectory.npz"]


def test_save_interrupted_while_writing_keeps_the_previous_run(tmp_path, monkeypatch):
    """The new run is staged whole before anything in the folder changes: a write that
    fails leaves the previous run whole, and no partial file."""
    assert main(["simulate", "msd", "--set", "run.duration=0.1", "--quiet", "--out", str(tmp_path)]) == 0
    before = {name: (tmp_path / name).read_bytes() for name in os.listdir(tmp_path)}

    def interrupted(file, **arrays):
        file.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", interrupted)
    assert main(["simulate", "msd", "--set", "run.duration=0.2", "--quiet", "--out", str(tmp_path)]) == 130
    assert {name: (tmp_path / name).read_bytes() for name in os.listdir(tmp_path)} == before


def test_demo_writes_one_complete_run(tmp_path, monkeypatch, capsys):
    """The demo's files (with a 0.2 s scenario here), into a folder holding a previous demo."""
    import drake_aic.experiments.panda as panda_experiments

    short = load_scenario("panda", ["run.duration=0.2"])
    monkeypatch.setattr(panda_experiments, "demo_scenario", lambda: short)
    for name in ("summary.json", "panda_diagram.svg", "pick_and_place.png"):
        (tmp_path / name).write_text("the previous demo")
    (tmp_path / "notes.txt").write_text("not a run file")
    monkeypatch.setattr(export.shutil, "which", lambda name: None)  # no Graphviz: .dot only (and faster)

    def plot(run, path):  # the figure's content is not what this test is about (matplotlib is slow)
        # Written into the run's staging folder inside --out, then moved in with the rest.
        assert path.endswith(".png") and os.path.dirname(os.path.dirname(path)) == str(tmp_path)
        with open(path, "wb") as f:
            f.write(b"\x89PNG\r\n\x1a\n")

    import drake_aic.experiments.figures as figures

    monkeypatch.setattr(figures, "plot_pick_and_place", plot)
    assert main(["demo", "--quiet", "--out", str(tmp_path)]) == 0
    assert not (tmp_path / "panda_diagram.svg").exists()  # the previous demo's rendering is gone
    assert (tmp_path / "notes.txt").read_text() == "not a run file"  # other files are left alone
    assert (tmp_path / "pick_and_place.png").read_bytes()[:4] == b"\x89PNG"
    names = sorted(os.listdir(tmp_path))
    assert {"pick_and_place.png", "panda_diagram.dot", "summary.json", "trajectory.npz"} <= set(names)
    assert not [n for n in names if n.startswith(".")], names
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "complete"


def test_simulate_writes_a_meshcat_replay(tmp_path):
    replay = tmp_path / "msd.html"
    code = main(["simulate", "msd", "--set", "run.duration=0.2", "--out", str(tmp_path / "out"), "--html", str(replay)])
    assert code == 0 and replay.stat().st_size > 100_000
    assert (tmp_path / "out" / "summary.json").is_file()


def test_trajectory_npz_names_every_channel(tmp_path):
    """trajectory.npz read with numpy alone (no pickle, no drake-aic): ``channels`` lists the
    signals, ``<signal>.rows`` names each row, and summary.json says so."""
    assert main(["simulate", "msd", "--set", "run.duration=0.05", "--quiet", "--out", str(tmp_path)]) == 0
    f = np.load(tmp_path / "trajectory.npz", allow_pickle=False)
    channels = list(f["channels"])
    assert {"q", "v", "belief", "prediction_errors", "free_energy", "actuation"} <= set(channels)
    assert set(f.files) == {"t", "channels"} | set(channels) | {f"{c}.rows" for c in channels}
    by_name = {}
    for name in channels:
        rows = np.atleast_2d(f[name])
        labels = list(f[f"{name}.rows"])
        assert len(labels) == rows.shape[0] == len(set(labels)), name
        for label, row in zip(labels, rows):
            by_name[(name, label)] = row
    assert list(f["belief.rows"]) == ["joint 1 μ", "joint 1 μ'", "joint 1 μ''"]
    assert list(f["prediction_errors.rows"]) == ["joint 1 ε_o", "joint 1 ε_o'", "joint 1 ε_μ", "joint 1 ε_μ'"]
    np.testing.assert_array_equal(by_name[("belief", "joint 1 μ'")], f["belief"][1])
    np.testing.assert_array_equal(by_name[("free_energy", "free_energy")], f["free_energy"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    described = summary["trajectory"]
    assert described["file"] == "trajectory.npz" and "channels" in described["how_to_read"]
    assert described["signals"]["belief"] == 3 and described["samples"] == len(f["t"])
    keys = list(summary)
    assert keys[:2] == ["status", "message"] and keys.index("trajectory") == keys.index("config") - 1


# ----------------------------------------------------------------------
# One command line: the same arguments mean the same thing in every command
def test_version_is_an_option(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert re.fullmatch(r"drake-aic \S+", capsys.readouterr().out.strip())


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return " ".join(capsys.readouterr().out.split())  # argparse wraps lines


def test_simulate_out_has_a_default_like_demo(tmp_path, monkeypatch, capsys):
    assert "default out/demo" in _help(capsys, "demo")
    assert "default out/SCENARIO" in _help(capsys, "simulate")
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "msd", "--set", "run.duration=0.02", "--quiet"]) == 0
    assert {"summary.json", "trajectory.npz"} <= set(os.listdir(tmp_path / "out" / "msd"))


@pytest.mark.parametrize("command", ["reproduce", "sweep", "stability"])
def test_workers_default_to_one_per_core_everywhere(command, capsys):
    from drake_aic.cli import build_parser

    argv = {"reproduce": ["reproduce", "msd", "--out", "x"], "sweep": ["sweep", "msd", "--grid", "aic.tau_inv=1", "--out", "x"],
            "stability": ["stability", "msd", "--out", "x"]}[command]
    assert build_parser().parse_args(argv).workers is None
    assert "(default: one per core" in _help(capsys, command)


@pytest.mark.parametrize("command", ["simulate", "diagram", "stability", "sweep"])
def test_every_scenario_argument_takes_a_yaml_file(command, tmp_path, capsys):
    """The positional SCENARIO is a shipped name or a YAML file in every command that takes one."""
    yaml_file = str(REPO / "drake_aic" / "scenarios" / "msd.yaml")
    assert "SCENARIO" in _help(capsys, command) and "YAML" in _help(capsys, command)
    out = str(tmp_path / "out")
    argv = {
        "simulate": ["simulate", yaml_file, "--set", "run.duration=0.02", "--quiet", "--out", out],
        "diagram": ["diagram", yaml_file, "--out", str(tmp_path / "d.dot")],
        "stability": ["stability", yaml_file, "--quiet", "--out", out],
        "sweep": ["sweep", yaml_file, "--set", "run.duration=0.02", "--grid", "aic.tau_inv=1", "--workers", "1", "--quiet",
                  "--out", out],
    }[command]
    assert main(argv) == 0, capsys.readouterr().err


def test_reproduce_says_what_each_study_is(capsys):
    text = _help(capsys, "reproduce")
    for study in ("msd:", "panda:", "fidelity:", "tau:", "stability:", "faults:", "robots:", "controllers:", "protocol:"):
        assert study in text, study


@pytest.mark.parametrize("command", ["simulate", "demo", "sweep", "stability"])
def test_quiet_is_everywhere_a_run_prints_progress(command, capsys):
    assert "--quiet" in _help(capsys, command)


def test_bench_quick_duration_is_the_same_in_the_help_and_the_readme(capsys):
    from drake_aic.cli import BENCH_QUICK_MINUTES

    assert BENCH_QUICK_MINUTES in _help(capsys, "bench")
    assert f"--quick: {BENCH_QUICK_MINUTES}" in (REPO / "README.md").read_text()


def test_simulate_prints_two_lines_not_the_summary(tmp_path, capsys):
    assert main(["simulate", "msd", "--set", "run.duration=0.05", "--quiet", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 3, out  # status, metrics, files written
    assert out[0].startswith("complete: simulated 0.05 s")
    assert "MAE" in out[1] and "overshoot" in out[1] and " m)," in out[1]  # the msd's q is in metres
    assert "summary.json" in out[1] and "{" not in "".join(out)


def test_meshcat_prints_its_url_once_and_a_replay_none(tmp_path, capfd):
    assert main(["simulate", "msd", "--set", "run.duration=0.05", "--quiet", "--out", str(tmp_path / "a"),
                 "--html", str(tmp_path / "a.html")]) == 0
    err = capfd.readouterr().err
    assert "Meshcat" not in err and "localhost" not in err, err  # a replay's server dies with the run
    assert main(["simulate", "msd", "--set", "run.duration=0.05", "--quiet", "--out", str(tmp_path / "b"),
                 "--meshcat", "--fast"]) == 0
    err = capfd.readouterr().err
    assert err.count("http://localhost:") == 1 and "listening" not in err, err


def test_a_resumed_sweep_says_what_it_reused_and_what_it_ran(tmp_path, capsys):
    argv = ["sweep", "msd", "--set", "run.duration=0.02", "--grid", "aic.tau_inv=1,2", "--workers", "1", "--quiet",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    assert "2 runs (2 complete): 0 reused from" in capsys.readouterr().out
    assert main(argv[:4] + ["--grid", "aic.tau_inv=1,2,3"] + argv[6:]) == 0
    out = capsys.readouterr().out
    assert "3 runs (3 complete): 2 reused from" in out and ", 1 ran;" in out, out


def test_stability_with_one_axis_says_why_there_is_no_heatmap(tmp_path, capsys):
    assert main(["stability", "msd", "--grid", "aic.tau_inv=1,2", "--quiet", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "no heatmap: it needs two --grid axes" in out and "1 was given" in out
    assert not list(tmp_path.glob("*.png")) and (tmp_path / "stability.csv").is_file()


def test_the_default_diagram_shows_the_roles_as_titled_blocks_and_full_depth_stays():
    """At the default depth the estimator, controller and learner are one block each, titled
    by their class name (no module path), with their ports; --max-depth shows their insides."""
    diagram = build_diagram(load_scenario("panda"), loggers=False).diagram
    text = export.diagram_dot(diagram)
    assert "<B>FastEstimator</B>" in text and "<B>TorqueLimiter</B>" in text
    assert not re.search(r"<B>[\w.]*\.\w+", text), "a block is titled by its module path"
    assert "Core" not in text and "Selector" not in text  # the roles' insides
    deep = export.diagram_dot(diagram, max_depth=3)
    assert "_EstimatorCore" in deep or "EstimatorCore" in deep


def test_no_warning_names_a_field_the_user_did_not_set(tmp_path, capsys):
    """aic.tau_inv=0 (the pure filter the README documents) and a precision outside the default
    bounds, with nothing learned: the bounds were never set, so nothing warns about them."""
    for setting in ("aic.tau_inv=0", "aic.sigma_o_inv=500"):
        argv = ["simulate", "msd", "--set", "run.duration=0.01", "--set", setting, "--quiet", "--out", str(tmp_path)]
        assert main(argv) == 0
        assert "warning" not in capsys.readouterr().err, setting
