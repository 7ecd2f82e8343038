"""Property tests (issue 21, item 6): fault fields, the payload, the Franka effects, the
controllers, ``--set`` / YAML parsing and grids.

Derandomized (the same examples on every run, so CI cannot flake). Every property says
what must hold for every input of its kind: valid input is accepted and means what it
says; invalid input is refused with one line naming the field; no input gives anything
but a Scenario or a ValueError.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drake_aic.config import ScenarioWarning, load_scenario, parse_overrides
from drake_aic.config.validation import FAULT_CHANNELS, FAULT_KINDS
from drake_aic.faults.fault_monitor import fault_summary

PROPERTY = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
H = 1e-3


def quiet_load(plant="msd", overrides=None, changes=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        return load_scenario(plant, overrides, changes=changes)


def refused(plant="msd", overrides=None, changes=None) -> str:
    with pytest.raises(ValueError) as info:
        quiet_load(plant, overrides, changes)
    message = str(info.value)
    assert "\n" not in message and len(message) < 400, message
    return message


# ---------------------------------------------------------------------------- faults
MAGNITUDE = {
    "nan": st.just(0.0), "stuck": st.just(0.0),
    "dropout": st.floats(min_value=0.01, max_value=1.0),
    "outlier": st.floats(min_value=0.01, max_value=10.0) | st.floats(min_value=-10.0, max_value=-0.01),
    "bias": st.floats(min_value=0.01, max_value=10.0) | st.floats(min_value=-10.0, max_value=-0.01),
    "drift": st.floats(min_value=0.01, max_value=10.0) | st.floats(min_value=-10.0, max_value=-0.01),
    "noise_burst": st.floats(min_value=0.01, max_value=10.0),
}


@st.composite
def valid_fault(draw, n=7, steps=1000):
    kind = draw(st.sampled_from(FAULT_KINDS))
    start = draw(st.integers(min_value=0, max_value=steps - 1))
    duration = draw(st.integers(min_value=1, max_value=steps) | st.just(None))
    joints = draw(st.lists(st.integers(min_value=1, max_value=n), min_size=1, max_size=n, unique=True))
    return {"kind": kind, "channel": draw(st.sampled_from(FAULT_CHANNELS)), "joints": joints, "start": start * H,
            "duration": math.inf if duration is None else duration * H, "magnitude": draw(MAGNITUDE[kind])}


@PROPERTY
@given(valid_fault())
def test_property_a_valid_fault_is_accepted_as_given(fault):
    s = quiet_load("panda", changes={"run.duration": 1.0, "faults.injected": [fault]})
    got = s.faults.injected[0]
    assert (got.kind, got.channel, list(got.joints), got.start, got.duration, got.magnitude) == (
        fault["kind"], fault["channel"], fault["joints"], fault["start"], fault["duration"], fault["magnitude"])


INVALID_FAULT = st.one_of(
    st.fixed_dictionaries({"kind": st.sampled_from(["melt", "", "NaN", "bias "])}).map(lambda f: (f, "kind")),
    st.fixed_dictionaries({"kind": st.just("bias"), "magnitude": st.just(0.1),
                           "channel": st.sampled_from(["torque", "pos", ""])}).map(lambda f: (f, "channel")),
    st.fixed_dictionaries({"kind": st.just("bias"), "magnitude": st.just(0.1),
                           "joints": st.sampled_from([[0], [8], [-1], [1, 1], []])}).map(lambda f: (f, "joints")),
    st.fixed_dictionaries({"kind": st.just("bias"), "magnitude": st.just(0.1),
                           "start": st.sampled_from([-H, 0.0005, 1.0, 2.0, math.nan, math.inf])}).map(lambda f: (f, "start")),
    st.fixed_dictionaries({"kind": st.just("bias"), "magnitude": st.just(0.1),
                           "duration": st.sampled_from([0.0, -1.0, 0.0005, math.nan])}).map(lambda f: (f, "duration")),
    st.tuples(st.sampled_from(FAULT_KINDS), st.sampled_from([math.nan, -2.0, 0.0, 2.0, math.inf])).filter(
        lambda km: not ((km[0] in ("bias", "drift", "outlier") and math.isfinite(km[1]) and km[1] != 0)
                        or (km[0] == "noise_burst" and km[1] == 2.0) or (km[0] in ("nan", "stuck") and km[1] == 0.0))
    ).map(lambda km: ({"kind": km[0], "magnitude": km[1]}, "magnitude")),
)


@PROPERTY
@given(INVALID_FAULT, st.integers(min_value=0, max_value=2))
def test_property_an_invalid_fault_is_refused_naming_its_field(fault_and_field, position):
    fault, field = fault_and_field
    good = [{"kind": "bias", "magnitude": 0.1, "joints": [j], "start": 0.1, "duration": 0.1} for j in (2, 3)]
    faults = good[:position] + [fault] + good[position:]
    message = refused("panda", changes={"run.duration": 1.0, "faults.injected": faults})
    assert message.startswith(f"faults.injected[{position}]"), message
    assert field in message.split(":")[0] or field in message, message


@PROPERTY
@given(st.integers(min_value=0, max_value=50), st.integers(min_value=1, max_value=50),
       st.integers(min_value=0, max_value=50), st.integers(min_value=1, max_value=50),
       st.sampled_from(FAULT_CHANNELS), st.sampled_from(FAULT_CHANNELS))
def test_property_faults_on_one_channel_are_refused_exactly_when_they_overlap(a0, an, b0, bn, ca, cb):
    faults = [{"kind": "bias", "channel": ca, "magnitude": 0.1, "start": a0 * H, "duration": an * H},
              {"kind": "noise_burst", "channel": cb, "magnitude": 0.1, "start": b0 * H, "duration": bn * H}]
    overlap = ca == cb and a0 < b0 + bn and b0 < a0 + an
    if overlap:
        assert "overlaps faults.injected[0]" in refused(changes={"run.duration": 0.2, "faults.injected": faults})
    else:
        assert len(quiet_load(changes={"run.duration": 0.2, "faults.injected": faults}).faults.injected) == 2


@st.composite
def masks(draw):
    samples = draw(st.integers(min_value=2, max_value=40))
    active = np.array(draw(st.lists(st.booleans(), min_size=2 * samples, max_size=2 * samples))).reshape(2, samples)
    health = np.array(draw(st.lists(st.booleans(), min_size=2 * samples, max_size=2 * samples))).reshape(2, samples)
    return np.arange(samples) * 0.01, active, health


@PROPERTY
@given(masks())
def test_property_a_fault_is_detected_only_if_flagged_while_active_or_one_sample_after(data):
    t, active, health = data
    s = fault_summary(t, active.astype(float), health.astype(float))
    windows = detected = 0
    for c in range(2):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], active[c].astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2]):
            windows += 1
            detected += bool(np.any(~health[c, start:min(len(t), stop + 1)]))
    assert (s["fault_windows"], s["detected"], s["missed"]) == (windows, detected, windows - detected)
    assert s["by_channel"]["position"]["windows"] + s["by_channel"]["velocity"]["windows"] == windows
    assert s["detection_grace"] == pytest.approx(0.01)


# ---------------------------------------------------------------------------- payload and effects
@PROPERTY
@given(st.floats(min_value=0.0, max_value=3.0))
def test_property_a_payload_up_to_3_kg_is_accepted_on_the_panda_only(mass):
    assert quiet_load("panda", changes={"robot.payload_mass": mass}).robot.payload_mass == mass
    if mass > 0:
        assert refused("msd", changes={"robot.payload_mass": mass}).startswith("robot.payload_mass")


@PROPERTY
@given(st.one_of(st.floats(min_value=3.0001, max_value=1e6), st.floats(max_value=-1e-9), st.just(math.nan),
                 st.just(math.inf)))
def test_property_a_payload_out_of_range_is_refused(mass):
    assert refused("panda", changes={"robot.payload_mass": mass}).startswith("robot.payload_mass")


EFFECTS = st.fixed_dictionaries({}, optional={
    "robot.torque_filter_hz": st.one_of(st.floats(min_value=1.0, max_value=999.0), st.just(math.inf)),
    "robot.command_delay_steps": st.integers(min_value=0, max_value=1000),
    "robot.gravity_model_error": st.floats(min_value=-0.99, max_value=1.0),
    "robot.reflected_inertia": st.sampled_from(["none", "fr3"]),
})


@PROPERTY
@given(st.sampled_from(["ideal", "franka_like"]), EFFECTS, st.sampled_from([None, "none", "identified", "residual"]),
       st.floats(min_value=0.01, max_value=1.0))
def test_property_each_effect_given_overrides_the_preset(preset, given_fields, friction, fraction):
    changes = {"robot.effects": preset, **given_fields}
    if friction is not None:
        changes["robot.friction"] = friction
        if friction == "residual":
            changes["robot.friction_residual_fraction"] = fraction
    s = quiet_load("panda", changes=changes)
    from drake_aic.plants.franka_effects import ROBOTS

    effects, base = s.franka_effects, ROBOTS[preset]
    for name in ("torque_filter_hz", "command_delay_steps", "friction", "gravity_model_error", "reflected_inertia"):
        expected = changes.get(f"robot.{name}", getattr(base, name))
        assert getattr(effects, name) == expected, name
    assert type(effects.command_delay_steps) is int


@PROPERTY
@given(st.sampled_from([
    ("robot.torque_filter_hz", st.one_of(st.floats(min_value=1000.0, max_value=1e9), st.floats(max_value=0.0),
                                         st.just(math.nan))),
    ("robot.command_delay_steps", st.one_of(st.integers(max_value=-1), st.integers(min_value=1001, max_value=10**6))),
    ("robot.gravity_model_error", st.one_of(st.floats(max_value=-1.0), st.floats(min_value=1.0001, max_value=1e9),
                                            st.just(math.nan))),
    ("robot.friction", st.sampled_from(["some", "Identified", ""])),
    ("robot.reflected_inertia", st.sampled_from(["fr4", ""])),
]).flatmap(lambda fs: st.tuples(st.just(fs[0]), fs[1])), st.sampled_from(["msd", "panda"]))
def test_property_an_effect_out_of_range_or_off_the_panda_is_refused(field_and_value, plant):
    field, value = field_and_value
    message = refused(plant, changes={field: value})
    assert message.startswith(field) or message.startswith("robot."), message


# ---------------------------------------------------------------------------- controllers
@PROPERTY
@given(st.sampled_from(["aic", "uaic", "mrac", "pid", "pd", "inverse_dynamics", "none"]),
       st.sampled_from([{}, {"gains.kp": [10.0]}, {"gains.kp": [10.0], "gains.kd": [1.0]},
                        {"gains.kp": [10.0], "gains.ki": [1.0], "gains.kd": [1.0]}]),
       st.booleans())
def test_property_each_controller_takes_only_its_own_gains(controller, gains, close_loop):
    changes = {"controller": controller, **gains, "run.close_loop": close_loop}
    uses_gains = controller in ("pid", "pd", "inverse_dynamics")
    needs = controller == "inverse_dynamics" and not {"gains.kp", "gains.kd"} <= set(gains)
    bad = ((gains and not uses_gains) or needs or (controller == "pd" and "gains.ki" in gains)
           or (not close_loop and controller in ("pid", "pd", "inverse_dynamics", "mrac")))
    if bad:
        message = refused("panda", changes=changes)  # the Panda: every controller's preset fits it
        assert message.split(":")[0] in ("gains.kp", "gains.ki", "gains.kd", "run.close_loop"), message
    else:
        s = quiet_load("panda", changes=changes)
        assert s.controller == controller and s.run.close_loop == close_loop


# ---------------------------------------------------------------------------- --set and YAML
@PROPERTY
@given(st.text(max_size=60))
def test_property_any_set_value_is_a_scenario_or_one_line(text):
    try:
        quiet_load(overrides=[f"aic.kappa_mu={text}"])
    except ValueError as e:
        assert "\n" not in str(e) and len(str(e)) < 400, str(e)


@PROPERTY
@given(st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=200))
def test_property_any_config_text_is_a_scenario_or_one_line(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("c") / "c.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        quiet_load(overrides=None, changes=None) if not text else load_config(str(path))
    except ValueError as e:
        assert "\n" not in str(e) and len(str(e)) < 400, str(e)


def load_config(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        return load_scenario("msd", config_file=path)


FIELD_VALUES = st.fixed_dictionaries({}, optional={
    "aic.kappa_mu": st.lists(st.floats(min_value=0.0, max_value=1e3), min_size=1, max_size=1),
    "aic.tau_inv": st.lists(st.one_of(st.floats(min_value=0.5, max_value=50.0), st.just(math.inf)), min_size=1, max_size=1),
    "run.seed": st.integers(min_value=0, max_value=2**31 - 1),
    "robot.msd.mass": st.floats(min_value=0.01, max_value=100.0),
    "run.close_loop": st.booleans(),
    "sensor.noise_std": st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=1, max_size=1),
})


@PROPERTY
@given(FIELD_VALUES)
def test_property_set_text_and_typed_changes_give_the_same_scenario(values):
    def text(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(text(x) for x in v) + "]"
        return ".inf" if v == math.inf else repr(v)

    texts = [f"{k}={text(v)}" for k, v in values.items()]
    assert quiet_load(overrides=texts) == quiet_load(changes=values)
    parsed = parse_overrides(texts)
    for key, value in values.items():
        group, _, leaf = key.rpartition(".")
        node = parsed
        for part in group.split("."):
            node = node[part]
        assert node[leaf] == value


# ---------------------------------------------------------------------------- grids
@PROPERTY
@given(st.lists(st.floats(min_value=0.5, max_value=50.0), min_size=1, max_size=4, unique=True),
       st.lists(st.integers(min_value=0, max_value=1000), min_size=1, max_size=3, unique=True), st.booleans())
def test_property_a_grid_is_the_product_of_its_axes_with_types_kept(taus, seeds, numpy):
    from drake_aic.runs.sweep import grid, plan_size

    if len({float(t) for t in taus}) < len(taus):
        return
    axes = {"aic.tau_inv": np.array(taus) if numpy else taus, "run.seed": seeds}
    points = grid(quiet_load(changes={"run.duration": 0.01}), axes)
    assert len(points) == plan_size(axes) == len(taus) * len(seeds)
    assert [(p.varied["aic.tau_inv"], p.varied["run.seed"]) for p in points] == [([t], s) for t in taus for s in seeds]
    assert all(type(p.scenario.run.seed) is int for p in points)


@PROPERTY
@given(st.lists(st.floats(min_value=0.5, max_value=50.0), min_size=1, max_size=4))
def test_property_a_grid_value_given_twice_is_refused(taus):
    from drake_aic.runs.sweep import grid

    values = taus + [taus[0]]
    with pytest.raises(ValueError, match="same run"):
        grid(quiet_load(changes={"run.duration": 0.01}), {"aic.tau_inv": values})
