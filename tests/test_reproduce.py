"""`reproduce --quick` and `demo --quick` run end to end, their reports carry the numbers of
their own runs, and a wheel installed into a fresh venv gives the same numbers."""

import json
import pathlib
import shutil
import subprocess
import sys
import sysconfig

import numpy as np
import pytest

from drake_aic.cli import QUICK_DEMO_SECONDS, main
from drake_aic.config import json_safe, load_scenario
from drake_aic.experiments import panda
from drake_aic.experiments.plans import load_plan
from drake_aic.runs.simulate import simulate

REPO = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    return out


def test_demo_runs_the_plans_learning_rates(demo_quick):
    chosen = load_plan("panda")["chosen"]
    scenario = panda.demo_scenario()
    assert (scenario.learning.kappa_sigma, scenario.learning.kappa_tau) == ([chosen["kappa_sigma"]], [chosen["kappa_tau"]])
    assert scenario.learning.learn == ["tau", "sensory_precision"]
    summary = json.loads((demo_quick / "summary.json").read_text())
    assert summary["config"] == scenario.replace({"run.duration": QUICK_DEMO_SECONDS}).resolved()
    assert summary["mae"] == simulate(scenario.replace({"run.duration": QUICK_DEMO_SECONDS})).summary["mae"]
    assert (demo_quick / "pick_and_place.png").stat().st_size > 0


def test_tuned_pid_of_the_plan_follows_its_rule():
    pid = panda.tuned_scenario("pid3")
    m = panda._mass_diagonal(load_scenario("panda"))
    w = load_plan("panda")["tuned_scales"]["pid3"]
    np.testing.assert_array_equal(pid.gains.kp, 3 * m * w**2)
    np.testing.assert_array_equal(pid.gains.ki, m * w**3)
    with pytest.raises(ValueError, match="tuned controller"):
        panda.tuned_scenario("lqr")


def test_reproduce_msd_quick_reports_its_own_runs(tmp_path):
    assert main(["reproduce", "msd", "--quick", "--workers", "2", "--out", str(tmp_path / "figures")]) == 0
    report = (tmp_path / "msd.md").read_text()
    assert "QUICK MODE" in report
    for name in ("msd_estimation_tau.png", "msd_control_tau.png", "msd_pid_limit.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 0
    # The estimation table's first row is the bias of that quick run, recomputed here.
    plan = load_plan("msd")
    tau = plan["estimation_tau_inv"][0]
    run = simulate(load_scenario("msd", changes={**plan["quick"], "aic.tau_inv": tau, "run.close_loop": False}))
    bias = np.mean(np.abs(run.data["belief"][0] - run.data["q"][0]))
    assert f"| {tau:g} | {bias:.3f} |" in report


@pytest.fixture(scope="module")
def panda_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda")
    assert main(["reproduce", "panda", "--quick", "--workers", "2", "--out", str(out / "results")]) == 0
    return out


def test_reproduce_panda_quick_reports_its_own_runs(panda_quick):
    report = (panda_quick / "results.md").read_text()
    assert "QUICK MODE" in report
    data = json.loads((panda_quick / "results" / panda.RESULTS_JSON).read_text())
    plan = load_plan("panda")
    chosen = data["chosen_learning_rates"]
    assert chosen["kappa_sigma"] in plan["quick"]["kappa_sigma_grid"]
    assert chosen["kappa_tau"] in plan["quick"]["kappa_tau_grid"]
    # The tuning target is the no-update AIC's MAE at the paper's tuning, on the quick run.
    reference = simulate(load_scenario("panda", changes={"run.duration": plan["quick"]["duration"]})).summary["mae"]
    assert data["target_mae"] == reference
    assert f"MAE {reference:.4f} rad" in report
    assert {t["name"] for t in data["tuning"].values()} == {"baseline", "pid", "pd", "pid3", "idc"}
    for name in ("fig6_step_sigma_mu_0.3.png", "pick_and_place.png", "tables_I_II_error.png"):
        assert (panda_quick / "results" / name).stat().st_size > 0


def _fresh_venv_with_the_wheel(tmp_path):
    """Builds the wheel from a copy of the sources, installs it (no dependencies) into a
    fresh venv whose dependencies come from this venv's site-packages (a .pth line, so no
    download and no editable finder of this checkout)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "drake_aic", src / "drake_aic", ignore=shutil.ignore_patterns("__pycache__"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels), str(src)], check=True)
    (wheel,) = wheels.glob("drake_aic-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    (pathlib.Path(site) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True)
    return venv


def test_wheel_in_a_fresh_venv_gives_the_editable_numbers(tmp_path, demo_quick):
    venv = _fresh_venv_with_the_wheel(tmp_path)
    where = subprocess.run([venv / "bin" / "python", "-c", "import drake_aic; print(drake_aic.__file__)"],
                           cwd=tmp_path, check=True, capture_output=True, text=True).stdout
    assert str(venv) in where  # the wheel's copy, not this checkout
    out = tmp_path / "demo"
    subprocess.run([venv / "bin" / "drake-aic", "demo", "--quick", "--out", str(out)], cwd=tmp_path, check=True,
                   capture_output=True)
    wheel_summary = json.loads((out / "summary.json").read_text())
    editable_summary = json.loads((demo_quick / "summary.json").read_text())
    assert wheel_summary == editable_summary
    # reproduce's inputs: the shipped plans and scenarios read from the wheel equal this checkout's.
    show = ("import json; from drake_aic.experiments.plans import load_plan; from drake_aic.config import load_scenario; "
            "from drake_aic.config import json_safe; "
            "print(json.dumps(json_safe([load_plan(p) for p in ('msd', 'panda')] + "
            "[load_scenario(s).resolved() for s in ('msd', 'panda')]), sort_keys=True))")
    shipped = subprocess.run([venv / "bin" / "python", "-c", show], cwd=tmp_path, check=True, capture_output=True,
                             text=True).stdout
    here = [load_plan(p) for p in ("msd", "panda")] + [load_scenario(s).resolved() for s in ("msd", "panda")]
    assert json.loads(shipped) == json.loads(json.dumps(json_safe(here), sort_keys=True))
    # The benchmark's report template is shipped: the wheel re-renders the committed report.
    (tmp_path / "bench").mkdir()
    shutil.copy(REPO / "docs" / "bench" / "bench.json", tmp_path / "bench" / "bench.json")
    subprocess.run([venv / "bin" / "drake-aic", "bench", "--render", str(tmp_path / "bench" / "bench.json"),
                    "--report", str(tmp_path / "benchmarks.md")], cwd=tmp_path, check=True, capture_output=True)
    assert (tmp_path / "benchmarks.md").read_text() == (REPO / "docs" / "benchmarks.md").read_text()


def test_the_panda_plan_replays_to_the_committed_report(monkeypatch, tmp_path):
    """The full plan's control flow (sweep stages, gain searches), fed the runs recorded in
    docs/results/panda_results.json instead of simulating, asks only for runs that file
    holds and renders docs/results.md again (all but the line of run counts and times)."""
    from drake_aic.runs import sweep
    from drake_aic.experiments import panda_report

    from drake_aic.config import apply
    from drake_aic.config.scenario import MOVED, MOVED_INTO_GROUP

    moved = {**MOVED, **MOVED_INTO_GROUP}
    recorded = json.loads((REPO / "docs" / "results" / panda.RESULTS_JSON).read_text())
    base = load_scenario("panda")
    by_id = {}
    for r in recorded["runs"]:
        # A file recorded before the scenario's fields were grouped names them flat
        # (kappa_mu); MOVED is where each went (aic.kappa_mu). Dotted names pass unchanged.
        if "overrides" in r:
            s = load_scenario("panda", [f"{moved.get(k, k)}={v}" for k, _, v in (o.partition("=") for o in r["overrides"])])
        else:
            s = apply(base, {moved.get(k, k): v for k, v in r["changes"].items()})
        by_id[sweep.run_id(s)] = r

    class Recorded:
        address = "docs/results/panda_results.json"

        def __init__(self, *args, **kwargs):
            self.client = type("Client", (), {"scheduler_info": lambda self: {"workers": {"a": 0, "b": 0}}})()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

        def submit(self, scenario, keep=None, measure=None, priority=0):
            r = by_id[sweep.run_id(scenario)]  # KeyError: a run the committed report never made
            metrics = {k: float(v) if v in ("inf", "-inf") else v for k, v in r.items()
                       if k not in ("key", "overrides", "changes", "wall")}
            metrics.update(t_trace=[0.0, scenario.run.duration], err_trace=[1.0, 1.0])
            row = {"status": "complete", "message": "", "wall_time": r["wall"], "metrics": metrics,
                   "summary": {k: metrics[k] for k in panda._SUMMARY}, "data": {} if keep else None}
            return type("Done", (), {"result": lambda self: row})()

    monkeypatch.setattr(sweep, "Runner", Recorded)
    for name in ("plot_step_response", "plot_pick_and_place", "plot_error_traces"):
        monkeypatch.setattr(panda_report, name, lambda *args, **kwargs: None)
    raw = panda.run_all()
    raw["wall"] = recorded["wall_seconds"]
    (tmp_path / "results").mkdir()
    panda_report.write_outputs(raw, str(tmp_path / "results"), str(tmp_path / "results.md"))
    ours = (tmp_path / "results.md").read_text().rstrip("\n").splitlines()
    committed = (REPO / "docs" / "results.md").read_text()
    if "<!-- protocol: begin" in committed:  # reproduce protocol's block (its own test: test_protocol.py), not this report's
        begin, end = committed.index("<!-- protocol: begin"), committed.index("<!-- protocol: end -->")
        committed = committed[:begin] + committed[end + len("<!-- protocol: end -->"):]
    committed = committed.rstrip("\n").splitlines()
    assert len(ours) == len(committed)
    differing = [(a, b) for a, b in zip(ours, committed) if a != b]
    # Only the line of run counts and times may differ (the code before the sweep runner
    # ran one scenario twice under two spellings; a content hash runs it once).
    assert all(" simulations, " in b for _, b in differing), differing
