"""Scenario configuration: what is accepted, and what is refused with a clear message.

A bad value must raise ValueError whose message names the field and states
the allowed range (the contract in drake_aic/config.py's docstring).
"""

import math

import numpy as np
import re

import pytest

from drake_aic.config.scenario import MOVED
from drake_aic.config import PLANTS, LearningParams, Scenario, ScenarioWarning, load_scenario, scenario_from_dict, validate


def refused(overrides, plant_name="msd"):
    with pytest.raises(ValueError) as info:
        load_scenario(plant_name, overrides)
    return str(info.value)


# ----------------------------------------------------------------------
# Refused, with the field and its allowed range in the message
@pytest.mark.parametrize(
    "overrides, field, allowed",
    [
        (["aic.sigma_o_inv=-1"], "aic.sigma_o_inv", "0 < precision < inf"),
        (["aic.sigma_o_prime_inv=0"], "aic.sigma_o_prime_inv", "0 < precision < inf"),
        (["aic.sigma_mu_inv=-0.5"], "aic.sigma_mu_inv", "0 < precision < inf"),
        (["aic.sigma_mu_prime_inv=[-2]"], "aic.sigma_mu_prime_inv", "0 < precision < inf"),
        (["learning.precision_min=-1"], "learning.precision_min", "0 < precision_min"),
        (["learning.precision_max=0.001"], "learning.precision_max", "precision_min < precision_max"),
        (["aic.kappa_a=-1"], "aic.kappa_a", "0 <= value < inf"),
        (["aic.kappa_mu=-0.1"], "aic.kappa_mu", "0 <= value < inf"),
        (["learning.kappa_sigma=-2"], "learning.kappa_sigma", "0 <= value < inf"),
        (["learning.kappa_tau=-3"], "learning.kappa_tau", "0 <= value < inf"),
        (["aic.tau_inv=-1"], "aic.tau_inv", "0 <= tau_inv <= .inf"),
        (["learning.tau_inv_min=0"], "learning.tau_inv_min", "0 < tau_inv_min"),
        (["aic.action_limit=0"], "aic.action_limit", "0 < action_limit"),
        (["sensor.noise_std=-0.1"], "sensor.noise_std", "0 <= noise_std"),
        (["run.time_step=0"], "run.time_step", "0 < time_step <= 0.1"),
        (["robot.msd.mass=0"], "robot.msd.mass", "0 < mass < inf"),
        (["run.log_period=-0.01"], "run.log_period", "a whole multiple of time_step"),
        (["run.log_period=0.0015"], "run.log_period", "a whole multiple of time_step"),
        (["run.log_period=0.0005"], "run.log_period", "a whole multiple of time_step"),
        (["run.log_period=100"], "run.log_period", "at most duration"),
    ],
)
def test_out_of_range_value_names_field_and_range(overrides, field, allowed):
    message = refused(overrides)
    assert message.startswith(f"{field}:"), message
    assert allowed in message, message
    assert "allowed" in message


def test_tau_below_min_refused_only_while_learning_tau():
    message = refused(["learning.learn=[tau]", "learning.kappa_tau=1", "aic.tau_inv=0.1"])  # tau_inv_min is 0.5 in msd.yaml
    assert message.startswith("aic.tau_inv:")
    assert "tau_inv_min <= tau_inv" in message and "learn" in message
    # A fixed τ⁻¹ below tau_inv_min is fine: the bound only constrains learning. It is
    # not worth a warning about tau_inv_min when the user did not set tau_inv_min ...
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        s = load_scenario("msd", ["aic.tau_inv=0.1"])
    assert s.per_joint("aic.tau_inv").tolist() == [0.1]
    # ... and it is when they did.
    with pytest.warns(ScenarioWarning, match="tau_inv_min.*no effect"):
        load_scenario("msd", ["aic.tau_inv=0.1", "learning.tau_inv_min=0.3"])
    assert s.learning.learn == []
    # At the bound, learning is allowed.
    assert load_scenario("msd", ["learning.learn=[tau]", "learning.kappa_tau=1", "aic.tau_inv=0.5"]).learning.learn == ["tau"]


def test_learned_precision_must_start_inside_its_bounds():
    message = refused(["learning.learn=[sensory_precision]", "learning.kappa_sigma=1", "aic.sigma_o_inv=200"])
    assert message.startswith("aic.sigma_o_inv:")
    assert "precision_min" in message and "precision_max" in message


@pytest.mark.parametrize(
    "overrides, plant_name, field, expected",
    [
        (["aic.kappa_mu=[1, 2]"], "msd", "aic.kappa_mu", "expected 1 value or 1"),
        (["aic.kappa_mu=[1, 2]"], "panda", "aic.kappa_mu", "expected 1 value or 7"),
        (["aic.sigma_o_inv=[1, 1, 1, 1, 1, 1, 1, 1]"], "panda", "aic.sigma_o_inv", "expected 1 value or 7"),
        (["task.target=[]"], "msd", "task.target", "expected 1 value or 1"),
    ],
)
def test_wrong_list_length(overrides, plant_name, field, expected):
    message = refused(overrides, plant_name)
    assert message.startswith(f"{field}:"), message
    assert expected in message and "one per joint" in message


@pytest.mark.parametrize("field", ["aic.sigma_mu_inv", "aic.tau_inv", "aic.kappa_mu", "sensor.noise_std", "task.target"])
def test_nan_refused_naming_the_field(field):
    message = refused([f"{field}=.nan"])
    assert message.startswith(f"{field}:"), message
    assert "NaN" in message or "nan" in message


@pytest.mark.parametrize(
    "field, allowed",
    [
        ("aic.sigma_mu_inv", "0 < precision < inf"),
        ("aic.kappa_mu", "0 <= value < inf"),
        ("aic.tau_inv", "0 <= tau_inv <= .inf"),
    ],
)
def test_nan_message_gives_the_allowed_range(field, allowed):
    """The config contract: the message names the field AND the allowed range.
    (time_step=.nan does; per-joint list fields say only "NaN is not allowed".)"""
    assert "0 < time_step <= 0.1" in refused(["run.time_step=.nan"])
    message = refused([f"{field}=.nan"])
    assert allowed in message, message


def test_unknown_field_refused():
    message = refused(["kappa_foo=1"])
    assert "kappa_foo" in message
    message = refused(["robot.msd.spring=3"])
    assert "spring" in message


def test_unknown_learn_entry_refused():
    message = refused(["learning.learn=[tau, kappa_mu]"])
    assert message.startswith("learning.learn:")
    assert "kappa_mu" in message
    assert "tau" in message and "sensory_precision" in message  # the allowed entries


def test_payload_on_msd_refused():
    message = refused(["robot.payload_mass=1.0"])
    assert message.startswith("robot.payload_mass:")
    assert "panda" in message and "0" in message


@pytest.mark.parametrize(
    "override, field",
    [
        ("run.close_loop=maybe", "close_loop"),
        ("run.seed=1.5", "seed"),
        ("run.duration=abc", "duration"),
        ("aic.kappa_mu=abc", "kappa_mu"),
        ("learning.learn=3", "learn"),
    ],
)
def test_wrong_type_raises_value_error_naming_the_field(override, field):
    """"unknown keys and wrong types are errors" (config.py): a ValueError naming the field."""
    message = refused([override])
    assert field in message, message


# ----------------------------------------------------------------------
# Accepted
def test_scalar_and_per_joint_lists_accepted():
    s = load_scenario("msd", ["aic.kappa_mu=7.5", "aic.kappa_a=[300]", "aic.sigma_o_inv=[2.0]"])
    assert s.per_joint("aic.kappa_mu").tolist() == [7.5]
    assert s.per_joint("aic.kappa_a").tolist() == [300.0]
    assert s.per_joint("aic.sigma_o_inv").tolist() == [2.0]
    # Seven joints: a scalar broadcasts, a 7-list is per joint.
    gains = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    p = load_scenario("panda", [f"aic.kappa_mu={gains}", "aic.kappa_a=200"])
    assert p.num_joints == 7
    assert p.per_joint("aic.kappa_mu").tolist() == gains
    assert p.per_joint("aic.kappa_a").tolist() == [200.0] * 7
    # Per-joint τ⁻¹ mixing the PID limit and finite joints.
    p = load_scenario("panda", ["aic.tau_inv=[.inf, 1, 1, 1, 1, 1, 0]"])
    assert p.pid_joints.tolist() == [True] + [False] * 6


def test_a_scalar_for_the_uaic_and_mrac_gains_is_a_one_element_list():
    """As for the AIC's gains (and as the error message says: a number or a list of numbers);
    found when reproduce stability's u-AIC grid passed uaic.kp = 2.5 and was refused."""
    s = load_scenario("panda", ["controller=uaic", "uaic.kp=2.5"], changes={"uaic.kd": 1.5})
    assert s.uaic.kp == [2.5] and s.uaic.kd == [1.5]
    assert s.uaic.resolved().kp == [2.5]  # over the preset franka_dev (one value: every joint)
    m = load_scenario("panda", ["controller=mrac"], changes={"mrac.alpha1": 0.5})
    assert m.mrac.alpha1 == [0.5]
    with pytest.raises(ValueError, match="uaic.kp"):
        load_scenario("panda", ["controller=uaic", "uaic.kp=[1, 2]"])


def test_keyword_changes_and_dict_loading():
    s = load_scenario("msd", changes={"aic.kappa_mu": [3.0], "aic.tau_inv": 2.0})
    assert s.per_joint("aic.kappa_mu").tolist() == [3.0] and s.per_joint("aic.tau_inv").tolist() == [2.0]
    s = scenario_from_dict({"robot": {"plant": "msd"}, "aic": {"kappa_a": 100.0}})
    assert s.aic.kappa_a == [100.0]
    with pytest.raises(ValueError, match="kappa_a"):
        scenario_from_dict({"aic": {"kappa_a": -100.0}})
    with pytest.raises(ValueError, match="sigma_o_inv"):
        load_scenario("msd").replace({"aic.sigma_o_inv": [-1.0]})
    with pytest.raises(ValueError, match="kappa_tau"):
        validate(Scenario(learning=LearningParams(kappa_tau=[-1.0])))


@pytest.mark.parametrize("text", [".inf", "[.inf]", "inf"])
def test_infinite_tau_inverse_accepted(text):
    s = load_scenario("msd", [f"aic.tau_inv={text}"])
    assert s.per_joint("aic.tau_inv").tolist() == [math.inf]
    assert s.pid_joints.tolist() == [True]
    assert s.resolved()["aic"]["tau_inv"] == ["inf"]  # JSON-safe


def test_tau_inverse_zero_accepted():
    s = load_scenario("msd", ["aic.tau_inv=0"])
    assert s.per_joint("aic.tau_inv").tolist() == [0.0]
    assert s.pid_joints.tolist() == [False]


def test_shipped_msd_scenario_has_the_papers_numbers():
    """The paper §IV-C and the authors' script (MoBaioumy/active_inference_panda_paper, examples/mass_spring_damper/main.py)."""
    s = load_scenario("msd")
    assert (s.robot.msd.mass, s.robot.msd.stiffness, s.robot.msd.damping) == (1.0, 1.0, 0.1)
    assert s.robot.initial_position == [-0.5] and s.robot.initial_velocity == [-1.0]
    assert s.aic.initial_mu == [0.0] and s.aic.initial_mu_prime == [-1.5] and s.aic.initial_mu_pp == [0.0]
    assert s.task.target == [1.0] and s.run.duration == 15.0 and s.run.time_step == 1e-3
    assert s.aic.kappa_mu == [20.0] and s.aic.kappa_a == [500.0] and s.aic.action_limit == [50.0]
    assert s.aic.sigma_mu_inv == [0.1] and s.aic.sigma_mu_prime_inv == [0.5]
    assert s.aic.sigma_o_inv == [1.4] and s.aic.sigma_o_prime_inv == [0.6]
    assert s.aic.tau_inv == [1.0] and s.learning.tau_inv_min == [0.5] and s.learning.precision_min == [0.01]
    assert s.sensor.noise_std == [1e-4]


def test_yaml_file_loads(tmp_path):
    path = tmp_path / "my_msd.yaml"
    path.write_text(
        "robot: {plant: msd, msd: {mass: 2.0, stiffness: 4.0, damping: 0.5}}\n"
        "run: {duration: 2.5}\n"
        "task: {target: [0.25]}\n"
        "aic:\n"
        "  kappa_mu: 12.0\n"
        "  tau_inv: .inf\n"
        "learning: {learn: [sensory_precision], kappa_sigma: 3.0}\n"
    )
    s = load_scenario(str(path), ["aic.kappa_a=250"])
    assert s.run.duration == 2.5 and s.num_steps == 2500
    assert s.per_joint("task.target").tolist() == [0.25]
    assert s.per_joint("aic.kappa_mu").tolist() == [12.0]
    assert s.per_joint("aic.kappa_a").tolist() == [250.0]
    assert s.pid_joints.tolist() == [True]
    assert s.learning.learn == ["sensory_precision"] and s.learning.kappa_sigma == [3.0]
    assert (s.robot.msd.mass, s.robot.msd.stiffness, s.robot.msd.damping) == (2.0, 4.0, 0.5)
    # Fields the file leaves out take the dataclass defaults.
    assert s.aic.sigma_o_inv == Scenario().aic.sigma_o_inv


def test_bad_yaml_file_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("robot: {plant: msd}\naic: {sigma_o_inv: -3}\n")
    with pytest.raises(ValueError, match=re.escape("aic.sigma_o_inv: [-3.0] is out of range")):
        load_scenario(str(path))


def test_log_period_sets_the_logging_decimation():
    assert load_scenario("msd").log_every == 1  # 0: every control step
    assert load_scenario("msd", ["run.log_period=0.01"]).log_every == 10
    assert load_scenario("msd", ["run.log_period=0.001"]).log_every == 1


# ----------------------------------------------------------------------
# Property tests (hypothesis): random valid scenarios load and build a diagram; random
# invalid values are always refused by a ValueError that starts with the field's name.
import warnings  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from drake_aic.runs.diagram import build_diagram  # noqa: E402

# Derandomized (the same examples on every run, so CI cannot flake); 300 random examples of
# each property also passed when these tests were written.
PROPERTY = settings(max_examples=30, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
positive = st.floats(min_value=1e-3, max_value=1e3)
non_negative = st.floats(min_value=0.0, max_value=1e4)


def per_joint_values(element, n):
    return st.one_of(element, st.lists(element, min_size=1, max_size=1), st.lists(element, min_size=n, max_size=n))


@st.composite
def valid_changes(draw, n):
    """Keyword changes that make a valid scenario on a plant with n joints."""
    time_step = draw(st.sampled_from([1e-3, 2e-3, 5e-3]))
    steps = draw(st.integers(min_value=1, max_value=50))
    changes = {
        "time_step": time_step,
        "duration": steps * time_step,
        "log_period": draw(st.integers(min_value=0, max_value=steps)) * time_step,
        "kappa_mu": draw(per_joint_values(non_negative, n)),
        "kappa_a": draw(per_joint_values(non_negative, n)),
        "sigma_mu_inv": draw(per_joint_values(positive, n)),
        "sigma_mu_prime_inv": draw(per_joint_values(positive, n)),
        "noise_std": draw(per_joint_values(st.floats(min_value=0.0, max_value=1.0), n)),
        "action_limit": draw(per_joint_values(st.one_of(positive, st.just(math.inf)), n)),
        "seed": draw(st.integers(min_value=0, max_value=2**31 - 1)),
        "controller": draw(st.sampled_from(["aic", "aic", "aic", "pid", "pd", "none"])),
    }
    learn = draw(st.sets(st.sampled_from(["tau", "sensory_precision"])))
    changes["learn"] = sorted(learn)
    if "tau" in learn:
        changes.update(kappa_tau=draw(positive), tau_inv_min=0.5, tau_inv=draw(st.floats(min_value=0.5, max_value=50)))
    else:
        changes["tau_inv"] = draw(per_joint_values(st.one_of(st.just(math.inf), st.floats(min_value=0, max_value=50)), n))
    if "sensory_precision" in learn:
        changes.update(kappa_sigma=draw(positive), precision_min=0.01, precision_max=100.0,
                       sigma_o_inv=draw(st.floats(min_value=0.01, max_value=100)))
    else:
        changes["sigma_o_inv"] = draw(per_joint_values(positive, n))
    if changes["controller"] in ("pid", "pd"):
        changes.pop("kappa_tau", None), changes.pop("kappa_sigma", None)
        changes["learn"] = []
        changes["tau_inv_min"], changes["tau_inv"] = 0.5, 1.0
        changes["kp"] = draw(per_joint_values(non_negative, n))
        if changes["controller"] == "pid":
            changes["ki"] = draw(per_joint_values(non_negative, n))
    return {MOVED.get(k, k): v for k, v in changes.items()}  # the dotted names of the fields


@PROPERTY
@given(st.sampled_from(["msd"] * 9 + ["panda"]).flatmap(lambda p: st.tuples(st.just(p), valid_changes(PLANTS[p]))))
def test_property_valid_scenarios_build_a_diagram(plant_and_changes):
    plant, changes = plant_and_changes
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        scenario = load_scenario(plant, changes=changes)
        aic = build_diagram(scenario)
    aic.create_context()
    assert scenario.num_steps == round(changes["run.duration"] / changes["run.time_step"])
    assert aic.system("plant").num_positions() == PLANTS[plant]


# field -> strategy of values that field must refuse (alone, on the shipped msd scenario)
not_finite = st.sampled_from([math.nan, math.inf, -math.inf])
INVALID = {
    "kappa_mu": st.one_of(st.floats(max_value=-1e-9), st.just(math.nan), st.just(math.inf)),
    "kappa_a": st.one_of(st.floats(max_value=-1e-9), st.just(math.nan)),
    "sigma_mu_inv": st.one_of(st.floats(max_value=0.0), not_finite),
    "sigma_o_prime_inv": st.one_of(st.floats(max_value=0.0), not_finite),
    "tau_inv": st.one_of(st.floats(max_value=-1e-9), st.just(math.nan)),
    "tau_inv_min": st.one_of(st.floats(max_value=0.0), not_finite),
    "noise_std": st.one_of(st.floats(max_value=-1e-9), not_finite),
    "action_limit": st.one_of(st.floats(max_value=0.0), st.just(math.nan)),
    "time_step": st.one_of(st.floats(max_value=0.0), st.floats(min_value=0.1001, max_value=1e6), not_finite),
    "duration": st.one_of(st.floats(max_value=9e-4), not_finite),
    "seed": st.one_of(st.integers(max_value=-1), st.integers(min_value=2**31, max_value=2**40)),
    "target": not_finite,
    "kappa_sigma": st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=2, max_size=6),
    "close_loop": st.sampled_from(["maybe", "2", "[1]"]),
    "learn": st.sampled_from([["kappa_mu"], ["tau", "mu"], ["sensory"]]),
    "max_log_gib": st.one_of(st.floats(max_value=0.0), st.just(math.nan)),
    "msd.mass": st.one_of(st.floats(max_value=0.0), not_finite),
    "msd.damping": st.one_of(st.floats(max_value=-1e-9), not_finite),
}


@PROPERTY
@given(st.sampled_from(sorted(INVALID)).flatmap(lambda name: st.tuples(st.just(name), INVALID[name])))
def test_property_invalid_value_is_refused_naming_the_field(name_and_value):
    name, value = name_and_value
    name = "robot." + name if name.startswith("msd.") else MOVED.get(name, name)
    changes = {name: value}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        with pytest.raises(ValueError) as info:
            load_scenario("msd", changes=changes)
    assert str(info.value).startswith(f"{name}:"), str(info.value)
    assert "allowed" in str(info.value) or "expected 1 value" in str(info.value), str(info.value)


# ---------------------------------------------------------------------------- nested groups
def test_scenario_yaml_round_trips_through_a_run(tmp_path):
    """load, run, load the scenario.yaml the run wrote, run again: the same scenario and numbers."""
    from drake_aic.runs.simulate import simulate

    first = load_scenario("panda", ["run.duration=0.2", "learning.learn=[sensory_precision]", "learning.kappa_sigma=1",
                                    "robot.effects=franka_like", "aic.tau_inv=[.inf, 1, 1, 1, 1, 1, 2]"])
    run = simulate(first)
    run.save(str(tmp_path / "a"))
    again = load_scenario(str(tmp_path / "a" / "scenario.yaml"))
    assert again == first
    rerun = simulate(again)
    for name in ("q", "belief", "actuation", "sensory_precision"):
        np.testing.assert_array_equal(rerun.data[name], run.data[name])
    rerun.save(str(tmp_path / "b"))
    assert (tmp_path / "b" / "scenario.yaml").read_text() == (tmp_path / "a" / "scenario.yaml").read_text()


@pytest.mark.parametrize("flat, new", sorted(MOVED.items()))
def test_flat_names_of_earlier_versions_name_their_new_place(flat, new):
    message = refused([f"{flat}=1"])
    assert message.startswith(f"{flat}:") and f"allowed: {new}" in message, message
    assert "\n" not in message


@pytest.mark.parametrize("flat, new", [("robot", "robot.effects"), ("task", "task.kind"), ("faults", "faults.injected")])
def test_flat_names_that_are_now_groups_name_their_field(flat, new, tmp_path):
    """``robot: franka_like`` (a value where the group's mapping goes) names the field it moved to."""
    assert f"allowed: {new}" in refused([f"{flat}=x"])
    path = tmp_path / "old.yaml"
    path.write_text(f"{flat}: {'[]' if flat == 'faults' else 'x'}\n")
    with pytest.raises(ValueError, match=re.escape(f"allowed: {new}")):
        load_scenario(str(path))


def test_groups_travel_whole():
    """The controller's parameters are exactly the aic and learning groups, typed dataclasses."""
    from drake_aic.aic.params import AicParams, LearningParams

    s = load_scenario("panda")
    assert type(s.aic) is AicParams and type(s.learning) is LearningParams
    assert s.replace(aic=AicParams(kappa_mu=[3.0])).aic.kappa_mu == [3.0]


def test_every_robot_imperfection_is_a_robot_field():
    """Each FrankaEffects field can be set in the scenario's robot group (null: the preset's)."""
    import dataclasses

    from drake_aic.config.scenario import EFFECT_FIELDS, RobotConfig

    fields = {f.name: f for f in dataclasses.fields(RobotConfig)}
    for name in EFFECT_FIELDS:
        assert name in fields and fields[name].default is None, name
