"""The sweep runner: typed plans, rows for failed runs, resumable output, a real Dask cluster."""

import contextlib
import json
import os
import pathlib
import socket
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from drake_aic.cli import main
from drake_aic.config import load_scenario
from drake_aic.runs.simulate import simulate
from drake_aic.config import apply
from drake_aic.runs.sweep import grid, run_id, run_sweep

DASK = pathlib.Path(sys.executable).parent / "dask"


def test_grid_is_typed_product_zip_and_seeds():
    base = load_scenario("msd", changes={"run.duration": 0.1})
    points = grid(base, {"aic.tau_inv": [1, 2.5], "robot.msd.mass": [1, 2]})
    assert len(points) == 4
    assert [p.varied["aic.tau_inv"] for p in points] == [[1.0], [1.0], [2.5], [2.5]]
    assert points[1].scenario.robot.msd.mass == 2.0 and points[1].scenario.aic.tau_inv == [1.0]
    zipped = grid(base, {"aic.tau_inv": [1, 2.5], "robot.msd.mass": [1, 2]}, zip_axes=True)
    assert [(p.scenario.aic.tau_inv[0], p.scenario.robot.msd.mass) for p in zipped] == [(1.0, 1.0), (2.5, 2.0)]
    seeded = grid(base, {"aic.tau_inv": [1]}, seeds=3)
    assert [p.scenario.run.seed for p in seeded] == [0, 1, 2]
    assert len({run_id(p.scenario) for p in seeded}) == 3
    with pytest.raises(ValueError, match="--zip"):
        grid(base, {"aic.tau_inv": [1, 2], "aic.kappa_a": [1]}, zip_axes=True)
    with pytest.raises(ValueError, match="tau_inv"):
        grid(base, {"aic.tau_inv": [-1]})
    with pytest.raises(ValueError, match="kappa_x"):
        apply(base, {"aic.kappa_x": 1})


def test_grid_values_are_read_once_as_yaml_at_the_command_line():
    from drake_aic.runs.sweep import parse_grid_axis as _grid_axis

    assert _grid_axis("aic.tau_inv=1,2.5,.inf") == ("aic.tau_inv", [1.0, 2.5, float("inf")])
    assert _grid_axis("task.target=[0.5],[1.0, 2.0]") == ("task.target", [[0.5], [1.0, 2.0]])
    assert _grid_axis("controller=aic,pid") == ("controller", ["aic", "pid"])
    with pytest.raises(ValueError, match="--grid"):
        _grid_axis("aic.tau_inv")


def test_cli_sweep_errors_name_the_field(tmp_path, capsys):
    assert main(["sweep", "msd", "--grid", "kappa_x=1,2", "--out", str(tmp_path)]) == 2
    assert "kappa_x" in capsys.readouterr().err
    assert main(["sweep", "msd", "--grid", "aic.tau_inv=1,2", "--grid", "aic.kappa_a=1", "--zip", "--out", str(tmp_path)]) == 2
    assert "--zip" in capsys.readouterr().err
    assert not (tmp_path / "results.csv").exists()  # nothing ran


def test_run_id_is_the_content_of_the_resolved_scenario():
    base = load_scenario("msd", changes={"run.duration": 0.1})
    assert run_id(base) == run_id(base.replace({"aic.tau_inv": [1.0]}))  # the shipped value: the same run
    assert run_id(base) != run_id(base.replace({"aic.tau_inv": [1.5]}))


def _metrics_match(row, scenario):
    summary = simulate(scenario).summary
    assert ("overshoot_m" in summary) == (scenario.robot.plant == "msd") != ("overshoot_rad" in summary)  # q's unit
    for key in ("mae", "overshoot", "overshoot_m" if scenario.robot.plant == "msd" else "overshoot_rad", "final_error",
                "clipped_steps"):
        assert row[key] == pytest.approx(summary[key], rel=1e-12, abs=0), key


def test_embedded_sweep_records_errors_and_resumes(tmp_path):
    base = load_scenario("msd", changes={"run.duration": 0.6, "aic.action_limit": [float("inf")]})
    points = grid(base, {"aic.kappa_a": [500, 1e7]})  # 1e7 diverges: simulate() ends the run with status diverged
    result = run_sweep(points, str(tmp_path), workers=1, progress=False)
    assert list(result["status"]) == ["complete", "diverged"]
    # The row keeps what the saved samples give (a diverged run's MAE is huge or NaN).
    assert "non-finite" in result["message"][1] and not result["mae"][1] < 1e3
    _metrics_match(result.iloc[0], points[0].scenario)
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert list(table["aic.kappa_a"]) == [500.0, 1e7] and set(table["version_drake_aic"]) == {result["version_drake_aic"][0]}
    csv = pd.read_csv(tmp_path / "results.csv")
    assert list(csv["run_id"]) == list(table["run_id"])
    # A second call runs nothing (no cluster is started); the record files stay as they were.
    record = tmp_path / "runs" / f"{table['run_id'][0]}.json"
    stamp = record.stat().st_mtime_ns
    again = run_sweep(points, str(tmp_path), progress=False)
    assert record.stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(again, result)
    # A lost record is run again, and only that one.
    record.unlink()
    other = tmp_path / "runs" / f"{table['run_id'][1]}.json"
    stamp = other.stat().st_mtime_ns
    run_sweep(points, str(tmp_path), workers=1, progress=False)
    assert record.exists() and other.stat().st_mtime_ns == stamp
    # Another sweep that reaches one of these scenarios reuses its run and names its own fields.
    zipped = grid(base, {"aic.kappa_a": [500], "aic.kappa_mu": [20]}, zip_axes=True)  # kappa_mu 20 is the shipped value
    reused = run_sweep(zipped, str(tmp_path), progress=False)
    assert list(reused["run_id"]) == [table["run_id"][0]] and list(reused["aic.kappa_mu"]) == [20.0]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _cluster(tmp_path):
    """`dask scheduler` and one `dask worker` as subprocesses, stopped by pid afterwards."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    log = open(tmp_path / "cluster.log", "w")
    procs = []
    try:
        procs.append(subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], stdout=log, stderr=log, env=env))
        procs.append(subprocess.Popen([str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard"], stdout=log, stderr=log, env=env))
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def test_cli_sweep_on_a_running_dask_cluster(tmp_path):
    out = tmp_path / "sweep"
    with _cluster(tmp_path) as address:
        code = main(["sweep", "msd", "--set", "run.duration=0.5", "--grid", "aic.tau_inv=1,.inf", "--grid",
                     "controller=aic,pid", "--seeds", "1", "--scheduler", address, "--out", str(out),
                     "--keep", "trajectory"])
    assert code == 0
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["aic.tau_inv"]) == [1.0, 1.0, float("inf"), float("inf")]
    assert list(table["controller"]) == ["aic", "pid", "aic", "pid"]
    assert set(table["status"]) == {"complete"} and set(table["seed"]) == {0}
    base = load_scenario("msd", changes={"run.duration": 0.5})
    first = base.replace({"aic.tau_inv": [1.0]})
    _metrics_match(table.iloc[0], first)
    data = np.load(out / "runs" / f"{table['run_id'][0]}.npz")
    np.testing.assert_array_equal(data["q"], simulate(first).data["q"])
    record = json.loads((out / "runs" / f"{table['run_id'][0]}.json").read_text())
    assert record["scenario"] == first.resolved() and record["varied"] == {"aic.tau_inv": [1.0], "controller": "aic", "run.seed": 0}


def test_a_corrupted_record_is_run_again(tmp_path):
    points = grid(load_scenario("msd", changes={"run.duration": 0.2}), {"aic.tau_inv": [1.0, 2.0]})
    first = run_sweep(points, str(tmp_path), workers=1, progress=False)
    record = tmp_path / "runs" / f"{first['run_id'][0]}.json"
    record.write_text('{"id": "truncat')
    again = run_sweep(points, str(tmp_path), workers=1, progress=False)
    assert json.loads(record.read_text())["id"] == first["run_id"][0]
    pd.testing.assert_frame_equal(again.drop(columns="wall_time"), first.drop(columns="wall_time"))


def test_plans_are_sized_before_they_are_built_and_duplicates_refused():
    base = load_scenario("msd", changes={"run.duration": 0.2})
    with pytest.raises(ValueError, match=r"plan size: 2000 × 1000 is 2,000,000 runs, above --max-runs 10,000"):
        grid(base, {"aic.tau_inv": list(range(1, 2001)), "aic.kappa_mu": list(range(1, 1001))})
    with pytest.raises(ValueError, match=r"1 × 100000000 seeds is 100,000,000 runs"):
        grid(base, {"aic.tau_inv": [1.0]}, seeds=100_000_000)
    assert len(grid(base, {"aic.tau_inv": [1.0, 2.0, 3.0]}, max_runs=3)) == 3
    with pytest.raises(ValueError, match="are the same run"):
        grid(base, {"aic.tau_inv": [1, 1.0]})
    with pytest.raises(ValueError, match="--grid robot.plant: a sweep runs one plant"):
        grid(base, {"robot.plant": ["panda"]})
