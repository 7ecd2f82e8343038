"""The protocol study (`reproduce protocol`): its statistics, its reading score, and the
quick pipeline end to end through the resumable sweep runner and back from its table."""

import math

import numpy as np
import pandas as pd
import pytest

from drake_aic.cli import main
from drake_aic.experiments import fidelity, protocol
from drake_aic.experiments.protocol_report import held_out


def test_the_schedule_is_typed_scenario_fields():
    from drake_aic.config import load_scenario
    from drake_aic.runs.diagram import build_diagram
    from drake_aic.runs.targets import PANDA_GOALS, initial_position, target_schedule

    shipped = load_scenario("panda")
    assert (shipped.task.segment_length, shipped.task.start) == (6.0, "home")
    np.testing.assert_array_equal(target_schedule(shipped)[0], [0.0, 6.0, 12.0, 18.0, 24.0])
    np.testing.assert_array_equal(initial_position(shipped), shipped.per_joint("robot.initial_position"))
    s = load_scenario("panda", ["task.segment_length=20", "run.duration=100", "task.start=center"])
    times, values = target_schedule(s)
    np.testing.assert_array_equal(times, [0.0, 20.0, 40.0, 60.0, 80.0])
    np.testing.assert_array_equal(values[:, 1], PANDA_GOALS["right"])
    aic = build_diagram(s, loggers=False)
    context = aic.create_context()
    plant = aic.plant_ports.plant
    np.testing.assert_array_equal(plant.GetPositions(plant.GetMyContextFromRoot(context)), PANDA_GOALS["center"])


@pytest.mark.parametrize("changes, message", [
    (["task.segment_length=0"], r"^task\.segment_length: 0\.0 is out of range; allowed: 0 < segment_length < inf \(s\)$"),
    (["task.segment_length=.inf"], r"^task\.segment_length: inf is out of range"),
    (["task.start=left"], r"^task\.start: 'left' is unknown; allowed: \['home', 'center'\]$"),
])
def test_a_bad_schedule_is_one_line_naming_the_dotted_field(changes, message):
    from drake_aic.config import load_scenario

    with pytest.raises(ValueError, match=message):
        load_scenario("panda", changes)


def test_start_at_center_needs_a_center_goal():
    from drake_aic.config import load_scenario

    with pytest.raises(ValueError, match=r"^task\.start: 'center' needs a Center goal"):
        load_scenario("msd", ["task.start=center"])


def test_t_quantile_and_interval():
    # Student's t 0.975-quantiles (tables): 12.706 (1 dof), 2.776 (4), 2.262 (9), 2.045 (29).
    for dof, q in ((1, 12.7062), (4, 2.7764), (9, 2.2622), (29, 2.0452)):
        assert protocol.t_quantile(0.975, dof) == pytest.approx(q, abs=1e-4)
    x = protocol.interval([1.0, 2.0, 3.0, math.nan])
    assert (x["n"], x["mean"]) == (3, 2.0)
    assert x["hi"] - x["mean"] == pytest.approx(4.3027 * 1.0 / math.sqrt(3), rel=1e-4)
    assert math.isnan(protocol.interval([1.0])["lo"])


def _time_base(ratio_of):
    """A time-base table whose MAE is ratio_of(L) × the paper's, for two readings."""
    rows = []
    for L, start in ((6.0, "home"), (20.0, "center")):
        for c in fidelity.cases():
            if c.table not in protocol.PLAN["time_base"]["tables"]:
                continue
            for k, u in enumerate(("none", "learned")):
                value = ratio_of(L) * c.paper[k]
                rows.append({"part": "time_base", "robot": "ideal", "seed": 0, "segment_length": L, "start": start, "table": c.table,
                             "case": c.label, "updates": u, "status": "complete", "mae_mu": value, "mae_q": value})
    return pd.DataFrame(rows)


def test_reading_score_is_zero_for_the_papers_numbers_and_picks_the_closest():
    table = _time_base(lambda L: 1.0 if L == 20.0 else 3.0)
    scores = {(s["segment_length"], s["start"]): s for s in protocol.reading_scores(table)}
    assert scores[(20.0, "center")]["score"] == pytest.approx(0.0)
    assert scores[(20.0, "center")]["consistent"] and not scores[(6.0, "home")]["consistent"]
    assert scores[(6.0, "home")]["score"] == pytest.approx(math.log(3.0))
    assert protocol.best_reading(table) == (20.0, "center")


def test_held_out_choice_is_made_on_the_choose_tables_only():
    rows = []
    for ks, kt, good_on in ((1.0, 0.01, "I"), (3.0, 0.1, "II")):
        for c in fidelity.cases():
            rows.append({"part": "rates", "segment_length": 6.0, "start": "home", "kappa_sigma": ks, "kappa_tau": kt,
                         "table": c.table, "case": c.label, "status": "complete",
                         "mae_mu": 0.01 if c.table == good_on else 0.1})
    splits = {tuple(h["choose"]): h for h in held_out(pd.DataFrame(rows), (6.0, "home"))}
    assert splits[("I",)]["chosen"] == [1.0, 0.01] and splits[("II",)]["chosen"] == [3.0, 0.1]
    assert splits[("I",)]["oracle"] == [3.0, 0.1]  # best on II + III, which the choice never saw


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("protocol") / "protocol"
    assert main(["reproduce", "protocol", "--quick", "--workers", "2", "--out", str(out)]) == 0
    return out


def test_quick_study_writes_its_report_from_its_table(quick):
    report = (quick.parent / "protocol.md").read_text()
    assert "QUICK MODE" in report
    table = pd.read_parquet(quick / "results.parquet")
    assert {"time_base", "robots", "seeds", "noise", "rates", "fixed"} <= set(table.part)
    assert set(table.updates) >= {"none", "learned", "ramp", "fixed", "grid"}
    assert (quick / "sweep" / "runs").is_dir()  # one JSON a run: the resumable sweep's records
    # Re-rendered from the saved table, the report is the same text.
    assert main(["reproduce", "protocol", "--report-only", "--out", str(quick)]) == 0
    assert (quick.parent / "protocol.md").read_text() == report


def test_quick_study_resumes_without_rerunning(quick):
    before = sorted(p.name for p in (quick / "sweep" / "runs").iterdir())
    mtimes = {p.name: p.stat().st_mtime_ns for p in (quick / "sweep" / "runs").iterdir()}
    assert main(["reproduce", "protocol", "--quick", "--workers", "1", "--out", str(quick)]) == 0
    after = {p.name: p.stat().st_mtime_ns for p in (quick / "sweep" / "runs").iterdir()}
    assert sorted(after) == before and after == mtimes  # every run was found on disk


def test_the_ros_gains_are_a_shipped_scenario_equal_to_the_plans_robot():
    """``panda_ros`` (the baseline's ROS per-joint precisions, a named option anyone can load)
    is the panda scenario with the protocol plan's ``ros_gains`` changes, no more."""
    from drake_aic.config import apply, load_scenario
    from drake_aic.experiments.protocol import PLAN

    ros = load_scenario("panda_ros")
    assert ros.resolved() == apply(load_scenario("panda"), PLAN["robots"]["ros_gains"]).resolved()
    assert ros.per_joint("aic.sigma_o_inv")[4:] == pytest.approx([0.15, 0.075, 0.015])


def test_a_stopped_stage_ends_the_study_instead_of_starting_the_next(monkeypatch, tmp_path, capsys):
    """SIGTERM during stage 1 once went on to stage 2 (whose runs depend on stage 1's rows):
    a stage the sweep stopped raises SystemExit with 128 + the signal and names how to resume."""
    import signal

    from drake_aic.experiments import protocol
    from drake_aic.runs import sweep

    def stopped_sweep(points, out_dir, **kwargs):
        result = pd.DataFrame({"run_id": ["a"]})
        result.attrs.update(stopped="interrupted", signal=signal.SIGTERM, planned=len(points))
        return result

    monkeypatch.setattr(sweep, "run_sweep", stopped_sweep)
    from drake_aic.config import load_scenario

    specs = [{"scenario": load_scenario("panda", ["run.duration=0.1"])}]
    with pytest.raises(SystemExit) as info:
        protocol.run_specs(None, specs, str(tmp_path), progress="protocol, stage 1 of 2")
    assert info.value.code == 128 + signal.SIGTERM
    assert "stage 1 of 2: stopped (SIGTERM) with 1 of 1 runs" in capsys.readouterr().err
