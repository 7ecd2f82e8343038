"""Tests of the simulated Panda plant (drake_aic.plants.panda).

Run under tests/conftest.py: DRAKE_ALLOW_NETWORK=none, so nothing may be fetched.
"""

import gc
import math
import os

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from drake_aic.plants import PlantPorts
from drake_aic.plants import panda as P
from drake_aic.plants.panda import (
    PANDA_EFFORT_LIMITS,
    PANDA_HOME,
    add_panda,
    make_panda_plant,
    panda_urdf_path,
)
from drake_aic.plants.torque_limiter import TorqueLimiter, TorqueLimiter_, set_initial_torque

# Measured with drake 1.51.1 (2 s from PANDA_HOME, zero controller torque):
#   no payload: max |q(t) - q(0)| = 0.0 rad (the nominal compensation cancels
#   gravity exactly in floating point); 3 kg payload: 2.55 rad (the arm falls
#   onto joint 2's upper limit).
HOLD_BOUND = 1e-6  # rad, no payload: the arm holds still
SAG_BOUND = 0.1  # rad, 3 kg payload: the arm clearly sags


# ----------------------------------------------------------------------- helpers


def _build(payload_mass=0.0, **kwargs):
    """Diagram of add_panda with a state logger; returns (diagram, ports, logger)."""

    def make():  # local scope: nothing but the diagram keeps the plants alive
        builder = DiagramBuilder()
        ports = add_panda(builder, payload_mass=payload_mass, **kwargs)
        logger = builder.AddNamedSystem("state_log", VectorLogSink(14, publish_period=1e-3))
        builder.Connect(ports.state, logger.get_input_port())
        return builder.Build(), ports, logger

    out = make()
    gc.collect()
    return out


def _fix_controller_torque(diagram, ports, context, tau):
    adder = ports.actuation.get_system()
    ports.actuation.FixValue(diagram.GetMutableSubsystemContext(adder, context), np.asarray(tau, float))


def _hold_drift(payload_mass, seconds=2.0):
    diagram, ports, logger = _build(payload_mass)
    context = diagram.CreateDefaultContext()
    plant_context = ports.plant.GetMyMutableContextFromRoot(context)
    ports.plant.SetPositions(plant_context, PANDA_HOME)
    _fix_controller_torque(diagram, ports, context, np.zeros(7))
    Simulator(diagram, context).AdvanceTo(seconds)
    q = logger.FindLog(context).data()[:7]
    assert q.shape[1] >= int(seconds / 1e-3)
    return np.max(np.abs(q - PANDA_HOME[:, None])), diagram, ports, context


# ------------------------------------------------------------------------- model


def test_runs_offline():
    assert os.environ.get("DRAKE_ALLOW_NETWORK") == "none"


def test_urdf_path():
    path = panda_urdf_path()
    assert path.endswith("panda_description/urdf/panda.urdf") and os.path.isfile(path)


def test_plant_has_7_dof_and_franka_effort_limits():
    plant = make_panda_plant()
    assert plant.is_finalized()
    assert plant.num_positions() == plant.num_velocities() == 7
    assert plant.num_actuators() == plant.num_actuated_dofs() == 7
    assert plant.time_step() == pytest.approx(1e-3)
    limits = [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()]
    np.testing.assert_array_equal(limits, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(PANDA_EFFORT_LIMITS, limits)
    # Actuator i drives panda_joint{i+1}, whose q and v are at index i.
    for i, a in enumerate(plant.GetJointActuatorIndices()):
        joint = plant.get_joint_actuator(a).joint()
        assert joint.name() == f"panda_joint{i + 1}"
        assert joint.position_start() == joint.velocity_start() == i
    assert plant.IsAnchored(plant.GetBodyByName("panda_link0"))
    assert not plant.HasBodyNamed("payload")
    assert plant.gravity_field().gravity_vector()[2] == pytest.approx(-9.81)
    np.testing.assert_allclose(plant.GetPositions(plant.CreateDefaultContext()), PANDA_HOME)


def test_plant_matches_drake_urdf_parser(monkeypatch):
    """The hand-built model equals what Drake's Parser makes of the edited URDF.

    Drake's Parser cannot even be constructed under DRAKE_ALLOW_NETWORK=none
    (its default PackageMap registers the remote package drake_models), which is
    why make_panda_plant does not use it. Here the variable is lifted for the
    reference parse only; the URDF string has no package:// URI, so nothing is
    fetched.
    """
    ours = make_panda_plant()
    monkeypatch.delenv("DRAKE_ALLOW_NETWORK")
    ref = MultibodyPlant(1e-3)
    (model,) = Parser(ref).AddModelsFromString(P._panda_urdf_text(), "urdf")
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "none")
    ref.WeldFrames(ref.world_frame(), ref.GetFrameByName("panda_link0", model))
    ref.Finalize()
    assert ref.num_positions() == 7
    for name in P.PANDA_JOINT_NAMES:
        a, b = ours.GetJointByName(name), ref.GetJointByName(name)
        assert a.position_start() == b.position_start()
        np.testing.assert_allclose(a.position_lower_limits(), b.position_lower_limits())
        np.testing.assert_allclose(a.position_upper_limits(), b.position_upper_limits())
        np.testing.assert_allclose(a.velocity_upper_limits(), b.velocity_upper_limits())
        assert a.default_damping() == pytest.approx(b.default_damping())
    ca, cb = ours.CreateDefaultContext(), ref.CreateDefaultContext()
    rng = np.random.default_rng(0)
    lo = np.array([ours.GetJointByName(n).position_lower_limits()[0] for n in P.PANDA_JOINT_NAMES])
    hi = np.array([ours.GetJointByName(n).position_upper_limits()[0] for n in P.PANDA_JOINT_NAMES])
    for _ in range(5):
        q, v = rng.uniform(lo, hi), rng.normal(size=7)
        for plant, ctx in ((ours, ca), (ref, cb)):
            plant.SetPositionsAndVelocities(ctx, np.concatenate([q, v]))
        np.testing.assert_allclose(ours.CalcMassMatrix(ca), ref.CalcMassMatrix(cb), atol=1e-12)
        np.testing.assert_allclose(
            ours.CalcGravityGeneralizedForces(ca), ref.CalcGravityGeneralizedForces(cb), atol=1e-10
        )
        np.testing.assert_allclose(ours.CalcBiasTerm(ca), ref.CalcBiasTerm(cb), atol=1e-10)
        X_a = ours.GetFrameByName("panda_hand_tcp").CalcPoseInWorld(ca)
        X_b = ref.GetFrameByName("panda_hand_tcp").CalcPoseInWorld(cb)
        np.testing.assert_allclose(X_a.GetAsMatrix4(), X_b.GetAsMatrix4(), atol=1e-12)


def test_payload_is_a_mass_at_the_tcp():
    plant = make_panda_plant(payload_mass=2.0)
    body = plant.GetBodyByName("payload")
    ctx = plant.CreateDefaultContext()
    assert body.get_mass(ctx) == pytest.approx(2.0)
    X_tcp = plant.GetFrameByName("panda_hand_tcp").CalcPoseInWorld(ctx)
    X_payload = body.EvalPoseInWorld(ctx)
    np.testing.assert_allclose(X_payload.translation(), X_tcp.translation(), atol=1e-12)
    nominal = make_panda_plant()
    extra = plant.CalcTotalMass(ctx) - nominal.CalcTotalMass(nominal.CreateDefaultContext())
    assert extra == pytest.approx(2.0)


@pytest.mark.parametrize("bad", [-1.0, 4.0, math.nan, math.inf, 3.0001])
def test_bad_payload_mass_raises(bad):
    with pytest.raises(ValueError, match=r"payload_mass.*\[0, 3\]"):
        make_panda_plant(payload_mass=bad)
    with pytest.raises(ValueError, match="payload_mass"):
        add_panda(DiagramBuilder(), payload_mass=bad)


@pytest.mark.parametrize("bad", [0.0, -1e-3, math.nan, math.inf])
def test_bad_time_step_raises(bad):
    with pytest.raises(ValueError, match="time_step"):
        make_panda_plant(time_step=bad)


def test_plant_can_be_added_to_a_builder():
    builder = DiagramBuilder()
    plant = make_panda_plant(builder=builder, payload_mass=3.0)
    assert plant.get_name() == "plant" and plant.is_finalized()
    diagram = builder.Build()
    assert diagram.GetSubsystemByName("plant") is plant


# ---------------------------------------------------------- gravity compensation


def test_add_panda_wiring():
    diagram, ports, _ = _build()
    assert isinstance(ports, PlantPorts)
    assert ports.num_joints == 7 and ports.actuation.size() == 7 and ports.state.size() == 14
    assert ports.plant is diagram.GetSubsystemByName("plant")
    for name in ("plant", "gravity_compensation", "torque_sum", "torque_limiter"):
        assert diagram.HasSubsystemNamed(name)
    assert ports.actuation.get_system().get_name() == "torque_sum"
    assert set(ports.reports) == {"torque_limit_counts", "torque_command"}
    assert ports.reports["torque_limit_counts"].size() == 14
    assert ports.reports["torque_command"].get_name() == "torque"
    # The nominal (compensation) plant does not know the payload.
    _, ports3, _ = _build(payload_mass=3.0)
    assert ports3.plant.HasBodyNamed("payload")


def test_gravity_compensation_holds_the_arm_without_payload():
    drift, diagram, ports, context = _hold_drift(0.0)
    assert drift < HOLD_BOUND, drift
    limiter = diagram.GetSubsystemByName("torque_limiter")
    counts = ports.reports["torque_limit_counts"].Eval(limiter.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(counts, 0.0)  # never limited, not even on the first step


def test_unknown_payload_makes_the_arm_sag():
    drift, *_ = _hold_drift(3.0)
    assert drift > SAG_BOUND, drift


def test_first_command_is_the_gravity_torque_and_controller_torque_is_rate_limited():
    diagram, ports, _ = _build()
    context = diagram.CreateDefaultContext()
    plant_context = ports.plant.GetMyMutableContextFromRoot(context)
    q0 = PANDA_HOME + 0.1
    ports.plant.SetPositions(plant_context, q0)
    tau_ctrl = np.array([5.0, 0, 0, 0, 0, 0, -0.5])
    _fix_controller_torque(diagram, ports, context, tau_ctrl)
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    limiter = diagram.GetSubsystemByName("torque_limiter")
    limiter_context = limiter.GetMyContextFromRoot(context)
    gravity = -ports.plant.CalcGravityGeneralizedForces(plant_context)
    # After Initialize(), "last torque" is the gravity torque at q0: the first
    # step moves joint 1 by rate*h = 1 N·m toward the request, joint 7 all the way.
    np.testing.assert_allclose(limiter_context.get_discrete_state(0).value()[:7], gravity, atol=1e-12)
    tau = ports.reports["torque_command"].Eval(limiter_context)
    np.testing.assert_allclose(tau, gravity + np.array([1.0, 0, 0, 0, 0, 0, -0.5]), atol=1e-12)
    simulator.AdvanceTo(0.0105)  # updates at t = 0, 1, ..., 10 ms
    counts = ports.reports["torque_limit_counts"].Eval(limiter_context)
    np.testing.assert_array_equal(counts[:7], 0)
    assert counts[7] == 4  # 5 N·m takes 5 steps at 1 N·m/step; 4 of them limited
    np.testing.assert_array_equal(counts[8:], 0)


def test_explicit_initial_torque():
    builder = DiagramBuilder()
    ports = add_panda(builder, initial_torque=np.zeros(7))
    diagram = builder.Build()
    limiter = diagram.GetSubsystemByName("torque_limiter")
    assert limiter.num_input_ports() == 1
    context = diagram.CreateDefaultContext()
    _fix_controller_torque(diagram, ports, context, np.zeros(7))
    Simulator(diagram, context).Initialize()
    np.testing.assert_array_equal(limiter.GetMyContextFromRoot(context).get_discrete_state(0).value(), 0)
    set_initial_torque(limiter, context, np.arange(7.0))
    np.testing.assert_array_equal(limiter.GetMyContextFromRoot(context).get_discrete_state(0).value()[:7], np.arange(7.0))


def test_nan_controller_torque_never_reaches_the_plant():
    diagram, ports, _ = _build()
    context = diagram.CreateDefaultContext()
    _fix_controller_torque(diagram, ports, context, np.full(7, np.nan))
    with pytest.raises(RuntimeError, match="torque_request"):
        Simulator(diagram, context).AdvanceTo(0.002)


# ----------------------------------------------------------------- torque limiter


def _limiter_context(limiter, request, prev=None):
    context = limiter.CreateDefaultContext()
    if prev is not None:
        set_initial_torque(limiter, context, prev)
    limiter.get_input_port(0).FixValue(context, np.asarray(request, float))
    return context


def _step(limiter, context):
    """One periodic update; returns (torque output before it, new state)."""
    out = limiter.get_output_port(0).Eval(context).copy()
    new = limiter.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).CopyToVector()
    context.SetDiscreteState(0, new)
    return out, new


def test_limiter_ports():
    limiter = TorqueLimiter(PANDA_EFFORT_LIMITS)
    assert [limiter.get_input_port(i).get_name() for i in range(limiter.num_input_ports())] == ["torque_request"]
    assert [limiter.get_output_port(i).get_name() for i in range(2)] == ["torque", "limit_counts"]
    assert limiter.get_output_port(0).size() == 7 and limiter.get_output_port(1).size() == 14
    assert limiter.HasDirectFeedthrough(0, 0) and not limiter.HasDirectFeedthrough(0, 1)
    assert limiter.rate_limit == 1000.0 and limiter.time_step == 1e-3
    assert ".. pydrake_system::" in TorqueLimiter.__doc__ and "Franka" in TorqueLimiter.__doc__


def test_limiter_rate_limit_one_step():
    h, rate = 1e-3, 1000.0
    limiter = TorqueLimiter([87.0, 12.0], rate_limit=rate, time_step=h)
    prev = np.array([10.0, -3.0])
    context = _limiter_context(limiter, [50.0, -3.5], prev=prev)
    out, new = _step(limiter, context)
    assert out[0] == 10.0 + rate * h  # exactly rate*h (= 1 N·m) from prev
    assert out[1] == -3.5  # joint 2: within the rate limit, passed through
    np.testing.assert_allclose(new[:2], out)
    np.testing.assert_array_equal(new[2:4], [0, 0])  # effort counts
    np.testing.assert_array_equal(new[4:6], [1, 0])  # rate counts
    np.testing.assert_array_equal(limiter.get_output_port(1).Eval(context), new[2:])
    out2, new2 = _step(limiter, context)  # the next step moves on by rate*h again
    assert out2[0] == pytest.approx(10.0 + 2 * rate * h)
    np.testing.assert_array_equal(new2[4:6], [2, 0])


def test_limiter_effort_limit():
    limiter = TorqueLimiter([87.0, 12.0], rate_limit=1000.0)
    context = _limiter_context(limiter, [-100.0, 12.5], prev=[-86.5, 11.9])
    out, new = _step(limiter, context)
    # Joint 1: rate-limited to -87.5, then clipped to -87. Joint 2: 12.5 is
    # within rate*h = 1 N·m of 11.9, then clipped to 12.
    np.testing.assert_allclose(out, [-87.0, 12.0])
    np.testing.assert_array_equal(new[2:4], [1, 1])  # effort counts
    np.testing.assert_array_equal(new[4:6], [1, 0])  # rate counts
    context2 = _limiter_context(limiter, [0.0, 30.0], prev=[0.0, 0.0])
    out, new = _step(limiter, context2)
    np.testing.assert_allclose(out, [0.0, 1.0])
    np.testing.assert_array_equal(new[2:], [0, 0, 0, 1])


def test_limiter_rejects_nan():
    limiter = TorqueLimiter([87.0, 12.0])
    context = _limiter_context(limiter, [1.0, np.nan])
    with pytest.raises(RuntimeError, match="torque_request"):
        limiter.get_output_port(0).Eval(context)
    with pytest.raises(RuntimeError, match="torque_request"):
        limiter.EvalUniquePeriodicDiscreteUpdate(context)


def test_limiter_bad_arguments():
    with pytest.raises(ValueError, match="effort_limits"):
        TorqueLimiter([87.0, 0.0])
    with pytest.raises(ValueError, match="rate_limit"):
        TorqueLimiter([87.0], rate_limit=0.0)
    with pytest.raises(ValueError, match="time_step"):
        TorqueLimiter([87.0], time_step=0.0)


def test_limiter_autodiff():
    limiter = TorqueLimiter([87.0, 12.0], rate_limit=1000.0)
    ad = limiter.ToAutoDiffXd()
    assert isinstance(ad, TorqueLimiter_[AutoDiffXd])
    context = ad.CreateDefaultContext()
    ad.get_input_port(0).FixValue(context, InitializeAutoDiff(np.array([0.5, 20.0])).reshape(-1))
    out = ad.get_output_port(0).Eval(context)
    np.testing.assert_allclose(ExtractValue(out).ravel(), [0.5, 1.0])
    np.testing.assert_allclose(ExtractGradient(out), [[1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(RuntimeError, match="torque_request"):
        ad.get_input_port(0).FixValue(context, np.array([AutoDiffXd(np.nan), AutoDiffXd(0.0)]))
        ad.get_output_port(0).Eval(context)
