"""Builds the closed loop: plant → sensor → AicController (estimator, controller, learner) → plant.

::

    plant.state ─► sensor ─► observation ─► aic.estimated_state      aic.actuation ─► plant
    target μ_d ─► desired_state [μ_d; 0] ─► aic.desired_state

``aic`` is the public :class:`~drake_aic.aic.aic_controller.AicController` built from the
scenario's ``aic`` and ``learning`` groups: the one way every scenario, ``reproduce``,
``sweep`` and ``bench`` runs the AIC. Its docstring shows its inner wiring.

Subsystem names: ``plant``, ``sensor``, ``observation_guard`` (a
:class:`~drake_aic.faults.finite_guard.FiniteGuard` between the sensor and every block that
reads the observation), ``target``, ``desired_state``, ``aic`` with ``estimator``,
``controller``, ``learner`` inside (:meth:`AicDiagram.system` finds them by name too;
plus, with loggers, ``log_channels`` and ``log``: every logged signal through one
Multiplexer into one VectorLogSink, read by name through
:class:`~drake_aic.runs.channels.ChannelLog`; and, for the
Panda, ``gravity_compensation``, ``torque_sum``, ``torque_limiter``: the robot's own
gravity compensation, outside the controller). With
``controller: pid`` or ``pd`` the AIC is replaced by Drake's
``PidController`` under the name ``controller``, on the same plant and sensor
(with ``controller: inverse_dynamics`` by Drake's ``InverseDynamicsController``,
computed torque on a model of the plant); with ``controller: uaic`` by the unbiased
AIC's ``estimator`` and ``controller`` (no learner; its constant ``sensory_precision``
source; :mod:`drake_aic.runs.uaic_mrac`), and with ``controller: mrac`` by the MRAC
baseline as ``controller``;
with ``controller: none`` there is no controller at all and the plant gets zero
torque (for the Panda: gravity compensation only), the reference for what the
plant alone costs.

Sensor faults (only when the scenario has ``faults``, a ``fault_response`` or
``fault_monitor: true``; otherwise none of these blocks exists): ``sensor_faults``
between the sensor and every block that reads the observation (PID included);
with the AIC, ``fault_monitor`` on the controller's ``prediction_errors`` and the
learner's ``sensory_precision`` (with ``fault_response: exclude`` its gated precision
feeds the controller's ``applied_precision`` input, which the estimator and the torque
block then read instead; with the u-AIC, on its estimator's, whose precision input it then
gates), and with ``safe_stop`` a ``safe_stop``
block between the controller and the plant.
"""

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.controllers import InverseDynamicsController, PidController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Gain,
    MatrixGain,
    PassThrough,
    RandomSource,
    SharedPointerSystem,
    ZeroOrderHold,
)
from pydrake.common import RandomDistribution

from drake_aic.aic import free_energy as fe
from drake_aic.config import Scenario
from drake_aic.aic.aic_controller import AicController
from drake_aic.faults.finite_guard import FiniteGuard, observation_labels
from drake_aic.faults.fault_monitor import KINEMATIC_WINDOW, FaultMonitor, kinematic_threshold
from drake_aic.plants import PlantPorts
from drake_aic.faults.safe_stop import SafeHold, belief_limit_check, safe_stop_check, sensor_loss_check

from drake_aic.faults.sensor_faults import SensorFaults
from drake_aic.runs.channels import ChannelLog
from drake_aic.runs.targets import add_target_source, initial_position


@dataclass
class AicDiagram:
    """A built diagram, its scenario, and handles to what a user logs and tunes.

    ``stop_checks``: callables ``check(root_context)`` that :func:`drake_aic.runs.simulate.simulate`
    calls after every step (from its Simulator monitor); one that returns a
    :class:`~drake_aic.runs.status.StopRequest` (e.g. status ``fault_stopped``) ends the run there, its logs
    saved, and ``None`` lets it go on. Empty by default; a block that decides to stop the
    run (a fault monitor's safe stop) appends one where it is added to the diagram.
    """

    diagram: Diagram
    scenario: Scenario
    plant_ports: PlantPorts
    channels: ChannelLog | None = None  # every logged signal, by name (None: built without loggers)
    loggers: dict = field(default_factory=dict)  # a hand-assembled diagram's own loggers (the simulated LCM driver's)
    ghosts: dict = field(default_factory=dict)  # the viewer's ghost plants (goal, belief), when drawn
    stop_checks: list = field(default_factory=list)

    def system(self, name: str):
        """The subsystem ``name``: of the diagram, else of its AicController ``aic``
        (``estimator``, ``controller``, ``learner``)."""
        if not self.diagram.HasSubsystemNamed(name) and self.diagram.HasSubsystemNamed("aic"):
            aic = self.diagram.GetSubsystemByName("aic")
            if aic.HasSubsystemNamed(name):
                return aic.GetSubsystemByName(name)
        return self.diagram.GetSubsystemByName(name)

    def create_context(self):
        """A root context with the scenario's initial state and noise seed."""
        s = self.scenario
        context = self.diagram.CreateDefaultContext()
        self.diagram.SetRandomContext(context, RandomGenerator(s.run.seed))
        plant = self.plant_ports.plant
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, initial_position(s))
        plant.SetVelocities(plant_context, s.per_joint("robot.initial_velocity"))
        if hasattr(self.plant_ports, "initialize"):
            self.plant_ports.initialize(context)
        if s.controller in ("pid", "pd"):
            _initialize_pid_integral(self, context)
        return context

    def log(self, name: str, context) -> tuple[np.ndarray, np.ndarray]:
        """(sample times, rows × samples) of logged signal ``name`` in ``context`` (its
        channel of the one log; ``aic.channels`` lists them)."""
        if self.channels is None:
            raise ValueError(f"log: '{name}' is not logged: this diagram was built with loggers=False")
        if name not in self.channels:
            raise ValueError(f"log: '{name}' is not a logged signal; allowed: {list(self.channels)}")
        return self.channels.read(name, context)


def add_sensor(builder, state_port, scenario: Scenario):
    """Adds ``sensor``: o = q + w, o' = v + w', w ~ N(0, noise_std²), a new sample each step.

    Drake's RandomSource draws its sample in an unrestricted update, which runs before the
    discrete updates at the same instant; a ZeroOrderHold after it makes the noise change
    only in the discrete phase, so the blocks at step k see exactly the logged observation
    (the first sample, before any draw, is zero)."""
    n = scenario.num_joints
    std = scenario.per_joint("sensor.noise_std")
    inner = DiagramBuilder()
    if np.any(std > 0):
        noise = inner.AddNamedSystem(
            "noise", RandomSource(RandomDistribution.kGaussian, 2 * n, sampling_interval_sec=scenario.run.time_step)
        )
        hold = inner.AddNamedSystem("noise_hold", ZeroOrderHold(scenario.run.time_step, 2 * n))
        scale = inner.AddNamedSystem("noise_std", Gain(np.concatenate([std, std])))
        add = inner.AddNamedSystem("add_noise", Adder(2, 2 * n))
        inner.Connect(noise.get_output_port(), hold.get_input_port())
        inner.Connect(hold.get_output_port(), scale.get_input_port())
        inner.Connect(scale.get_output_port(), add.get_input_port(1))
        inner.ExportInput(add.get_input_port(0), "state")
        inner.ExportOutput(add.get_output_port(), "observation")
    else:
        through = inner.AddNamedSystem("noiseless", PassThrough(2 * n))
        inner.ExportInput(through.get_input_port(), "state")
        inner.ExportOutput(through.get_output_port(), "observation")
    sensor = builder.AddNamedSystem("sensor", inner.Build())
    builder.Connect(state_port, sensor.get_input_port())
    return sensor.get_output_port()


def add_plant(builder, scenario: Scenario, *, drawn: bool = False) -> PlantPorts:
    """Adds the scenario's plant. ``drawn``: register its visual geometry (a viewer needs
    it); otherwise it has none, which keeps SceneGraph out of every step (the Panda's
    collision meshes are for SceneGraph's queries: ``add_panda(..., geometry="collision")``)."""
    if scenario.robot.plant == "msd":
        from drake_aic.plants.msd import add_mass_spring_damper

        m = scenario.robot.msd
        return add_mass_spring_damper(
            builder, mass=m.mass, stiffness=m.stiffness, damping=m.damping, time_step=scenario.run.time_step,
            geometry=drawn,
        )
    if scenario.robot.plant == "arm":
        from drake_aic.plants.arm import add_arm

        return add_arm(builder, scenario.robot.arm, time_step=scenario.run.time_step, payload_mass=scenario.robot.payload_mass,
                       geometry="visual" if drawn else "none", initial_position=initial_position(scenario))
    from drake_aic.plants.panda import add_panda

    return add_panda(
        builder, time_step=scenario.run.time_step, payload_mass=scenario.robot.payload_mass, effects=scenario.franka_effects,
        geometry="visual" if drawn else "none",
    )


def add_sensor_faults(builder, observation, scenario: Scenario):
    """Adds ``sensor_faults`` (:class:`SensorFaults`) after the sensor; returns the block."""
    s = scenario
    block = builder.AddNamedSystem(
        "sensor_faults",
        SensorFaults(
            s.faults.injected,
            num_joints=s.num_joints,
            time_step=s.run.time_step,
            num_steps=s.num_steps,
            initial_observation=np.concatenate([initial_position(s), s.per_joint("robot.initial_velocity")]),
            seed=s.run.seed,
        ),
    )
    builder.Connect(observation, block.get_input_port())
    return block


def add_fault_monitor(builder, scenario: Scenario, estimator, precision, sample_rejected, observation):
    """Adds ``fault_monitor`` (:class:`FaultMonitor`) on the estimator's prediction errors
    and the observation the blocks receive (its kinematic residual)."""
    s = scenario
    monitor = builder.AddNamedSystem(
        "fault_monitor",
        FaultMonitor(s.num_joints, s.run.time_step, s.faults.window, s.faults.threshold, s.faults.response, s.faults.arm_time,
                     kinematic_window=KINEMATIC_WINDOW,
                     kinematic_threshold=kinematic_threshold(s.sensor.noise_std, s.run.time_step)),
    )
    builder.Connect(observation, monitor.GetInputPort("observation"))
    builder.Connect(estimator.GetOutputPort("prediction_errors"), monitor.GetInputPort("prediction_errors"))
    builder.Connect(precision, monitor.GetInputPort("sensory_precision"))
    builder.Connect(sample_rejected, monitor.GetInputPort("sample_rejected"))
    return monitor


def add_aic_controller(builder, scenario: Scenario, observation, target, sample_rejected=None):
    """Adds the :class:`~drake_aic.aic.aic_controller.AicController` ``aic`` (its blocks
    ``estimator``, ``controller``, ``learner`` inside), fed the observation and the desired
    state [μ_d; 0] (``desired_state``).

    With ``sample_rejected`` (the SensorFaults mask) it also adds ``fault_monitor`` on the
    controller's ``prediction_errors`` and ``sensory_precision``; with ``fault_response:
    exclude`` the monitor's gated precision feeds the controller's ``applied_precision``
    input. Returns the controller and the monitor (None without one)."""
    s = scenario
    # aic.initial_mu, initial_mu_prime empty: the initial state (so a default context of any
    # diagram holding this controller starts from the scenario's belief).
    aic = dataclasses.replace(s.aic, initial_mu=s.aic.initial_mu or initial_position(s).tolist(),
                              initial_mu_prime=s.aic.initial_mu_prime or s.per_joint("robot.initial_velocity").tolist())
    exclude = sample_rejected is not None and s.faults.response == "exclude"
    desired = _add_desired_state(builder, s.num_joints, target)
    controller = builder.AddNamedSystem("aic", AicController(
        num_joints=s.num_joints, time_step=s.run.time_step, aic=aic, learning=s.learning,
        applied_precision_input=exclude))
    builder.Connect(observation, controller.get_input_port_estimated_state())
    builder.Connect(desired, controller.get_input_port_desired_state())
    monitor = None
    if sample_rejected is not None:
        monitor = add_fault_monitor(builder, s, controller, controller.GetOutputPort("sensory_precision"), sample_rejected,
                                    observation)
        if exclude:
            builder.Connect(monitor.GetOutputPort("sensory_precision"), controller.GetInputPort("applied_precision"))
    return controller, monitor


def drake_pid_gains(scenario: Scenario):
    """kp, ki, kd of the Drake controller: the scenario's, else the AIC's equivalent PI gains."""
    s = scenario
    kappa_a = s.per_joint("aic.kappa_a")
    kp = s.per_joint("gains.kp") if s.gains.kp else kappa_a * s.per_joint("aic.sigma_o_prime_inv")
    ki = s.per_joint("gains.ki") if s.gains.ki else kappa_a * s.per_joint("aic.sigma_o_inv")
    kd = s.per_joint("gains.kd") if s.gains.kd else np.zeros(s.num_joints)
    if s.controller == "pd":
        ki = np.zeros(s.num_joints)
    return kp, ki, kd


def _add_desired_state(builder, n: int, target):
    """Adds ``desired_state`` = [μ_d; 0] and returns its output port."""
    desired = builder.AddNamedSystem("desired_state", MatrixGain(np.vstack([np.eye(n), np.zeros((n, n))])))
    builder.Connect(target, desired.get_input_port())
    return desired.get_output_port()


def add_drake_pid(builder, scenario: Scenario, observation, target):
    """Adds Drake's ``PidController`` as ``controller``, desired state [μ_d; 0]."""
    n = scenario.num_joints
    kp, ki, kd = drake_pid_gains(scenario)
    pid = builder.AddNamedSystem("controller", PidController(kp=kp, ki=ki, kd=kd))
    builder.Connect(_add_desired_state(builder, n, target), pid.get_input_port_desired_state())
    builder.Connect(observation, pid.get_input_port_estimated_state())
    return pid


def inverse_dynamics_model(scenario: Scenario, plant_ports: PlantPorts):
    """The model the computed-torque controller inverts.

    Panda and any arm: the payload-free arm with gravity off, because the robot adds its own
    gravity compensation to every command (as libfranka users write M(q)·q̈* + c(q, q̇) and
    leave gravity to the robot); the payload stays unknown, as to the AIC. Mass-spring-damper:
    the true plant itself (its spring and damper are part of the model).
    """
    if scenario.robot.plant == "arm":
        from drake_aic.plants.arm import make_arm_plant

        return make_arm_plant(scenario.robot.arm, time_step=scenario.run.time_step, gravity=False)
    if scenario.robot.plant != "panda":
        return plant_ports.plant
    from drake_aic.plants.panda import make_panda_plant

    model = make_panda_plant(time_step=scenario.run.time_step)
    model.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    return model


def add_inverse_dynamics_controller(builder, scenario: Scenario, plant_ports: PlantPorts, observation, target):
    """Adds Drake's ``InverseDynamicsController`` (computed torque) as ``controller``.

    τ = M(q)·(kp (μ_d − q) + ki ∫(μ_d − q) dt + kd (0 − q̇)) + c(q, q̇) on
    :func:`inverse_dynamics_model`, fed the observation, desired state [μ_d; 0]; the gains
    are the scenario's kp, ki, kd (accelerations: 1/s², 1/s³, 1/s; ki empty = 0).
    """
    s, n = scenario, scenario.num_joints
    kp, kd = s.per_joint("gains.kp"), s.per_joint("gains.kd")
    ki = s.per_joint("gains.ki") if s.gains.ki else np.zeros(n)
    model = inverse_dynamics_model(s, plant_ports)
    controller = builder.AddNamedSystem(
        "controller", InverseDynamicsController(model, kp=kp, ki=ki, kd=kd, has_reference_acceleration=False)
    )
    if model is not plant_ports.plant:
        # The controller keeps only a pointer to its model: the diagram owns it (as the Panda's nominal plant).
        builder.AddNamedSystem("controller_model", SharedPointerSystem(model))
    builder.Connect(_add_desired_state(builder, n, target), controller.get_input_port_desired_state())
    builder.Connect(observation, controller.get_input_port_estimated_state())
    return controller


def _add_uaic(builder, scenario: Scenario, observation, target, sample_rejected=None):
    """Adds the u-AIC (:func:`drake_aic.runs.uaic_mrac.add_unbiased_aic`) and, with
    ``sample_rejected``, ``fault_monitor`` on its prediction errors; with ``fault_response:
    exclude`` the estimator reads the monitor's gated precision. Returns (estimator,
    controller, monitor or None)."""
    from drake_aic.runs.uaic_mrac import add_unbiased_aic

    desired = _add_desired_state(builder, scenario.num_joints, target)
    estimator, controller, precision = add_unbiased_aic(builder, scenario, observation, desired)
    monitor = None
    if sample_rejected is not None:
        monitor = add_fault_monitor(builder, scenario, estimator, precision, sample_rejected, observation)
        if scenario.faults.response == "exclude":
            precision = monitor.GetOutputPort("sensory_precision")
    builder.Connect(precision, estimator.GetInputPort("sensory_precision"))
    return estimator, controller, monitor


def _initialize_pid_integral(aic: AicDiagram, context):
    """Starts the PID's integral so that its first command equals the AIC's first command,
    a(0) + h·ȧ(0) with the belief at the target (the τ⁻¹ → ∞ limit), for a like-for-like
    comparison. Afterwards the two differ by O(h): the AIC's Euler sum includes the current
    sample, the PID's integral does not."""
    s = aic.scenario
    kp, ki, _ = drake_pid_gains(s)
    if not np.any(ki > 0):
        return
    target = aic.system("target")
    mu_d = target.get_output_port().Eval(target.GetMyContextFromRoot(context))
    q0, v0 = initial_position(s), s.per_joint("robot.initial_velocity")
    errors = fe.pid_limit_errors(q0, v0, mu_d)
    precisions = fe.Precisions(o=ki, o_prime=kp, mu=None, mu_prime=None)  # κ_a Σ⁻¹ with κ_a = 1
    first_command = s.per_joint("aic.initial_action") + s.run.time_step * fe.action_rate(errors, precisions, 1.0)
    e0 = mu_d - q0
    integral = np.where(ki > 0, (first_command - kp * e0) / np.where(ki > 0, ki, 1.0), 0.0)
    pid_context = aic.system("controller").GetMyMutableContextFromRoot(context)
    pid_context.get_mutable_continuous_state_vector().SetFromVector(integral)


def add_finite_guard(builder, name: str, port, signal: str, labels):
    """Adds the :class:`FiniteGuard` ``name`` after ``port`` and returns its output port."""
    guard = builder.AddNamedSystem(name, FiniteGuard(signal=signal, labels=labels))
    builder.Connect(port, guard.get_input_port())
    return guard.get_output_port()


def _add_zero_action(builder, scenario: Scenario):
    """Adds ``zero_action`` (a zero torque for every joint) and returns its output port."""
    return builder.AddNamedSystem("zero_action", ConstantVectorSource(np.zeros(scenario.num_joints))).get_output_port()


def build_diagram(scenario: Scenario, *, loggers: bool = True, meshcat=None, viewer=None) -> AicDiagram:
    """Builds the scenario's whole diagram.

    Args:
        scenario: the experiment.
        loggers: loggers sampling every ``log_period`` seconds (every control step by
            default); False leaves them out, e.g. for a readable exported diagram.
        meshcat: a ``Meshcat`` to draw the run into, with the belief and goal ghosts
            (:func:`drake_aic.viewer.scene.add_visualization`); None (the default) adds no
            viewer and no drawing systems.
        viewer: a :class:`drake_aic.viewer.scene.ViewerConfig` (default: its defaults).

    ``scenario`` may also be a shipped scenario's name or a YAML file. Either way it goes
    through the one validation first (:func:`drake_aic.config.loading.check_scenario`), so
    a Scenario built or changed in code reaches Drake only when it is valid.
    """
    from drake_aic.config.loading import check_scenario, load_scenario

    s = load_scenario(scenario) if isinstance(scenario, str) else check_scenario(scenario, quiet=True)
    builder = DiagramBuilder()
    plant_ports = add_plant(builder, s, drawn=meshcat is not None)
    sensed = add_sensor(builder, plant_ports.state, s)
    target = add_target_source(builder, s)
    # What the controllers read: the sensed observation, through the fault layer when the
    # scenario has one (faults injected; a non-finite sample held as a dropout), and refused
    # by the guard if it is still not finite.
    observation = sensed
    rejected = None
    if s.has_fault_layer:
        faults = add_sensor_faults(builder, sensed, s)
        observation = faults.GetOutputPort("observation")
        rejected = faults.GetOutputPort("sample_rejected")
    signals = {"state": plant_ports.state, "observation": observation, "target": target}
    if rejected is not None:
        signals.update(fault_active=faults.GetOutputPort("fault_active"), sample_rejected=rejected)
    if s.controller != "none":
        labels = observation_labels(s.num_joints)
        observation = add_finite_guard(builder, "observation_guard", observation, "observation", labels)

    if s.controller in ("aic", "uaic"):
        if s.controller == "aic":
            controller, monitor = add_aic_controller(builder, s, observation, target, rejected)
        else:
            estimator, controller, monitor = _add_uaic(builder, s, observation, target, rejected)
        actuation = controller.GetOutputPort("actuation")
        if monitor is not None:
            signals.update(
                fault_residuals=monitor.GetOutputPort("residuals"),
                kinematic_residuals=monitor.GetOutputPort("kinematic_residuals"),
                kinematic_alarm=monitor.GetOutputPort("kinematic_alarm"),
                channel_health=monitor.GetOutputPort("channel_health"),
                sensor_health=monitor.GetOutputPort("sensor_health"),
                fault_detections=monitor.GetOutputPort("detections"),
            )
            if s.faults.response == "exclude":
                signals["applied_precision"] = monitor.GetOutputPort("sensory_precision")
        if s.faults.response == "safe_stop":
            hold = builder.AddNamedSystem("safe_stop", SafeHold(s.num_joints, s.per_joint("faults.safe_stop_damping")))
            builder.Connect(actuation, hold.GetInputPort("command"))
            builder.Connect(observation, hold.GetInputPort("observation"))
            builder.Connect(monitor.GetOutputPort("stop_requested"), hold.GetInputPort("stop_requested"))
            # The hold damps on o' unless o' itself is suspect (the kinematic alarm cannot say which channel lies).
            builder.Connect(monitor.GetOutputPort("channel_health"), hold.GetInputPort("sensor_health"))
            actuation = hold.GetOutputPort("actuation")
            signals["stop_requested"] = monitor.GetOutputPort("stop_requested")
        if s.controller == "aic":
            # Every port the controller exports (blocks: linear has no free_energy: F is quadratic
            # in the errors), the action after the safe stop when there is one.
            for name in ("belief", "prediction_errors", "free_energy", "actuation", "clipped_steps",
                         "equivalent_pid_gains", "sensory_precision", "tau_inverse"):
                if controller.HasOutputPort(name):
                    signals[name] = actuation if name == "actuation" else controller.GetOutputPort(name)
        else:
            signals.update(
                belief=estimator.GetOutputPort("belief"),
                prediction_errors=estimator.GetOutputPort("prediction_errors"),
                **({"free_energy": estimator.GetOutputPort("free_energy")} if estimator.HasOutputPort("free_energy") else {}),
                actuation=actuation,
                integral=controller.GetOutputPort("integral"),
                clamped_steps=controller.GetOutputPort("clamped_steps"),
            )
    elif s.controller == "mrac":
        from drake_aic.runs.uaic_mrac import add_mrac

        controller = add_mrac(builder, s, observation, _add_desired_state(builder, s.num_joints, target))
        actuation = signals["actuation"] = controller.GetOutputPort("actuation")
        signals["reference_state"] = controller.GetOutputPort("reference_state")
    elif s.controller == "none":
        actuation = signals["actuation"] = _add_zero_action(builder, s)
    elif s.controller == "inverse_dynamics":
        controller = add_inverse_dynamics_controller(builder, s, plant_ports, observation, target)
        actuation = signals["actuation"] = controller.get_output_port_control()
    else:
        actuation = add_drake_pid(builder, s, observation, target).get_output_port_control()
        signals["actuation"] = actuation

    if s.run.close_loop or s.controller == "none":
        builder.Connect(actuation, plant_ports.actuation)
    else:
        builder.Connect(_add_zero_action(builder, s), plant_ports.actuation)
    signals.update(plant_ports.reports)
    if meshcat is not None:
        from drake_aic.viewer.scene import ViewerConfig, add_visualization

        ghosts = add_visualization(
            builder, plant_ports, meshcat, config=viewer or ViewerConfig(), goal=target, belief=signals.get("belief")
        )

    channels = None
    if loggers:
        channels = ChannelLog(builder, signals, publish_period=s.run.time_step * s.log_every, num_joints=s.num_joints)
    diagram = builder.Build()
    diagram.set_name(f"aic_{s.robot.plant}")
    aic = AicDiagram(diagram=diagram, scenario=s, plant_ports=plant_ports, channels=channels,
                     ghosts=ghosts if meshcat else {})
    if s.faults.response == "safe_stop":
        aic.stop_checks.append(safe_stop_check(diagram.GetSubsystemByName("fault_monitor")))
    if math.isfinite(s.faults.sensor_loss_stop) and "sample_rejected" in signals:
        aic.stop_checks.append(sensor_loss_check(signals["sample_rejected"], s.num_joints, s.faults.sensor_loss_stop,
                                                 s.run.time_step))
    if s.faults.belief_limit_stop:
        plant = plant_ports.plant
        aic.stop_checks.append(belief_limit_check(signals["belief"], s.num_joints, plant.GetPositionLowerLimits(),
                                                  plant.GetPositionUpperLimits()))
    return aic
