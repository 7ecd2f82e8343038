"""Bounded input and the one validation (issue 21, items 1 and 2).

Config files are sized, nested and alias-counted before they are parsed; duplicate keys,
``_`` root keys and multi-line ``--set`` values are refused; every route into a run
(load_scenario, Scenario(...), replace, build_diagram, grid points) goes through the same
validation; numpy values are accepted.
"""

import dataclasses
import os
import warnings

import numpy as np
import pytest

from drake_aic.config import RunConfig, Scenario, ScenarioWarning, SensorFault, load_scenario
from drake_aic.config import bounded


def one_line(info) -> str:
    text = str(info.value)
    assert "\n" not in text and len(text) < 400, text
    return text


def refused_file(tmp_path, text, *words, mode="w"):
    path = tmp_path / "c.yaml"
    with open(path, mode) as f:
        f.write(text)
    with pytest.raises(ValueError) as info:
        load_scenario("msd", config_file=str(path))
    message = one_line(info)
    for word in words:
        assert word in message, message
    return message


def test_duplicate_keys_are_refused_at_any_depth(tmp_path):
    refused_file(tmp_path, "run:\n  duration: 2\nrun:\n  seed: 3\n", "'run'", "twice", "line 3")
    refused_file(tmp_path, "run:\n  duration: 2\n  duration: 3\n", "'duration'", "twice")


def test_a_key_in_two_mappings_is_not_a_duplicate(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("aic:\n  tau_inv: 2\nlearning:\n  tau_inv_min: 0.5\n")
    s = load_scenario("msd", config_file=str(path))
    assert s.aic.tau_inv == [2.0]


def test_underscore_root_keys_are_refused(tmp_path):
    refused_file(tmp_path, "_anchors: 1\nrun:\n  duration: 2\n", "'_anchors'", "'_'")


def test_deep_nesting_is_refused_before_it_is_built(tmp_path):
    refused_file(tmp_path, "a: " + "[" * 5000 + "]" * 5000 + "\n", "--config")
    refused_file(tmp_path, "a: " + "[" * (bounded.MAX_DEPTH + 2) + "]" * (bounded.MAX_DEPTH + 2) + "\n", "nests deeper")


def test_alias_bomb_is_refused_without_expanding_it(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 10):  # 9**10 leaves when expanded
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    message = refused_file(tmp_path, "\n".join(lines) + "\n", "expands to more than", "aliases")
    assert len(message) < 300


def test_a_chain_of_aliases_deeper_than_the_limit_is_refused(tmp_path):
    lines = ["a0: &a0 [1]"] + [f"a{i}: &a{i} [*a{i - 1}]" for i in range(1, bounded.MAX_DEPTH + 3)]
    refused_file(tmp_path, "\n".join(lines) + "\n", "nests deeper")


def test_large_and_binary_files_are_refused_before_parsing(tmp_path):
    refused_file(tmp_path, "run: {seed: 1}\n" + "#" * (bounded.MAX_CONFIG_BYTES + 10), "bytes", "at most")
    refused_file(tmp_path, b"\xff\xfe\x00binary", "UTF-8", mode="wb")
    refused_file(tmp_path, "run:\x00 1", "NUL")


def test_a_fifo_is_refused_without_reading_it(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError) as info:  # would block for ever if opened
        load_scenario("msd", config_file=str(fifo))
    assert "not a regular file" in one_line(info)


@pytest.mark.parametrize("bad", [0, 1.5, b"msd", ["msd"]])
def test_paths_that_are_not_paths_are_refused(bad):
    with pytest.raises(ValueError) as info:
        load_scenario("msd", config_file=bad)
    assert "--config" in one_line(info)
    with pytest.raises(ValueError) as info:
        load_scenario(bad)
    assert "scenario" in one_line(info)


def test_load_scenario_none_is_one_line():
    with pytest.raises(ValueError) as info:
        load_scenario(None)
    assert "not a name or a path" in one_line(info)


@pytest.mark.parametrize("item", ["run.duration=2\nrun.seed=3", "run.duration=2\r"])
def test_multi_line_set_values_are_refused(item):
    with pytest.raises(ValueError) as info:
        load_scenario("msd", [item])
    assert "more than one line" in one_line(info)


def test_set_and_grid_alias_bombs_are_refused():
    bomb = "[&a [1,1,1,1,1,1,1,1,1,1], " + ", ".join(
        f"&{c} [" + ", ".join([f"*{p}"] * 10) + "]" for p, c in zip("abcdef", "bcdefg")) + "]"
    with pytest.raises(ValueError) as info:
        load_scenario("msd", [f"aic.kappa_mu={bomb}"])
    assert "expands to more than" in one_line(info)
    from drake_aic.runs.sweep import parse_grid_axis

    with pytest.raises(ValueError) as info:
        parse_grid_axis(f"aic.kappa_mu={bomb[1:-1]}")
    assert "expands to more than" in one_line(info)
    with pytest.raises(ValueError) as info:
        parse_grid_axis("aic.tau_inv=[1,2")
    assert "--grid aic.tau_inv" in one_line(info)


def test_a_huge_value_is_quoted_by_an_excerpt_only():
    with pytest.raises(ValueError) as info:
        load_scenario("msd", changes={"aic.kappa_mu": ["x" * 100_000]})
    assert len(one_line(info)) < 400


# ---------------------------------------------------------------- one validation
@pytest.mark.parametrize("value", [np.float64(2.0), np.float32(2.0), np.int64(2), np.array(2.0)])
def test_numpy_scalars_are_accepted_as_values(value):
    s = load_scenario("msd", changes={"run.duration": value})
    assert s.run.duration == 2.0 and type(s.run.duration) is float
    assert load_scenario("msd").replace({"run.duration": value}).run.duration == 2.0


def test_numpy_arrays_and_ints_are_accepted():
    s = load_scenario("msd", changes={"aic.kappa_mu": np.array([3.0]), "run.seed": np.int32(4)})
    assert s.aic.kappa_mu == [3.0] and s.run.seed == 4 and type(s.run.seed) is int
    s = Scenario(run=RunConfig(duration=np.float64(2.0), seed=np.int64(3)))
    assert type(s.run.duration) is float and type(s.run.seed) is int
    from drake_aic.config import save_scenario

    save_scenario(s, os.devnull)  # numpy values would make the YAML dumper fail


def test_scenario_construction_and_dataclasses_replace_validate():
    with pytest.raises(ValueError) as info:
        Scenario(run=RunConfig(time_step=-1.0))
    assert "run.time_step" in one_line(info)
    s = load_scenario("msd")
    with pytest.raises(ValueError) as info:
        dataclasses.replace(s, run=dataclasses.replace(s.run, duration=0.0))
    assert "run.duration" in one_line(info)


@pytest.mark.parametrize("mutate, field", [
    (lambda s: setattr(s.run, "time_step", -1.0), "run.time_step"),
    (lambda s: setattr(s.faults, "injected", [SensorFault(joints=[5])]), "faults.injected[0].joints"),
    (lambda s: setattr(s.robot, "plant", "ur5"), "robot.plant"),
    (lambda s: setattr(s.run, "duration", "long"), "run.duration"),
])
def test_build_diagram_validates_a_changed_scenario(mutate, field):
    from drake_aic.runs.diagram import build_diagram

    s = load_scenario("msd")
    mutate(s)  # no Drake assertion, IndexError or KeyError: the one validation refuses it
    with pytest.raises(ValueError) as info:
        build_diagram(s, loggers=False)
    assert field in one_line(info)


def test_build_diagram_takes_a_name_and_refuses_other_things():
    from drake_aic.runs.diagram import build_diagram

    assert build_diagram("msd", loggers=False).scenario.robot.plant == "msd"
    with pytest.raises(ValueError) as info:
        build_diagram(3)
    assert "not a Scenario" in one_line(info)


# ------------------------------------------------- contradictions and no-effect settings
def test_the_fault_window_is_checked_only_with_a_monitor():
    # Was refused through the unused faults.window (0.05 s < time_step).
    assert load_scenario("msd", ["run.time_step=0.1", "run.duration=1"]).run.time_step == 0.1
    with pytest.raises(ValueError) as info:
        load_scenario("msd", ["run.time_step=0.1", "run.duration=1", "faults.monitor=true"])
    assert "faults.window" in one_line(info)


def test_monitor_settings_without_a_monitor_warn():
    with pytest.warns(ScenarioWarning, match="faults.threshold"):
        load_scenario("msd", ["faults.threshold=[1, 1]"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scenario("msd", ["faults.threshold=[1, 1]", "faults.monitor=true"])


def test_arm_time_beyond_the_run_warns():
    with pytest.warns(ScenarioWarning, match="faults.arm_time"):
        load_scenario("msd", ["faults.monitor=true", "faults.arm_time=100"])


@pytest.mark.parametrize("overrides, field", [
    (["controller=pid", "run.close_loop=false"], "run.close_loop"),
    (["controller=pd", "run.close_loop=false"], "run.close_loop"),
    (["faults.response=safe_stop", "run.close_loop=false"], "faults.response"),
])
def test_close_loop_false_contradictions_are_refused(overrides, field):
    with pytest.raises(ValueError) as info:
        load_scenario("msd", overrides)
    assert one_line(info).startswith(field)


def test_action_limit_without_the_aic_warns_unless_the_plant_enforces_it():
    with pytest.warns(ScenarioWarning, match="aic.action_limit"):
        load_scenario("msd", ["controller=pid"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scenario("panda", ["controller=pid"])  # the torque limiter clips at the same limits
        load_scenario("msd")
        for arm in ("panda_urdf", "ur10", "twodofs"):  # the arm's stated effort limits, or no action_limit
            for controller in ("pid", "uaic"):
                load_scenario(arm, [f"controller={controller}"])
        load_scenario("panda_urdf", ["controller=mrac"])  # (the MRAC's preset is for 7 joints)
    with pytest.warns(ScenarioWarning, match="aic.action_limit"):
        load_scenario("panda_urdf", ["controller=pid", "aic.action_limit=50"])


def test_overlapping_faults_on_one_channel_are_refused():
    with pytest.raises(ValueError) as info:
        load_scenario("msd", ["faults.injected=[{kind: nan, start: 1, duration: 2}, {kind: stuck, start: 2}]"])
    assert one_line(info).startswith("faults.injected[1]: overlaps faults.injected[0]")
    # back to back, or on the other channel: accepted
    load_scenario("msd", ["faults.injected=[{kind: nan, start: 1, duration: 1}, {kind: stuck, start: 2}]"])
    load_scenario("msd", ["faults.injected=[{kind: nan, start: 1}, {kind: stuck, channel: velocity, start: 1}]"])


# ------------------------------------------------------------------------ grids
def test_stability_grid_points_are_changes_like_set():
    from drake_aic.analysis.stability import grid_points, parse_grid

    grid = parse_grid(["robot.command_delay_steps=0,1", "aic.tau_inv=1,2.5"])
    assert grid["robot.command_delay_steps"] == [0, 1]
    points = grid_points(load_scenario("panda"), grid)
    assert [type(s.robot.command_delay_steps) for _, s in points] == [int] * 4
    for text, word in (("aic.tau_inv=1,1.0", "twice"), ("robot.plant=1", "one plant"), ("run.seed=1.5", "run.seed")):
        with pytest.raises(ValueError) as info:
            grid_points(load_scenario("msd"), parse_grid([text]))
        assert word in one_line(info)


def test_stability_refuses_a_fault_layer_and_an_oversized_grid():
    from drake_aic.analysis.stability import parse_grid, stability_map

    with pytest.raises(ValueError) as info:
        stability_map(load_scenario("msd", ["faults.response=safe_stop"]), {})
    assert one_line(info).startswith("faults: the stability map linearizes the fault-free loop")
    grid = parse_grid(["aic.tau_inv=" + ",".join(str(i) for i in range(1, 301)),
                       "aic.kappa_mu=" + ",".join(str(i) for i in range(1, 301))])
    with pytest.raises(ValueError) as info:  # sized before any of the 90,000 points is built
        stability_map(load_scenario("msd"), grid)
    assert "90,000" in one_line(info) and "--max-runs" in one_line(info)
