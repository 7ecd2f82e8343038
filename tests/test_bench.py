"""``drake-aic bench --quick``: every figure is in bench.json with a plausible sign and unit,
the report and its plot are written, and ``--check`` follows the targets. No timing or
memory thresholds (a loaded or slow machine must not fail a test): the figures are only
checked for structure, sign and consistency with each other; the goals live in the
benchmark's own targets."""

import json
import math
import os
import pathlib
import shutil

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_aic import AicController
from drake_aic.bench import blocks, targets
from drake_aic.bench.timing import H
from drake_aic.cli import main

REPO = pathlib.Path(__file__).resolve().parents[1]

VARIANTS = ("a_none", "b_drake_pid", "c_aic", "c_aic_linear", "d_aic_learning", "d_aic_learning_reference",
            "d_aic_learning_logged")
RATIOS = ("c_over_b_ratio", "d_over_b_ratio", "d_over_a_ratio", "d_reference_over_d_ratio", "c_linear_over_b_ratio",
          "c_linear_over_c_ratio", "logged_over_d_ratio")
TARGETS = ("d_over_b_ratio", "d_minus_a_us_per_step", "blocks_n7_us_per_tick", "logged_realtime_factor_ratio",
           "logged_over_d_ratio", "wall_linearity_long_over_fresh_ratio", "decimated_rss_slope_mib_per_100s",
           "sweep_speedup_over_ceiling_ratio", "runner_overhead_per_run_s")
MACHINE = ("nproc", "platform", "cpu_model", "python", "numpy", "drake", "date")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    rc = main(["bench", "--quick", "--out", str(out), "--check"])
    with open(out / "bench.json") as f:
        return {"rc": rc, "out": out, "r": json.load(f)}


def get(d: dict, path: str):
    """d["a"]["b"] for path "a.b"; a missing key fails with the whole path."""
    for key in path.split("."):
        assert isinstance(d, dict) and key in d, f"bench.json has no {path}"
        d = d[key]
    return d


def positive_spread(s: dict, what: str) -> None:
    """A timed figure: median, min, max > 0, min ≤ median ≤ max, at least 2 repeats."""
    assert 0 < s["min"] <= s["median"] <= s["max"] < math.inf, what
    assert len(s["values"]) >= 2, what


def test_get_fails_on_a_missing_key():
    with pytest.raises(AssertionError, match="no a.c"):
        get({"a": {"b": 1}}, "a.c")


def test_quick_run_is_marked_and_describes_the_machine(quick):
    r = quick["r"]
    assert r["quick"] is True and "--quick" in r["command"]
    for key in MACHINE:
        assert get(r, f"machine.{key}"), key
    assert r["machine"]["nproc"] == os.cpu_count()
    assert r["bench_wall_s"] > 0


def test_diagram_cost(quick):
    cost = get(quick["r"], "diagram_cost")
    assert cost["simulated_s"] > 0 and cost["time_step_s"] == pytest.approx(1e-3)
    assert cost["pid_gains_source"]
    for name in VARIANTS:
        v = get(cost, f"variants.{name}")
        assert v["build_s"] > 0
        for figure in ("wall_s", "realtime_factor_ratio", "us_per_step"):
            positive_spread(v[figure], f"{name}.{figure}")
        assert 0 < v["simulated_s"] <= cost["simulated_s"]
        assert v["realtime_factor_ratio"]["max"] == pytest.approx(v["simulated_s"] / v["wall_s"]["min"], rel=1e-9)
    assert cost["variants"]["d_aic_learning_logged"]["loggers"] is True
    assert not any(cost["variants"][name]["loggers"] for name in VARIANTS[:-1])
    for name in RATIOS:
        positive_spread(get(cost, name), name)
    # d − a per repeat, in µs per step, from the same walls as the variants.
    d_minus_a = get(cost, "d_minus_a_us_per_step")
    steps = cost["simulated_s"] / cost["time_step_s"]
    walls = zip(cost["variants"]["d_aic_learning"]["wall_s"]["values"], cost["variants"]["a_none"]["wall_s"]["values"])
    assert d_minus_a["values"] == pytest.approx([1e6 * (d - a) / steps for d, a in walls], rel=1e-6)


def test_block_cost(quick):
    cost = get(quick["r"], "block_cost")
    assert cost["ticks"] > 0 and cost["tick_us"] == pytest.approx(1000)
    for n in (1, 7):
        for block in blocks.BLOCKS:
            b = get(cost, f"n{n}.{block}")
            positive_spread(b["raw_us_per_tick"], f"n{n}.{block}")
            assert b["raw_tick_fraction"] == pytest.approx(b["raw_us_per_tick"]["median"] / cost["tick_us"])
            assert b["net_tick_fraction"] == pytest.approx(b["net_us_per_tick"]["median"] / cost["tick_us"])
            assert b["net_tick_fraction"] <= b["raw_tick_fraction"]
            assert b["net_us_per_tick"]["median"] < b["raw_us_per_tick"]["max"]
        assert get(cost, f"n{n}.none.net_us_per_tick.median") == 0
        positive_spread(get(cost, f"three_blocks_over_fused_ratio.n{n}"), f"three blocks / fused, n = {n}")
        positive_spread(get(cost, f"reference_over_fast_ratio.n{n}"), f"reference / fast, n = {n}")


def test_uaic_block_cost(quick):
    """The u-AIC's blocks (fast and reference), the AIC's and the MRAC, per tick, and the report's section."""
    from drake_aic.bench import uaic

    cost = get(quick["r"], "uaic_block_cost")
    for n in uaic.JOINTS:
        for which in uaic.CASES:
            if which == "mrac" and n != 7:
                continue
            positive_spread(get(cost, f"n{n}.{which}.raw_us_per_tick"), f"n{n}.{which}")
        assert get(cost, f"n{n}.none.net_us_per_tick.median") == 0
        positive_spread(get(cost, f"n{n}.uaic_over_aic_ratio"), f"u-AIC / AIC, n = {n}")
        positive_spread(get(cost, f"n{n}.reference_over_fast_ratio"), f"u-AIC reference / fast, n = {n}")
    text = (quick["out"] / "benchmarks.md").read_text()
    assert "### The u-AIC's blocks and the MRAC" in text and "u-AIC, reference blocks" in text


def test_memory(quick):
    mem = get(quick["r"], "memory")
    for key in ("baseline_rss_mib", "full_log_rss_mib", "decimated_rss_mib"):
        assert 0 < mem[key] < math.inf, key
    assert mem["full_log_bytes"] > mem["decimated_log_bytes"] > 0
    growth = mem["growth"]
    t = growth["simulated_s"]
    assert len(t) == 3 and t == sorted(t) and len(set(t)) == 3
    assert all(0 < p < math.inf for p in growth["peak_rss_mib"])
    assert growth["log_bytes"] == sorted(growth["log_bytes"]) and growth["log_bytes"][0] > 0
    assert math.isfinite(growth["rss_slope_mib_per_100s"]) and growth["log_slope_mib_per_100s"] > 0
    beyond = growth["rss_slope_mib_per_100s"] - 2 * growth["log_slope_mib_per_100s"]
    assert growth["rss_slope_beyond_logs_mib_per_100s"] == pytest.approx(beyond)


def test_profile(quick):
    profile = get(quick["r"], "profile")
    units = profile["unit_costs_us"]
    assert len(units) >= 5 and any("callback" in name for name in units)
    for name, cost in units.items():
        if "callback" in name:
            # A difference of two timings (a tick with the empty Python update minus one
            # without): on a loaded machine it can come out below zero, so no sign asserted.
            assert -math.inf < cost["min"] <= cost["median"] <= cost["max"] < math.inf, name
            assert len(cost["values"]) >= 2, name
        else:
            positive_spread(cost, name)
    bp = profile["blocks_profile"]
    assert bp["ticks"] > 0 and bp["profiled_us_per_tick"] > 0
    top = bp["top"]
    assert 5 <= len(top) <= 15
    own = [row["own_us_per_tick"] for row in top]
    assert own == sorted(own, reverse=True) and own[-1] >= 0
    assert 0 < sum(row["own_share"] for row in top) <= 1 + 1e-9
    # Each block's update runs once per tick.
    updates = {row["function"].split(":")[0]: row["calls_per_tick"] for row in top if "_update" in row["function"]}
    assert updates and all(calls == pytest.approx(1.0) for calls in updates.values()), updates


def test_growth(quick):
    g = get(quick["r"], "growth")
    d = g["duration"]
    assert len(d["simulated_s"]) == 3 and d["simulated_s"] == sorted(d["simulated_s"])
    assert quick["r"]["diagram_cost"]["simulated_s"] in d["simulated_s"]
    for w in d["wall_s"]:
        positive_spread(w, "growth.duration.wall_s")
    assert d["slope_s_per_s"] > 0 and math.isfinite(d["intercept_s"])
    assert 0 <= d["max_rel_residual_ratio"] == max(d["rel_residuals_ratio"])
    positive_spread(d["long_over_fresh_ratio"], "growth.duration.long_over_fresh_ratio")
    positive_spread(d["fresh_chain_wall_s"], "growth.duration.fresh_chain_wall_s")
    j = g["joints"]
    assert j["n"] == [1, 7, 21, 63]
    for u in j["us_per_tick"]:
        positive_spread(u, "growth.joints.us_per_tick")
    assert math.isfinite(j["slope_us_per_joint"]) and math.isfinite(j["intercept_us"])
    c = g["closed_loop"]
    assert c["n"] == [1, 7] and len(c["us_per_step"]) == 2
    for u in c["us_per_step"]:
        positive_spread(u, "growth.closed_loop.us_per_step")


def test_sweep(quick):
    sweep = get(quick["r"], "sweep")
    assert sweep["runs"] >= 2 and sweep["cores"] == os.cpu_count()
    assert sweep["one_worker"]["workers"] == 1 and sweep["all_cores"]["workers"] == os.cpu_count()
    for key in ("one_worker", "all_cores"):
        positive_spread(sweep[key]["wall_s"], f"sweep.{key}.wall_s")
        positive_spread(sweep[key]["runs_per_min"], f"sweep.{key}.runs_per_min")
    positive_spread(sweep["speedup_ratio"], "sweep.speedup_ratio")
    ceiling = get(sweep, "machine_ceiling")
    for key in ("alone_wall_s", "side_by_side_wall_s", "ceiling_ratio"):
        positive_spread(ceiling[key], f"sweep.machine_ceiling.{key}")
    fraction = get(sweep, "speedup_over_ceiling_ratio")["values"]
    paired = np.divide(sweep["speedup_ratio"]["values"], ceiling["ceiling_ratio"]["values"])
    assert fraction == pytest.approx(paired.tolist())


def test_runner_overhead(quick):
    runner = get(quick["r"], "runner")
    assert runner["runs"] >= 2 and runner["workers"] == os.cpu_count() and runner["simulated_s"] == pytest.approx(0.1)
    for key in ("cluster_start_s", "sweep_wall_s", "cluster_close_s", "total_wall_s", "sum_run_wall_s"):
        positive_spread(runner[key], f"runner.{key}")
    phases = zip(*(runner[k]["values"] for k in ("cluster_start_s", "sweep_wall_s", "cluster_close_s")))
    assert runner["total_wall_s"]["values"] == pytest.approx([sum(p) for p in phases])
    n, total, sweep, run_sum = (runner["workers"], *(np.array(runner[k]["values"])
                                                   for k in ("total_wall_s", "sweep_wall_s", "sum_run_wall_s")))
    assert runner["overhead_per_run_s"]["values"] == pytest.approx((n * total - run_sum) / runner["runs"])
    assert runner["overhead_per_run_without_startup_s"]["values"] == pytest.approx((n * sweep - run_sum) / runner["runs"])
    assert runner["wall_excess_per_run_s"]["values"] == pytest.approx((total - run_sum / n) / runner["runs"])


def test_lcm_latency(quick):
    """Both loop modes measured against a simulated driver in its own process (tcpq on
    127.0.0.1): counts and latencies consistent with each other (their size is the machine's)."""
    lat = get(quick["r"], "lcm_latency")
    assert set(lat["loops"]) == {"status_driven", "free_running"} and lat["hub"]["count"] > 0
    for r in lat["loops"].values():
        assert r["status"] in ("complete", "fault_stopped") and 0 <= r["answered"] <= r["statuses"]
        assert 0 <= r["missed_share"] <= 1
        if r["answered"]:  # (a client too slow for this machine may stop before its first command)
            assert 0 <= r["p50"] <= r["p99"] <= r["max"] < math.inf


def test_cold_start(quick):
    cold = get(quick["r"], "cold_start")
    for run in ("first", "second"):
        assert cold[run]["import_s"] > 0 and cold[run]["simulate_s"] > 0, run
    total = {run: cold[run]["import_s"] + cold[run]["simulate_s"] for run in ("first", "second")}
    assert cold["first_minus_second_s"] == pytest.approx(total["first"] - total["second"])


def test_targets_and_check_exit_code(quick):
    evaluated = get(quick["r"], "targets")
    assert set(evaluated) == set(TARGETS)
    for name, t in evaluated.items():
        assert {"goal", "measured", "met", "margin"} <= set(t), name
        assert isinstance(t["met"], bool) and math.isfinite(t["measured"])
        assert t["met"] == (t["margin"] >= 0), name
    assert quick["rc"] == (0 if all(t["met"] for t in evaluated.values()) else 1)


def test_missed_target_is_reported_as_missed(quick):
    r = json.loads(json.dumps(quick["r"]))
    r["diagram_cost"]["d_over_b_ratio"]["median"] = 2.5
    r["sweep"]["speedup_over_ceiling_ratio"]["median"] = 0.5
    evaluated = targets.evaluate_targets(r)
    assert not evaluated["d_over_b_ratio"]["met"] and not evaluated["sweep_speedup_over_ceiling_ratio"]["met"]
    r["diagram_cost"]["d_over_b_ratio"]["median"] = 1.2
    assert targets.evaluate_targets(r)["d_over_b_ratio"]["met"]


def test_report_and_plot(quick):
    out = quick["out"]
    report = (out / "benchmarks.md").read_text()
    assert report.startswith("# ") and "--quick" in report and "indicative only" in report
    for name in TARGETS:
        assert name in report, name
    assert "](growth.png)" in report and "## 6. Where the time goes" in report and "## 7. Cold start" in report
    assert "## 8. The sweep runner's overhead" in report and "(c) linear" in report
    with open(out / "growth.png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def _block_states(which: str, n: int, ticks: int) -> np.ndarray:
    """[μ; μ'; μ''; a; Σ_o⁻¹; Σ_o'⁻¹; τ⁻¹] after ``ticks`` ticks of blocks.block_diagram(n, which)."""
    simulator = Simulator(blocks.block_diagram(n, which))
    simulator.Initialize()
    simulator.AdvanceTo(ticks * H)
    root = simulator.get_context()
    if which == "fused":
        (block,) = [s for s in simulator.get_system().GetSystems() if isinstance(s, blocks.FusedReference)]
        return block.GetMyContextFromRoot(root).get_discrete_state(0).CopyToVector()
    (aic,) = [s for s in simulator.get_system().GetSystems() if isinstance(s, AicController)]  # the three blocks
    by_type = {type(s).__name__.split("_")[0]: s for s in aic.GetSystems()}
    groups = [("FreeEnergyEstimator", 0), ("ActiveInferenceController", 0), ("HyperparameterLearner", 0),
              ("HyperparameterLearner", 1)]
    return np.concatenate([by_type[name].GetMyContextFromRoot(root).get_discrete_state(i).CopyToVector()
                           for name, i in groups])


def test_fused_reference_steps_exactly_like_the_three_blocks():
    n, ticks = 3, 300
    three, fused = _block_states("all_reference", n, ticks), _block_states("fused", n, ticks)
    initial = np.concatenate([np.zeros(4 * n), np.ones(3 * n)])
    assert np.all(np.abs(three - initial) > 1e-6)  # every state moved: belief, action, precisions, τ⁻¹
    np.testing.assert_allclose(fused, three, rtol=1e-12, atol=1e-15)


def test_the_committed_report_renders_from_the_committed_bench_json(tmp_path):
    """docs/benchmarks.md is what `drake-aic bench --render` makes of docs/bench/bench.json
    (which may predate items added to the benchmark since: those are left out)."""
    (tmp_path / "bench").mkdir()
    shutil.copy(REPO / "docs" / "bench" / "bench.json", tmp_path / "bench" / "bench.json")
    report = tmp_path / "benchmarks.md"
    assert main(["bench", "--render", str(tmp_path / "bench" / "bench.json"), "--report", str(report)]) == 0
    assert report.read_text() == (REPO / "docs" / "benchmarks.md").read_text()
    assert (tmp_path / "bench" / "growth.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_refuses_measuring_options(tmp_path, capsys):
    assert main(["bench", "--render", str(tmp_path / "missing.json")]) == 2
    assert "no file" in capsys.readouterr().err
    assert main(["bench", "--render", str(REPO / "docs" / "bench" / "bench.json"), "--quick"]) == 2
    assert "only --report" in capsys.readouterr().err


def test_redo_measures_one_item_again_into_the_saved_run(quick, tmp_path, capsys):
    """`bench --redo soak` replaces that item in bench.json (the rest kept as they were) and the
    report says what was measured again, with which command; an unknown item is one line."""
    out = tmp_path / "bench"
    shutil.copytree(quick["out"], out)
    before = json.loads((out / "bench.json").read_text())
    assert main(["bench", "--out", str(out), "--redo", "soak"]) == 0
    after = json.loads((out / "bench.json").read_text())
    assert after["redone"][-1]["items"] == ["soak"]
    assert after["diagram_cost"] == before["diagram_cost"] and after["block_cost"] == before["block_cost"]
    assert after["soak"]["simulated_s"] == before["soak"]["simulated_s"]
    report = (out / "benchmarks.md").read_text()
    assert f"Measured again since: soak, with `drake-aic bench --out {out} --redo soak`" in report
    assert main(["bench", "--out", str(out), "--redo", "soak,nope"]) == 2
    assert "bench --redo: nope is not an item to measure again; allowed: uaic_blocks, memory" in capsys.readouterr().err
