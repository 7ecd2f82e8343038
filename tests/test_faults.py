"""Sensor faults: the SensorFaults formulas, the FaultMonitor, exclude and safe_stop,
and the scenario's fault fields. Short msd runs only (each ≤ 4 s of simulated time)."""

import math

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
    assert s["detection_delay_max"] == pytest.approx(0.2)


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
    np.testing.assert_array_equal(applied[1], d["sensory_precision"][1])
    # Action law a_{k+1} = a_k − h κ_a (P_o ε_o + P_o' ε_o'): on flagged steps the position term is gone.
    s = run.scenario
    k = np.flatnonzero(flagged)[1:50]
    eps_o, eps_v = d["prediction_errors"][0, k], d["prediction_errors"][1, k]
    rate = (d["actuation"][0, k] - d["actuation"][0, k - 1]) / s.run.time_step
    expected = -s.aic.kappa_a[0] * (EXCLUDED_PRECISION * eps_o + applied[1, k] * eps_v)
    np.testing.assert_allclose(rate, expected, rtol=1e-6, atol=1e-9)


STUCK_WHILE_MOVING = "faults.injected=[{kind: stuck, channel: position, joints: [1], start: 1.5}]"


def test_a_stuck_position_sensor_that_the_belief_explains_goes_undetected():
    """What F's residuals cannot see (docs/faults.md): the belief follows the frozen reading,
    the velocity channel agrees with the belief, and the mass runs away unflagged."""
    run = _msd(STUCK_WHILE_MOVING)
    assert run.summary["faults"]["missed"] == 1
    assert run.data["q"][0, -1] > 1.5  # past the 1 m target and still going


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
    """``reproduce faults`` plans 90 runs a plant: every kind with every response for the AIC
    and the u-AIC, the Drake baseline, and the fault-free seeds of both; each case is a valid
    typed scenario."""
    from drake_aic.experiments import faults as study

    for plant, baseline in (("msd", "pd"), ("panda", "pid")):
        cases = dict(study.cases(plant))
        # the AIC and the u-AIC each with every response, the Drake baseline, both over the seeds
        assert len(cases) == 3 + len(study.FAULT_KINDS) * (2 * len(study.RESPONSES) + 1) + 2 * (len(study.SEEDS) - 1)
        assert cases["nominal pid"].controller == baseline and cases["nominal aic"].faults.monitor
        assert cases["nominal uaic"].controller == "uaic" and cases["nominal uaic"].faults.monitor
        assert cases["stuck uaic exclude"].faults.response == "exclude" and cases["uaic seed 3"].run.seed == 3
        assert {s.run.duration for s in cases.values()} == {study.PLANTS[plant]["duration"]}
        assert cases["bias exclude"].faults.injected[0].kind == "bias" and cases["bias exclude"].faults.response == "exclude"
