"""The scenario: every number of an experiment, as typed groups that travel whole.

A :class:`Scenario` is the controller's name and eight groups, each a dataclass that the
code consuming it receives whole: ``robot`` (the plant, its start and its imperfections),
``task`` (the goal), ``aic`` and ``learning`` (the controller's own parameters,
:class:`~drake_aic.aic.params.AicParams` and :class:`~drake_aic.aic.params.LearningParams`),
``gains`` (Drake's controllers), ``sensor``, ``faults`` and ``run``. In YAML and on the
command line a field is named by its group: ``aic.kappa_mu``, ``run.duration``
(``--set aic.kappa_mu=10``).

Every gain, precision, bound and limit is a list: one element means that value on every
joint (times I), n elements give one value per joint (:meth:`Scenario.per_joint`). In
YAML a plain scalar is accepted for a list field and read as a one-element list.
"""

import contextvars
import dataclasses
import math
from dataclasses import dataclass, field
from typing import List, Mapping, Optional

import numpy as np

from drake_aic.aic.params import AicParams, LearningParams, per_joint
from drake_aic.aic.unbiased import UaicParams
from drake_aic.mrac.adaptation import MracParams
from drake_aic.plants.arm import RobotModel
from drake_aic.plants.franka_effects import ROBOTS, FrankaEffects

#: The plants and their number of joints (arm: as many as its RobotModel controls).
PLANTS = {"msd": 1, "panda": 7, "arm": None}
#: step: to task.target; pick_and_place: the baseline's schedule of the goals center, right,
#: release; goals: the robot's goals in the order of their names, each held for an equal share
#: of the duration.
TASKS = ("step", "pick_and_place", "goals")
CONTROLLERS = ("aic", "uaic", "mrac", "pid", "pd", "inverse_dynamics", "none")


def _list(*values):
    return field(default_factory=lambda: list(values))


@dataclass
class MassSpringDamper:
    """ẍ = (a − k1 x − k2 ẋ)/m (paper §IV-C)."""

    mass: float = 1.0
    stiffness: float = 1.0
    damping: float = 0.1


@dataclass
class RobotConfig:
    """The plant: which one, its start, its payload and (Panda) the real robot's imperfections.

    Attributes:
        plant: ``msd`` (the paper's mass-spring-damper), ``panda`` or ``arm`` (any arm from a
            URDF or SDF: the field ``arm``).
        msd: the mass-spring-damper's mass, stiffness and damping.
        arm: with plant: arm, its model file, controlled joints, base, goals and limits
            (:class:`~drake_aic.plants.arm.RobotModel`).
        payload_mass: kg in the Panda's hand, unknown to its gravity compensation.
        initial_position, initial_velocity: q(0), v(0).
        effects: the real robot's imperfections as a preset, ``ideal`` (none) or
            ``franka_like`` (:mod:`drake_aic.plants.franka_effects`). Each field below
            left empty (null) takes the preset's value; a value given overrides it.
        torque_filter_hz: libfranka's low-pass cutoff (Hz), ``.inf`` = off.
        command_delay_steps: control steps the command reaches the joints late.
        friction: ``none`` | ``identified`` (Gaz et al. 2019) | ``residual``.
        friction_residual_fraction: s in (0, 1]: what the compensation leaves.
        gravity_model_error: e: the compensation's link masses × (1 + e).
        reflected_inertia: ``none`` | ``fr3`` (Franka's FR3 rotor inertia × gear ratio²,
            on each JointActuator).
    """

    plant: str = "msd"
    msd: MassSpringDamper = field(default_factory=MassSpringDamper)
    arm: RobotModel = field(default_factory=RobotModel)
    payload_mass: float = 0.0
    initial_position: List[float] = _list(0.0)
    initial_velocity: List[float] = _list(0.0)
    effects: str = "ideal"
    torque_filter_hz: Optional[float] = None
    command_delay_steps: Optional[int] = None
    friction: Optional[str] = None
    friction_residual_fraction: Optional[float] = None
    gravity_model_error: Optional[float] = None
    reflected_inertia: Optional[str] = None


#: The FrankaEffects fields a scenario may set in its ``robot`` group (each one there).
EFFECT_FIELDS = tuple(f.name for f in dataclasses.fields(FrankaEffects))


@dataclass
class TaskConfig:
    """What the robot is asked to do.

    Attributes:
        kind: ``step`` (hold ``target`` from t = 0), ``pick_and_place`` (the baseline's goal
            schedule: the Panda, or an arm with those goals) or ``goals`` (the robot's goals
            in the order of their names, each for an equal share of the run).
        target: μ_d of the step task.
        segment_length: the pick-and-place's schedule: each of the baseline's five goals
            (Center, Right, Center, Release, Center) held this long (s; the baseline: 6).
        start: where the arm is at t = 0: ``home`` (``robot.initial_position``) or
            ``center`` (already at the plant's Center goal).
    """

    kind: str = "step"
    target: List[float] = _list(1.0)
    segment_length: float = 6.0
    start: str = "home"


@dataclass
class GainsConfig:
    """The gains of Drake's controllers.

    ``controller: pid | pd``: N·m/rad, N·m/(rad·s), N·m·s/rad; empty = the AIC's
    equivalent gains. ``controller: inverse_dynamics``: the acceleration gains of
    q̈* = kp e + ki ∫e + kd ė (1/s², 1/s³, 1/s); kp and kd required, ki empty = 0.
    """

    kp: List[float] = field(default_factory=list)
    ki: List[float] = field(default_factory=list)
    kd: List[float] = field(default_factory=list)


@dataclass
class SensorConfig:
    """The joint sensors: o = q + w, o' = v + w', w ~ N(0, noise_std²)."""

    noise_std: List[float] = _list(0.0)


@dataclass
class SensorFault:
    """One injected sensor fault (see :mod:`drake_aic.faults.sensor_faults` for each kind's formula)."""

    kind: str = "bias"  # nan | dropout | stuck | outlier | bias | drift | noise_burst
    channel: str = "position"  # position (o) | velocity (o')
    joints: List[int] = _list(1)  # joint numbers, 1..n
    start: float = 0.0  # s, a multiple of run.time_step
    duration: float = math.inf  # s, a multiple of run.time_step; .inf = to the end of the run
    # bias: offset; drift: rate (per s); outlier: spike size; noise_burst: std; dropout:
    # probability that a sample is lost (0 < p <= 1); nan and stuck: unused, must be 0.
    magnitude: float = 0.0


@dataclass
class FaultsConfig:
    """Sensor faults, their detection and the response. With no faults, response ``none``
    and ``monitor: false``, the diagram is exactly the fault-free one.

    Attributes:
        injected: the faults injected between the sensor and the controllers.
        response: ``none`` (detect and log), ``exclude`` (gate a flagged channel's
            precision) or ``safe_stop`` (hold the arm; controller: aic only).
        monitor: add the FaultMonitor without faults (e.g. to count false alarms).
        window: s, the time constant of the residual's exponential window.
        threshold: the residual thresholds [position, velocity].
        arm_time: s before the monitor may flag (the initial belief's transient).
        safe_stop_damping: N·s/m or N·m·s/rad, joint damping while held.
        belief_limit_stop: end the run as ``fault_stopped`` when the belief μ of a joint
            leaves the plant's joint limits (whatever the response: with ``none`` a fault
            that drags the belief away still stops the run). controller: aic or uaic, on a
            plant with joint limits (panda, arm).
        sensor_loss_stop: s; end the run as ``fault_stopped`` once a sensor channel has
            given no valid sample (each one rejected: non-finite, or lost to a dropout)
            for this long, whatever the response (a blind joint is not controlled: the
            belief holds the last valid sample while the arm moves). ``.inf``: never.
            Needs the fault layer (faults injected or ``monitor: true``).
    """

    injected: List[SensorFault] = field(default_factory=list)
    response: str = "none"
    monitor: bool = False
    window: float = 0.05
    threshold: List[float] = _list(0.01, 0.05)
    arm_time: float = 1.0
    safe_stop_damping: List[float] = _list(5.0)
    belief_limit_stop: bool = False
    sensor_loss_stop: float = math.inf


@dataclass
class RunConfig:
    """How the run is stepped, logged and bounded.

    Attributes:
        time_step: s, the control period (and the plant's step).
        duration: s, a whole multiple of time_step.
        close_loop: False: estimation only, zero torque on the plant.
        log_period: s between logged samples; 0 = every control step.
        max_log_gib: a run whose logs would take more than this is refused before it
            starts; ``.inf`` lifts the limit.
        seed: the sensor noise's and the faults' random seed.
    """

    time_step: float = 1e-3
    duration: float = 15.0
    close_loop: bool = True
    log_period: float = 0.0
    max_log_gib: float = 2.0
    seed: int = 0


#: True while the typed loader builds a Scenario field by field (it is checked once whole).
UNCHECKED = contextvars.ContextVar("drake_aic_scenario_unchecked", default=False)

#: The groups of a Scenario, by field name.
GROUPS = {
    "robot": RobotConfig,
    "task": TaskConfig,
    "aic": AicParams,
    "learning": LearningParams,
    "uaic": UaicParams,
    "mrac": MracParams,
    "gains": GainsConfig,
    "sensor": SensorConfig,
    "faults": FaultsConfig,
    "run": RunConfig,
}


@dataclass
class Scenario:
    """One experiment: the controller and its groups (see the module docstring).

    Attributes:
        controller: ``aic`` | ``uaic`` (the unbiased AIC; its group ``uaic``) | ``mrac``
            (Pezzato et al.'s MRAC; its group ``mrac``) | ``pid`` | ``pd`` (Drake's
            PidController; pd has ki = 0) |
            ``inverse_dynamics`` (Drake's InverseDynamicsController, computed torque;
            needs gains.kp, gains.kd) | ``none`` (zero torque).
    """

    controller: str = "aic"
    robot: RobotConfig = field(default_factory=RobotConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    aic: AicParams = field(default_factory=AicParams)
    learning: LearningParams = field(default_factory=LearningParams)
    # controller: uaic and mrac: a published preset and any field over it
    # (drake_aic/aic/unbiased.py, drake_aic/mrac/adaptation.py).
    uaic: UaicParams = field(default_factory=UaicParams)
    mrac: MracParams = field(default_factory=MracParams)
    gains: GainsConfig = field(default_factory=GainsConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self):
        # Scenario(...) and dataclasses.replace go through the one validation (numpy values
        # become Python numbers and lists); the typed loader's own construction is checked
        # once it is whole (drake_aic.config.loading.scenario_from_dict).
        if not UNCHECKED.get():
            from drake_aic.config.loading import check_scenario

            check_scenario(self, in_place=True)

    # ------------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        r = self.robot
        return len(r.arm.joints) if r.plant == "arm" else PLANTS[r.plant]

    @property
    def num_steps(self) -> int:
        return int(round(self.run.duration / self.run.time_step))

    @property
    def log_every(self) -> int:
        """Control steps between logged samples (1 = every step)."""
        r = self.run
        return 1 if r.log_period == 0 else int(round(r.log_period / r.time_step))

    @property
    def has_fault_layer(self) -> bool:
        """Whether the diagram gets the SensorFaults block (and, with aic, the FaultMonitor)."""
        f = self.faults
        return bool(f.injected) or f.response != "none" or f.monitor

    @property
    def pid_joints(self) -> np.ndarray:
        """Mask of joints in the τ⁻¹ → ∞ (PID) limit."""
        return np.isinf(self.per_joint("aic.tau_inv"))

    @property
    def franka_effects(self) -> FrankaEffects:
        """The robot's imperfections: the ``robot.effects`` preset with the fields given over it."""
        preset = ROBOTS[self.robot.effects]
        given = {name: getattr(self.robot, name) for name in EFFECT_FIELDS if getattr(self.robot, name) is not None}
        return dataclasses.replace(preset, **given)

    def field(self, name: str):
        """The value of the dotted field ``name`` (``aic.kappa_mu``)."""
        value = self
        for part in name.split("."):
            value = getattr(value, part)
        return value

    def per_joint(self, name: str) -> np.ndarray:
        """The dotted field ``name`` (``aic.kappa_mu``) as an n-vector (one value broadcast to n)."""
        group, _, leaf = name.rpartition(".")
        return per_joint(self.field(group) if group else self, leaf, self.num_joints)

    def resolved(self) -> dict:
        """Every field, per-joint lists expanded to n, non-finite numbers as strings (JSON-safe)."""
        from drake_aic.config.loading import json_safe

        out = dataclasses.asdict(self)
        for name in PER_JOINT:
            group, leaf = name.split(".")
            if len(out[group][leaf]) > 0:
                out[group][leaf] = self.per_joint(name).tolist()
        return json_safe(out)

    def replace(self, changes: Mapping | None = None, /, **groups) -> "Scenario":
        """A validated copy with ``changes`` (dotted fields → values, e.g.
        ``{"run.duration": 3.0, "aic.kappa_mu": [10.0]}``) and whole ``groups``
        (``aic=AicParams(...)``) applied, loaded again through the typed loader."""
        from drake_aic.config.loading import apply

        if groups:
            token = UNCHECKED.set(True)
            try:
                base = dataclasses.replace(self, **groups)
            finally:
                UNCHECKED.reset(token)
        return apply(base if groups else self, changes or {})


def _per_joint_fields(*, presets: bool = False) -> tuple:
    names = []
    for group, schema in GROUPS.items():
        if group in ("uaic", "mrac") and not presets:  # per joint once resolved over their preset (their own checks)
            continue
        for f in dataclasses.fields(schema):
            if f.name in ("learn", "injected", "threshold"):
                continue
            if "List[float]" in str(f.type):
                names.append(f"{group}.{f.name}")
    return tuple(names)


#: The per-joint fields, dotted (``aic.kappa_mu``).
PER_JOINT = _per_joint_fields()
#: Every list-of-numbers field where a single number means a one-element list (PER_JOINT and
#: the u-AIC's and MRAC's gains, which their presets resolve per joint).
SCALAR_LISTS = _per_joint_fields(presets=True)


#: Where every field of the flat scenario of drake-aic ≤ 0.1 went.
MOVED = {
    "plant": "robot.plant", "msd": "robot.msd", "arm": "robot.arm", "payload_mass": "robot.payload_mass",
    "initial_position": "robot.initial_position", "initial_velocity": "robot.initial_velocity",
    "torque_filter_hz": "robot.torque_filter_hz", "command_delay_steps": "robot.command_delay_steps",
    "friction": "robot.friction", "friction_residual_fraction": "robot.friction_residual_fraction",
    "gravity_model_error": "robot.gravity_model_error", "reflected_inertia": "robot.reflected_inertia",
    "target": "task.target",
    **{k: f"aic.{k}" for k in (
        "kappa_mu", "kappa_a", "sigma_mu_inv", "sigma_mu_prime_inv", "sigma_o_inv", "sigma_o_prime_inv", "tau_inv",
        "log_det_terms", "action_limit", "action_belief", "blocks", "initial_mu", "initial_mu_prime", "initial_mu_pp",
        "initial_action")},
    **{k: f"learning.{k}" for k in ("learn", "kappa_sigma", "kappa_tau", "tau_inv_min", "precision_min", "precision_max")},
    "kp": "gains.kp", "ki": "gains.ki", "kd": "gains.kd",
    "noise_std": "sensor.noise_std",
    "fault_response": "faults.response", "fault_monitor": "faults.monitor", "fault_window": "faults.window",
    "fault_threshold": "faults.threshold", "fault_arm_time": "faults.arm_time",
    "safe_stop_damping": "faults.safe_stop_damping",
    **{k: f"run.{k}" for k in ("time_step", "duration", "close_loop", "log_period", "max_log_gib", "seed")},
}
#: Flat fields whose name is now a group's: moved when given a value that is not a mapping.
MOVED_INTO_GROUP = {"robot": "robot.effects", "task": "task.kind", "faults": "faults.injected"}
