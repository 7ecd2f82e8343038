"""drake_aic.AicController: the public controller system, in a user's own diagram and in every scenario."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

import drake_aic
from drake_aic import AicController, AicParams, LearningParams
from drake_aic.aic.fast import compiled
from drake_aic.config import load_scenario
from drake_aic.network import offline_parser
from drake_aic.plants.panda import PANDA_EFFORT_LIMITS, PANDA_JOINT_NAMES, ConfigureParser, panda_urdf_path
from drake_aic.plants.torque_limiter import TorqueLimiter
from drake_aic.runs.diagram import build_diagram
from drake_aic.runs.simulate import simulate

OUTPUTS = {"actuation": 1, "belief": 3, "prediction_errors": 4, "free_energy": None, "sensory_precision": 2,
           "tau_inverse": 1, "equivalent_pid_gains": 2, "clipped_steps": 1}  # size in units of n (F: 1)


def _panda_scenario(*sets):
    """The shipped Panda AIC, learning τ⁻¹ and the precisions at the shipped rates, on a 3 s
    step; noiseless, so that both diagrams read the same [q; v] (see the test below)."""
    return load_scenario("panda", ["task.kind=step", "run.duration=3", "sensor.noise_std=0",
                                   "learning.learn=[tau, sensory_precision]", "learning.kappa_sigma=1",
                                   "learning.kappa_tau=0.01", *sets])


def _user_panda(builder, time_step):
    """What a Drake user writes: their own plant, Drake's Parser on the project's URDF."""
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, use_sampled_output_ports=False), builder)
    parser = offline_parser(plant)  # Parser(plant) under DRAKE_ALLOW_NETWORK=none (drake_aic.network)
    ConfigureParser(parser)
    parser.AddModels(panda_urdf_path())
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    for name, limit in zip(PANDA_JOINT_NAMES, PANDA_EFFORT_LIMITS):
        plant.AddJointActuator(name, plant.GetJointByName(name), limit)
    plant.Finalize()
    return plant


def test_users_own_panda_equals_the_scenario_path_bit_for_bit():
    """No Scenario in the diagram and no build_diagram: the user's Parser-loaded Panda, the
    controller with gravity compensation from that plant, and Franka's torque limiter, as the
    scenario's robot has them. Both run noiseless: the scenario's robot compensates gravity
    from the true state, the user's controller from its estimated_state input, which are the
    same [q; v] only without sensor noise."""
    scenario = _panda_scenario()
    expected = simulate(scenario).data
    aic, learning = scenario.aic, scenario.learning  # the scenario's groups: an AicParams, a LearningParams
    q0, h = scenario.per_joint("robot.initial_position"), scenario.run.time_step

    builder = DiagramBuilder()
    plant = _user_panda(builder, h)
    controller = builder.AddNamedSystem(
        "aic", AicController(plant=plant, time_step=h, aic=aic, learning=learning, gravity_plant=plant))
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q0)
    limiter = builder.AddSystem(TorqueLimiter(PANDA_EFFORT_LIMITS, time_step=h,
                                              initial_torque=-plant.CalcGravityGeneralizedForces(plant_context)))
    desired = builder.AddSystem(ConstantVectorSource(np.concatenate([scenario.per_joint("task.target"), np.zeros(7)])))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(controller.get_output_port_actuation(), limiter.get_torque_request_input_port())
    builder.Connect(limiter.get_torque_output_port(), plant.get_actuation_input_port())
    logs = {name: LogVectorOutput(controller.GetOutputPort(name), builder, publish_period=h)
            for name in ("belief", "prediction_errors", "free_energy", "sensory_precision", "tau_inverse")}
    logs["state"] = LogVectorOutput(plant.get_state_output_port(), builder, publish_period=h)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
    controller.SetInitialBelief(controller.GetMyMutableContextFromRoot(context), q0)
    Simulator(diagram, context).AdvanceTo(scenario.run.duration)

    got = {name: log.FindLog(context).data() for name, log in logs.items()}
    assert got["state"].shape == (14, 3001)
    np.testing.assert_array_equal(got["state"][:7], expected["q"])
    np.testing.assert_array_equal(got["state"][7:], expected["v"])
    for name in ("belief", "prediction_errors", "sensory_precision", "tau_inverse"):
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)
    np.testing.assert_array_equal(got["free_energy"].ravel(), expected["free_energy"].ravel())
    assert np.ptp(got["tau_inverse"]) > 0 and np.ptp(got["sensory_precision"]) > 0  # the learner did learn
    assert np.max(np.abs(expected["q"][:, -1] - scenario.per_joint("task.target"))) < 0.05  # and the arm got there


def test_ports_getters_and_inner_blocks():
    n = 3
    controller = AicController(num_joints=n, time_step=1e-3)
    assert [controller.get_input_port(i).get_name() for i in range(controller.num_input_ports())] == [
        "estimated_state", "desired_state"]
    outputs = {controller.get_output_port(i).get_name(): controller.get_output_port(i).size()
               for i in range(controller.num_output_ports())}
    assert outputs == {name: n * k if k else 1 for name, k in OUTPUTS.items()}
    assert controller.get_input_port_estimated_state().size() == controller.get_input_port_desired_state().size() == 2 * n
    assert controller.get_output_port_actuation().get_name() == controller.get_output_port_control().get_name() == "actuation"
    assert {controller.GetSubsystemByName(name).get_name() for name in ("estimator", "controller", "learner")} == {
        "estimator", "controller", "learner"}
    assert not controller.HasSubsystemNamed("gravity_compensation")
    gated = AicController(num_joints=n, time_step=1e-3, applied_precision_input=True)
    assert gated.GetInputPort("applied_precision").size() == 2 * n
    # Every scenario builds this system, named aic; its blocks stay reachable by name.
    aic = build_diagram(load_scenario("msd"), loggers=False)
    assert isinstance(aic.system("aic"), AicController) and aic.system("estimator").get_name() == "estimator"
    assert drake_aic.AicController is AicController


def test_desired_state_is_the_goal_and_applied_precision_replaces_the_learners():
    """One step from the same context: the belief moves toward q_d (v_d is not read), and the
    applied precision is what the estimator and the controller use."""
    n = 2
    aic = AicParams(kappa_mu=[10.0], kappa_a=[100.0], sigma_o_inv=[2.0], sigma_o_prime_inv=[0.5])

    def step(controller, desired, precision=None):
        context = controller.CreateDefaultContext()
        controller.get_input_port_estimated_state().FixValue(context, np.r_[np.full(n, 0.1), np.zeros(n)])
        controller.get_input_port_desired_state().FixValue(context, desired)
        if precision is not None:
            controller.GetInputPort("applied_precision").FixValue(context, precision)
        update = controller.EvalUniquePeriodicDiscreteUpdate(context)
        return np.concatenate([update.get_vector(i).CopyToVector() for i in range(update.num_groups())])

    plain = AicController(num_joints=n, time_step=1e-3, aic=aic)
    gated = AicController(num_joints=n, time_step=1e-3, aic=aic, applied_precision_input=True)
    goal = np.r_[np.ones(n), np.zeros(n)]
    assert step(plain, goal).tolist() == step(plain, np.r_[np.ones(n), np.full(n, 7.0)]).tolist()
    assert step(plain, goal).tolist() != step(plain, np.r_[2 * np.ones(n), np.zeros(n)]).tolist()
    assert step(gated, goal, np.r_[np.full(n, 2.0), np.full(n, 0.5)]).tolist() == step(plain, goal).tolist()
    assert step(gated, goal, np.r_[np.zeros(n), np.full(n, 0.5)]).tolist() != step(plain, goal).tolist()


@pytest.mark.parametrize("blocks", ["fast", "reference", "linear"])
def test_set_initial_belief_and_the_default(blocks):
    n = 2
    controller = AicController(num_joints=n, time_step=1e-3, aic=AicParams(blocks=blocks, initial_mu=[0.3]))
    context = controller.CreateDefaultContext()
    controller.get_input_port_estimated_state().FixValue(context, np.zeros(2 * n))
    controller.get_input_port_desired_state().FixValue(context, np.zeros(2 * n))
    assert controller.GetBelief(context).tolist() == [0.3, 0.3, 0, 0, 0, 0]  # μ = initial_mu, μ' = 0, μ'' = 0
    controller.SetInitialBelief(context, [1.0, 2.0], [3.0, 4.0])
    assert controller.GetBelief(context).tolist() == [1, 2, 3, 4, 0, 0]
    assert ("free_energy" in [controller.get_output_port(i).get_name()
                              for i in range(controller.num_output_ports())]) == (blocks != "linear")
    with pytest.raises(ValueError, match="SetInitialBelief: q has 3 values; expected 2"):
        controller.SetInitialBelief(context, [1.0, 2.0, 3.0])


def test_default_belief_is_the_plants_default_positions():
    builder = DiagramBuilder()
    plant = _user_panda(builder, 1e-3)
    home = np.linspace(-0.5, 0.5, 7)
    plant.SetDefaultPositions(home)
    controller = AicController(plant=plant, time_step=1e-3)
    context = controller.CreateDefaultContext()
    assert controller.GetBelief(context).tolist() == home.tolist() + [0.0] * 14
    assert controller.num_joints() == 7


def test_reference_blocks_convert_to_autodiff_and_symbolic():
    """The same discrete update in float and AutoDiffXd, and a symbolic form."""
    n = 2
    controller = AicController(num_joints=n, time_step=1e-3, aic=AicParams(blocks="reference"),
                               learning=LearningParams(learn=["tau", "sensory_precision"], kappa_sigma=[1.0],
                                                       kappa_tau=[0.1]))
    inputs = {"estimated_state": np.array([0.1, -0.2, 0.3, 0.0]), "desired_state": np.array([1.0, 0.5, 0.0, 0.0])}

    def step(system, scalar=float):
        context = system.CreateDefaultContext()
        for name, value in inputs.items():
            system.GetInputPort(name).FixValue(context, np.array([scalar(v) for v in value]))
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        return np.concatenate([update.get_vector(i).CopyToVector() for i in range(update.num_groups())])

    autodiff = controller.ToAutoDiffXd()
    assert autodiff.GetSubsystemByName("estimator").get_name() == "estimator"
    assert [v.value() for v in step(autodiff, AutoDiffXd)] == step(controller).tolist()
    symbolic = controller.ToSymbolic()
    assert symbolic.GetOutputPort("free_energy").size() == 1
    assert symbolic.num_input_ports() == 2


@pytest.mark.parametrize("blocks", ["fast", "linear"])
def test_float_blocks_refuse_conversion_naming_the_fix(blocks):
    if blocks == "fast" and not compiled.AVAILABLE:
        pytest.skip(f"numba cannot load (the fast blocks fall back to the reference ones): {compiled.WHY_NOT}")
    controller = AicController(num_joints=1, time_step=1e-3, aic=AicParams(blocks=blocks))
    for convert in (controller.ToAutoDiffXd, controller.ToSymbolic):
        with pytest.raises(RuntimeError, match=rf"blocks '{blocks}' are float-only.*AicParams\(blocks='reference'\)"):
            convert()


@pytest.mark.parametrize("kwargs, message", [
    ({}, "AicController: give num_joints or plant"),
    ({"num_joints": 0}, "num_joints: expected ≥ 1, got 0"),
    ({"num_joints": 2, "aic": AicParams(kappa_mu=[1.0, 2.0, 3.0])}, "kappa_mu: expected 1 value or 2"),
    ({"num_joints": 1, "aic": AicParams(blocks="slow")}, r"aic.blocks: 'slow' is unknown; allowed: \['fast'"),
    ({"num_joints": 1, "aic": AicParams(action_belief="later")}, "aic.action_belief: 'later' is unknown"),
    ({"num_joints": 1, "aic": AicParams(blocks="linear"), "learning": LearningParams(learn=["tau"])},
     r"aic.blocks: 'linear' is the AIC without learning; needs learning.learn: \[\]"),
    ({"num_joints": 1, "aic": AicParams(blocks="linear"), "applied_precision_input": True},
     "applied_precision_input: the linear blocks bake the precision in"),
])
def test_mistakes_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        AicController(time_step=1e-3, **kwargs)


@pytest.mark.parametrize("configured", [False, True])
def test_configure_parser_makes_the_panda_urdf_loadable(configured):
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), DiagramBuilder())
    parser = offline_parser(plant)
    if not configured:
        with pytest.raises(Exception, match="unknown package 'drake_aic_panda'"):
            parser.AddModels(panda_urdf_path())
        return
    ConfigureParser(parser)
    (model,) = parser.AddModels(panda_urdf_path())
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", model))
    plant.Finalize()
    assert plant.num_positions(model) == 7  # the fingers are fixed: the seven arm joints
