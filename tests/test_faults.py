"""Sensor faults: the SensorFaults formulas, the FaultMonitor, exclude and safe_stop,
and the scenario's fault fields. Short msd runs only (each ≤ 4 s of simulated time)."""

import math
import warnings

import numpy as np
import pytest

from drake_aic.config import SensorFault, load_scenario
from drake_aic.runs.diagram import build_diagram
from drake_aic.faults.fault_monitor import EXCLUDED_PRECISION, FaultMonitor, fault_summary
from drake_aic.faults.safe_stop import SAFE_STOP_HOLD
from drake_aic.faults.sensor_faults import OUTLIER_RATE, SensorFaults
from drake_aic.runs.simulate import simulate

H = 1e-3
U = np.array([0.3, -0.2, 1.5, 0.7])  # [o1, o2, o1', o2'] of a two-joint sensor


def _block(kind, magnitude=0.0, channel="velocity", joints=(2,), start=0.003, duration=0.004, seed=0):
    fault = SensorFault(kind=kind, channel=channel, joints=list(joints), start=start, duration=duration, magnitude=magnitude)
    block = SensorFaults([fault], num_joints=2, time_step=H, num_steps=100, initial_observation=np.zeros(4), seed=seed)
    return block, block.CreateDefaultContext()


def _output(block, context, k, u=U):
    """(y, fault_active, sample_rejected) at step k with sensor sample u."""
    context.SetTime(k * H)
    block.get_input_port().FixValue(context, u)
    return [block.GetOutputPort(name).Eval(context) for name in ("observation", "fault_active", "sample_rejected")]


def _step(block, context):
    """Applies the block's periodic update at the context's time."""
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))


ENTRY = 3  # velocity of joint 2


@pytest.mark.parametrize(
    "kind, magnitude, expected",
    [
        ("bias", 0.25, lambda i: U[ENTRY] + 0.25),
        ("drift", -2.0, lambda i: U[ENTRY] - 2.0 * i * H),
    ],
)
def test_additive_faults_follow_their_formula(kind, magnitude, expected):
    block, context = _block(kind, magnitude)
    for k in range(9):
        y, active, rejected = _output(block, context, k)
        inside = 3 <= k < 7
        assert active.tolist() == [0, 0, 0, float(inside)]
        assert y[ENTRY] == (expected(k - 3) if inside else U[ENTRY])
        np.testing.assert_array_equal(y[:3], U[:3])
        assert not rejected.any()


@pytest.mark.parametrize("kind, magnitude", [("outlier", 0.8), ("noise_burst", 0.1), ("dropout", 0.5)])
def test_random_faults_follow_their_draws_and_seed(kind, magnitude):
    block, context = _block(kind, magnitude, duration=0.05)
    draws = block._faults[0].draws[:, 0]
    assert len(draws) == 50
    held = U.copy()
    for k in range(3, 53):
        y, _, rejected = _output(block, context, k)
        d = draws[k - 3]
        if kind == "dropout":  # a lost sample holds the last delivered one
            assert rejected[ENTRY] == float(d)
            assert y[ENTRY] == (held[ENTRY] if d else U[ENTRY])
        else:
            assert y[ENTRY] == U[ENTRY] + d
        _step(block, context)
        held = y
    if kind == "outlier":
        assert set(np.abs(draws).tolist()) <= {0.0, 0.8}
    other = _block(kind, magnitude, duration=0.05, seed=1)[0]._faults[0].draws
    again = _block(kind, magnitude, duration=0.05)[0]._faults[0].draws
    np.testing.assert_array_equal(again[:, 0], draws)
    assert not np.array_equal(other[:, 0], draws)


def test_outlier_rate_and_noise_scale():
    spikes = _block("outlier", 1.0, duration=0.09, seed=3)[0]._faults[0].draws
    noise = _block("noise_burst", 0.1, duration=0.09, seed=3)[0]._faults[0].draws
    big = [SensorFaults([SensorFault("outlier", "position", [1], 0.0, math.inf, 1.0)], 1, H, 20000, [0.0, 0.0])]
    rate = np.mean(big[0]._faults[0].draws != 0)
    assert abs(rate - OUTLIER_RATE) < 0.01
    assert spikes.shape == noise.shape == (90, 1)
    big_noise = SensorFaults([SensorFault("noise_burst", "position", [1], 0.0, math.inf, 0.1)], 1, H, 20000, [0.0, 0.0])
    assert abs(np.std(big_noise._faults[0].draws) - 0.1) < 0.005


def test_stuck_freezes_at_the_onset_value():
    block, context = _block("stuck")
    for k in range(3):
        _output(block, context, k)
        _step(block, context)
    y, _, _ = _output(block, context, 3)
    assert y[ENTRY] == U[ENTRY]
    _step(block, context)
    moved = U + 1.0
    for k in (4, 5, 6):
        y, _, _ = _output(block, context, k, moved)
        assert y[ENTRY] == U[ENTRY] and y[0] == moved[0]
        _step(block, context)
    y, _, _ = _output(block, context, 7, moved)
    assert y[ENTRY] == moved[ENTRY]


def test_non_finite_samples_are_held_whether_injected_or_from_the_sensor():
    block, context = _block("nan")
    y, _, _ = _output(block, context, 2)
    _step(block, context)
    y, active, rejected = _output(block, context, 3)
    assert rejected.tolist() == [0, 0, 0, 1] and active[ENTRY] == 1
    assert y[ENTRY] == U[ENTRY]  # the last delivered sample
    _step(block, context)
    bad = np.array([np.inf, -0.2, 1.5, np.nan])
    y, _, rejected = _output(block, context, 8, bad)  # after the window: the sensor itself sends inf/NaN
    assert rejected.tolist() == [1, 0, 0, 1]
    np.testing.assert_array_equal(y, U)


def test_monitor_flags_a_large_residual_and_gates_its_precision():
    n = 1
    monitor = FaultMonitor(n, H, window=0.01, threshold=[0.01, 0.05], response="exclude")
    context = monitor.CreateDefaultContext()
    monitor.GetInputPort("sensory_precision").FixValue(context, [2.0, 0.5])
    monitor.GetInputPort("sample_rejected").FixValue(context, [0.0, 0.0])
    monitor.GetInputPort("prediction_errors").FixValue(context, [0.2, 0.01, 0.0, 0.0])
    monitor.GetInputPort("observation").FixValue(context, [0.0, 0.0])
    r = 0.0
    for k in range(5):
        context.SetTime(k * H)
        context.SetDiscreteState(monitor.EvalUniquePeriodicDiscreteUpdate(context))
        r += (H / 0.01) * (2.0 * 0.2**2 - r)  # the exponential window, by hand
    residuals = monitor.GetOutputPort("residuals").Eval(context)
    assert residuals[0] == pytest.approx(r, rel=1e-12)
    assert residuals[1] == pytest.approx(0.5 * 0.01**2 * (1 - 0.9**5), rel=1e-12)
    # r0 after one step = 0.008 < 0.01; after two 0.0152 > 0.01: flagged from then on.
    assert monitor.GetOutputPort("sensor_health").Eval(context).tolist() == [0.0, 1.0]
    assert monitor.GetOutputPort("detections").Eval(context).tolist() == [1.0, 0.0]
    assert monitor.GetOutputPort("sensory_precision").Eval(context).tolist() == [EXCLUDED_PRECISION, 0.5]
    assert monitor.GetOutputPort("stop_requested").Eval(context)[0] == 0.0


def test_fault_summary_counts_delay_and_false_alarms():
    t = np.arange(10) * 0.1
    active = np.zeros((2, 10))
    active[0, 3:6] = 1
    health = np.ones((2, 10))
    health[0, 5:] = 0  # flagged two samples after the window opened
    health[1, 8:] = 0  # no fault on channel 1: a false alarm
    s = fault_summary(t, active, health)
    assert s["detected"] == 1 and s["missed"] == 0 and s["false_alarms"] == 1
    assert s["detection_delay_max"] == pytest.approx(0.2) and s["detection_grace"] == pytest.approx(0.1)


@pytest.mark.parametrize("first_flag, detected, late, false", [
    (5, 1, 0, 0),  # inside the window
    (6, 1, 0, 0),  # the one sample of grace: the flag decided at the window's last step
    (7, 0, 1, 0),  # after the grace, within the late window: missed, a late flag
    (9, 0, 0, 1),  # after the late window: missed, and a false alarm
])
def test_a_fault_counts_as_detected_only_if_flagged_while_active(first_flag, detected, late, false):
    """A stuck or drifting reading flagged only when it ends is missed, not detected."""
    t = np.arange(12) * 0.1
    active = np.zeros((2, 12))
    active[0, 3:6] = 1
    health = np.ones((2, 12))
    health[0, first_flag:] = 0
    s = fault_summary(t, active, health, late=0.15)
    assert (s["detected"], s["missed"], s["late_flags"], s["false_alarms"]) == (detected, 1 - detected, late, false)
    assert s["by_channel"]["position"] == {"windows": 1, "detected": detected}


def test_a_kinematic_alarm_on_the_other_channel_of_a_faulty_joint_is_no_false_alarm():
    t = np.arange(10) * 0.1
    active = np.zeros((2, 10))
    active[0, 3:6] = 1
    health = np.ones((2, 10))
    health[:, 4:7] = 0  # both channels of the joint flagged while its position is faulty
    s = fault_summary(t, active, health)
    assert s["detected"] == 1 and s["false_alarms"] == 0


def test_the_kinematic_residual_is_position_against_integrated_velocity():
    n, steps, window = 1, 5, 0.005
    monitor = FaultMonitor(n, H, window=0.05, threshold=[0.01, 0.05], kinematic_window=window, kinematic_threshold=1e-3)
    context = monitor.CreateDefaultContext()
    for name, value in (("sensory_precision", [1.0, 1.0]), ("sample_rejected", [0.0, 0.0]),
                        ("prediction_errors", np.zeros(4))):
        monitor.GetInputPort(name).FixValue(context, value)
    rng = np.random.default_rng(0)
    v = rng.normal(size=20)
    q = np.concatenate([[0.0], np.cumsum(H * v[1:])])  # q_k = q_{k-1} + h v_k, as the plants step
    q[12:] += 0.01  # then the position reading jumps: o no longer integrates o'
    for k in range(20):
        context.SetTime(k * H)
        monitor.GetInputPort("observation").FixValue(context, [q[k], v[k]])
        context.SetDiscreteState(monitor.EvalUniquePeriodicDiscreteUpdate(context))
        d = monitor.GetOutputPort("kinematic_residuals").Eval(context)[0]
        if steps <= k < 12:
            assert d == pytest.approx(q[k] - q[k - steps] - H * v[k - steps + 1:k + 1].sum(), abs=1e-15)
            assert abs(d) < 1e-15
        elif 12 <= k < 12 + steps:
            assert d == pytest.approx(0.01, rel=1e-9)
    assert monitor.GetOutputPort("kinematic_alarm").Eval(context)[0] == 0.0  # cleared once the window passed
    assert monitor.GetOutputPort("detections").Eval(context).tolist() == [1.0, 1.0]  # both channels, once
    assert monitor.GetOutputPort("channel_health").Eval(context).tolist() == [1.0, 1.0]  # F saw nothing


# --- closed loop on the msd ------------------------------------------------
BIAS = "faults.injected=[{kind: bias, channel: position, joints: [1], start: 2.0, duration: 1.0, magnitude: 0.3}]"
STUCK = "faults.injected=[{kind: stuck, channel: position, joints: [1], start: 1.5, magnitude: 0}]"


def _msd(*overrides):
    return simulate(load_scenario("msd", ["run.duration=4", *overrides]))


def test_monitor_detects_a_bias_without_false_alarms():
    faulty = _msd(BIAS)
    clean = _msd("faults.monitor=true")
    f = faulty.summary["faults"]
    assert f["detected"] == 1 and f["missed"] == 0 and f["false_alarms"] == 0
    assert 0 < f["detection_delay_max"] < 0.1
    assert clean.summary["faults"]["detection_events"] == 0
    assert faulty.data["fault_active"][0].sum() == 1000


def test_no_faults_means_no_fault_blocks_and_a_transparent_fault_layer():
    plain = build_diagram(load_scenario("msd"), loggers=False).diagram
    names = {plain.GetSubsystemByName(n).get_name() for n in ("sensor", "aic")}
    assert not plain.HasSubsystemNamed("sensor_faults") and not plain.HasSubsystemNamed("fault_monitor")
    assert names == {"sensor", "aic"}
    a, b = _msd(), _msd("faults.monitor=true")
    np.testing.assert_array_equal(a.data["q"], b.data["q"])
    np.testing.assert_array_equal(a.data["actuation"], b.data["actuation"])


def test_exclude_takes_the_flagged_channel_out_of_the_action_law():
    run = _msd(BIAS, "faults.response=exclude")
    d = run.data
    assert run.summary["faults"]["detected"] == 1
    flagged = d["sensor_health"][0] < 0.5
    assert flagged.any() and not flagged[: 2000].any()
    # The estimator and the controller read the gated precision: excluded exactly where flagged.
    applied = d["applied_precision"]
    np.testing.assert_array_equal(applied[0], np.where(flagged, EXCLUDED_PRECISION, d["sensory_precision"][0]))
    # The velocity channel is excluded only while the kinematic alarm (which flags both channels) is up.
    alarm = d["kinematic_alarm"][0] > 0.5
    assert alarm.any() and alarm.sum() < 300
    np.testing.assert_array_equal(applied[1], np.where(alarm, EXCLUDED_PRECISION, d["sensory_precision"][1]))
    # Action law a_{k+1} = a_k − h κ_a (P_o ε_o + P_o' ε_o'): on flagged steps the position term is gone.
    s = run.scenario
    k = np.flatnonzero(flagged & ~alarm)[1:50]
    eps_o, eps_v = d["prediction_errors"][0, k], d["prediction_errors"][1, k]
    rate = (d["actuation"][0, k] - d["actuation"][0, k - 1]) / s.run.time_step
    expected = -s.aic.kappa_a[0] * (EXCLUDED_PRECISION * eps_o + applied[1, k] * eps_v)
    np.testing.assert_allclose(rate, expected, rtol=1e-6, atol=1e-9)


STUCK_WHILE_MOVING = "faults.injected=[{kind: stuck, channel: position, joints: [1], start: 1.5}]"


def test_a_stuck_position_sensor_that_the_belief_explains_is_caught_by_the_kinematic_residual():
    """What F's residuals cannot see (docs/faults.md): the belief follows the frozen reading
    and every prediction error stays small; o no longer integrates o', and the kinematic
    residual flags the joint within a window."""
    run = _msd(STUCK_WHILE_MOVING)
    f = run.summary["faults"]
    assert f["detected"] == 1 and f["missed"] == 0 and f["false_alarms"] == 0
    assert 0 < f["detection_delay_max"] < 0.2
    d = run.data
    assert not (d["channel_health"][0] < 0.5).any()  # F's own residual never flags it
    assert (d["kinematic_alarm"][0] > 0.5).any() and f["kinematic_alarms"] >= 1


def test_safe_stop_holds_the_mass_and_ends_the_run():
    run = _msd(BIAS, "faults.response=safe_stop", "faults.safe_stop_damping=4")
    assert run.summary["status"] == "fault_stopped" and "held" in run.summary["message"]
    stop = run.data["stop_requested"][0]
    k = int(np.argmax(stop > 0.5))
    assert 2.0 < run.data["t"][k] < 2.1
    assert run.data["t"][-1] == pytest.approx(run.data["t"][k] + SAFE_STOP_HOLD, abs=2e-3)
    # Held: the command is the joint damping on the observed velocity.
    o_prime = run.data["observation"][1, k:]
    np.testing.assert_allclose(run.data["actuation"][0, k:], -4.0 * o_prime, rtol=0, atol=1e-12)


@pytest.mark.parametrize("controller", ["aic", "pid", "pd"])
@pytest.mark.parametrize("kind, magnitude", [("nan", 0), ("dropout", 1.0)])
def test_nan_never_reaches_the_torque(controller, kind, magnitude):
    fault = f"faults.injected=[{{kind: {kind}, channel: velocity, joints: [1], start: 1.0, duration: 0.5, magnitude: {magnitude}}}]"
    run = simulate(load_scenario("msd", ["run.duration=2", f"controller={controller}", fault]))
    assert run.summary["torque_finite"] and run.data["t"][-1] == pytest.approx(2.0)
    assert np.all(np.isfinite(run.data["observation"]))
    assert run.data["sample_rejected"][1].sum() == 500


@pytest.mark.parametrize(
    "override, message",
    [
        ("faults.injected=[{kind: glitch}]", "faults.injected[0].kind: 'glitch' is unknown"),
        ("faults.injected=[{channel: torque}]", "faults.injected[0].channel: 'torque' is unknown"),
        ("faults.injected=[{joints: [2], magnitude: 1}]", "faults.injected[0].joints: [2] is out of range; allowed: distinct joint numbers 1..1"),
        ("faults.injected=[{start: 0.0005, magnitude: 1}]", "faults.injected[0].start: 0.0005 is out of range"),
        ("faults.injected=[{start: 20, magnitude: 1}]", "faults.injected[0].start: 20.0 is out of range"),
        ("faults.injected=[{duration: 0, magnitude: 1}]", "faults.injected[0].duration: 0.0 is out of range"),
        ("faults.injected=[{kind: bias}]", "faults.injected[0].magnitude: 0.0 is out of range for kind bias"),
        ("faults.injected=[{kind: stuck, magnitude: 1}]", "faults.injected[0].magnitude: 1.0 is out of range for kind stuck"),
        ("faults.injected=[{kind: dropout, magnitude: 1.5}]", "faults.injected[0].magnitude: 1.5 is out of range for kind dropout"),
        ("faults.injected=[{kind: bias, magnitude: 1, size: 3}]", "faults.injected:"),
        ("faults.response=reboot", "faults.response: 'reboot' is unknown"),
        ("faults.threshold=[0.1]", "faults.threshold: expected 2 values"),
        ("faults.window=0", "faults.window: [0.0] is out of range"),
    ],
)
def test_fault_fields_are_validated_with_named_messages(override, message):
    with pytest.raises(ValueError) as error:
        load_scenario("msd", [override])
    assert message in str(error.value)


def test_fault_response_needs_the_aic():
    with pytest.raises(ValueError, match="faults.response: 'exclude' needs controller: aic"):
        load_scenario("msd", ["controller=pid", "faults.response=exclude"])


def test_the_fault_study_builds_every_case_of_both_plants():
    """``reproduce faults`` plans, per plant, every kind on each channel with every response
    for the AIC and the u-AIC and the Drake baseline, and the fault-free seeds of both;
    each case is a valid typed scenario."""
    from drake_aic.experiments import faults as study

    for plant, baseline in (("msd", "pd"), ("panda", "pid")):
        cases = dict(study.cases(plant))
        every = len(study.every_sensor_cases(plant)) if hasattr(study, "every_sensor_cases") else 0
        per_channel = len(study.FAULT_KINDS) * (2 * len(study.RESPONSES) + 1)
        assert len(cases) == 3 + len(study.FAULT_CHANNELS) * per_channel + 2 * (len(study.SEEDS) - 1) + every
        assert cases["nominal pid"].controller == baseline and cases["nominal aic"].faults.monitor
        assert cases["nominal uaic"].controller == "uaic" and cases["nominal uaic"].faults.monitor
        assert cases["position stuck uaic exclude"].faults.response == "exclude" and cases["uaic seed 3"].run.seed == 3
        assert {s.run.duration for s in cases.values()} == {study.PLANTS[plant]["duration"]}
        for channel in study.FAULT_CHANNELS:
            fault = cases[f"{channel} bias exclude"].faults.injected[0]
            assert (fault.kind, fault.channel) == ("bias", channel)
            assert cases[f"{channel} bias exclude"].faults.response == "exclude"
            assert cases[f"{channel} bias uaic none"].controller == "uaic"


def test_overlapping_faults_on_one_channel_are_found():
    """A stuck listed after a NaN on the same entry would hide it (list order)."""
    from drake_aic.faults.sensor_faults import overlapping_faults

    nan = SensorFault("nan", "position", [1, 2], 0.002, 0.005, 0.0)
    stuck = SensorFault("stuck", "position", [2], 0.004, 0.005, 0.0)
    later = SensorFault("bias", "position", [2], 0.007, 0.002, 0.1)
    other = SensorFault("stuck", "velocity", [2], 0.004, 0.005, 0.0)
    assert overlapping_faults([nan, stuck], H) == (0, 1, 2, "position", 0.004, 0.007)
    assert overlapping_faults([nan, later, other], H) is None


def test_belief_limit_stop_ends_a_run_whose_belief_leaves_the_joint_limits():
    """faults.belief_limit_stop with response none: a 4 rad bias on joint 1 drags μ past the
    Panda's 2.897 rad limit; the run ends fault_stopped there, and runs on without the option."""
    from drake_aic.plants.panda import make_panda_plant

    fault = "faults.injected=[{kind: bias, joints: [1], start: 1, magnitude: 4.0}]"
    run = simulate(load_scenario("panda", ["run.duration=1.5", fault, "faults.belief_limit_stop=true"]))
    assert run.summary["status"] == "fault_stopped" and "joint 1" in run.summary["message"]
    upper = make_panda_plant(time_step=1e-3, geometry="none").GetPositionUpperLimits()[0]
    mu = run.data["belief"][0]
    assert mu[-1] > upper and np.all(mu[:-1] <= upper)  # stopped at the first step outside
    assert simulate(load_scenario("panda", ["run.duration=1.5", fault])).summary["status"] == "complete"


@pytest.mark.parametrize("overrides, word", [
    (["faults.belief_limit_stop=true"], "no joint limits"),  # the msd
    (["faults.belief_limit_stop=true", "controller=pid"], "needs a belief"),
])
def test_belief_limit_stop_is_refused_where_it_could_never_stop(overrides, word):
    with pytest.raises(ValueError, match=word):
        load_scenario("msd", overrides)


ALL_NAN = ("faults.injected=[{kind: nan, channel: position, joints: [1, 2, 3, 4, 5, 6, 7], start: 0, duration: .inf, "
           "magnitude: 0}, {kind: nan, channel: velocity, joints: [1, 2, 3, 4, 5, 6, 7], start: 0, duration: .inf, "
           "magnitude: 0}]")


def test_sensor_loss_stop_ends_a_run_whose_sensors_give_nothing():
    """NaN on all 14 channels from t = 0 with response none: the belief holds the last valid
    sample, so neither F nor the joint limits see anything and the run ends complete while the
    arm moves; faults.sensor_loss_stop ends it as fault_stopped once a channel has given no
    valid sample for that long, and an intermittent dropout (every other sample kept on
    average) does not trip it."""
    blind = simulate(load_scenario("panda", ["run.duration=0.4", ALL_NAN]))
    assert blind.summary["status"] == "complete"
    run = simulate(load_scenario("panda", ["run.duration=0.4", ALL_NAN, "faults.sensor_loss_stop=0.1"]))
    assert run.summary["status"] == "fault_stopped", run.summary
    assert "joint 1 position (o)" in run.summary["message"] and "sensor_loss_stop" in run.summary["message"]
    assert run.data["t"][-1] == pytest.approx(0.1, abs=2e-3)
    dropout = ("faults.injected=[{kind: dropout, channel: position, joints: [1], start: 0, duration: .inf, "
               "magnitude: 0.5}]")
    assert simulate(load_scenario("panda", ["run.duration=0.4", dropout, "faults.sensor_loss_stop=0.05"])
                    ).summary["status"] == "complete"


def test_sensor_loss_stop_is_checked():
    with pytest.raises(ValueError, match=r"faults.sensor_loss_stop: .*allowed: 0 < sensor_loss_stop"):
        load_scenario("panda", ["faults.sensor_loss_stop=0"])
    with pytest.warns(UserWarning, match="faults.sensor_loss_stop: 0.1 s has no effect"):
        load_scenario("panda", ["faults.sensor_loss_stop=0.1"])


def test_the_kinematic_threshold_follows_the_sensor_noise():
    """14 standard deviations of a healthy sensor's d, never below the shipped 0.002: at the
    shipped noise 1e-4 it is 0.002; at 1e-3 a fixed 0.002 would be 1.4 σ and flag healthy
    joints all the time, the scaled one flags none in a fault-free run."""
    from drake_aic.faults.fault_monitor import KINEMATIC_THRESHOLD, kinematic_threshold

    assert kinematic_threshold([1e-4], 1e-3) == KINEMATIC_THRESHOLD
    assert kinematic_threshold([1e-3, 5e-4], 1e-3) == pytest.approx(14 * 1e-3 * math.sqrt(2 + 100 * 1e-6))
    assert kinematic_threshold([], 1e-3) == KINEMATIC_THRESHOLD
    run = simulate(load_scenario("panda", ["run.duration=2", "faults.monitor=true", "sensor.noise_std=1e-3"]))
    assert not run.data["kinematic_alarm"].any()
    assert run.summary["faults"]["false_alarms"] == 0


def test_the_uaic_with_the_aics_thresholds_and_a_response_warns():
    """At the AIC's F thresholds the u-AIC's velocity residual passes them at the Panda's 6 s
    goal switch in a fault-free run (so safe_stop would hold a healthy arm): a response other
    than none at those thresholds warns; thresholds of its own do not."""
    from drake_aic.config import ScenarioWarning

    with pytest.warns(ScenarioWarning, match="faults.threshold: .* are the AIC's thresholds"):
        load_scenario("panda", ["controller=uaic", "faults.response=safe_stop"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scenario("panda", ["controller=uaic", "faults.response=safe_stop", "faults.threshold=[1, 100]"])
        load_scenario("panda", ["controller=uaic", "faults.monitor=true"])
