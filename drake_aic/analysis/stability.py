"""Where the AIC is stable: the closed loop linearized by Drake at the goal equilibrium.

For a scenario, :func:`linearize` builds the scenario's whole diagram (plant, gravity
compensation and torque limiter for the Panda, sensor, target, estimator, controller,
learner) with the sensor noise off and the learner **frozen at its initial values**
(``learn: []``: Σ_o⁻¹, Σ_o'⁻¹ and τ⁻¹ are constants of the linearization, their
scenario values), converts it with ``ToAutoDiffXd()``, and differentiates one step of
the discrete system the simulator steps,

    x_{k+1} = f(x_k),   A = ∂f/∂x at x*,

at the goal equilibrium x*: q = μ = μ_d, q̇ = μ' = μ'' = 0, the controller's action
equal to the torque that holds the plant still there (for the Panda: what the gravity
compensation does not already supply; for the msd: the spring force k μ_d), the torque
limiter's last torque equal to that total torque, every counter at zero. Every discrete
group of the AutoDiffXd context is seeded with ``InitializeAutoDiff`` of the stacked
state, and A is ``ExtractGradient`` of the stacked ``EvalUniquePeriodicDiscreteUpdate``
(Drake's ``Linearize`` accepts a discrete system with one discrete state group only; this
loop has six or seven). Everything the blocks compute is differentiated, nothing is
written twice.

Limits: at x* no clip is active (the action and the torque are strictly inside their
limits, checked), so the linearization is the loop **inside the limits**: the effort
clips and the torque limiter's rate limit (|Δτ| ≤ 1000 N·m/s · h) are smooth identities
there and do not appear in A. A loop the map calls unstable grows until a limit acts;
what happens then (a limit cycle against the torque limits) is outside this analysis.

Contact. The equilibrium must be contact-free (checked in float: no penetrating pair);
there the contact forces and their first derivatives are zero, so the AutoDiffXd context
filters every collision pair (Drake's penetration queries do not support AutoDiffXd for
mesh shapes); the finite-difference test of one float step, with contact on, checks it.

States that do not move. Some states are copied unchanged by every step whatever the
perturbation: the frozen learner's Σ_o⁻¹, Σ_o'⁻¹, τ⁻¹ and the step counters (the
controller's clip counts, the limiter's limit counts). Their rows of A are exact unit
rows, so each contributes an eigenvalue λ = 1 that says nothing about stability. The
rule: a state is *moving* unless its row of A equals the unit row exactly (nothing moves
it), or its column equals the unit column exactly (it moves nothing else: the u-AIC's
integral on a joint with K_i = 0); since the rows (or columns) of the non-moving set S are
unit rows (columns), A is block triangular after a permutation,
eig(A) = eig(A_MM) ∪ {1, …, 1}, and the **spectral radius** reported is ρ(A_MM), the
largest |λ| over the moving block M. ρ < 1: the equilibrium is asymptotically stable;
ρ > 1: a perturbation grows.

Modes. Each eigenvalue z of A_MM maps to the continuous rate s = ln(z)/h: decay rate
−Re s (1/s), frequency |Im s|/2π (Hz), damping ratio ζ = −Re s/|s|. The *slowest* mode
has the largest |z|; the *least-damped* one the smallest ζ among oscillatory modes. For
the Panda, the joint that dominates a mode is the one with the largest share of the
mode's participation factors |l_ik r_ik| (right and left eigenvectors, lᵀr = 1;
Pérez-Arriaga, Verghese and Schweppe, IEEE Trans. PAS 1982), which do not depend on the
units of the states; state i belongs to joint i mod n of its block (every block of this
loop stacks per-joint vectors).

For the pick-and-place task the target moves between goals; each goal is an
equilibrium, and :func:`linearize_scenario` linearizes at every goal of the schedule and
reports the worst. :func:`stability_map` does it over a grid of scenario fields;
:mod:`drake_aic.analysis.stability_maps` draws the maps.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph_
from pydrake.multibody.tree import MultibodyForces

from drake_aic.config import Scenario, validate
from drake_aic.runs.diagram import AicDiagram, build_diagram
from drake_aic.runs.status import excerpt
from drake_aic.runs.targets import named_goals, target_schedule

#: The controllers whose closed loop can be linearized (the MRAC with its adaptation frozen).
LINEARIZED = ("aic", "uaic", "mrac")
#: What every output says about the learner.
LEARNER_NOTE = (
    "learner frozen at its initial values (Σ_o⁻¹, Σ_o'⁻¹, τ⁻¹ of the scenario; learning off while linearizing)"
)
#: What every output says about the limits.
LIMITS_NOTE = (
    "linearized inside the limits: at the equilibrium no action clip, effort limit or torque-rate limit is active"
)


# ------------------------------------------------------------------ the linearization
def linearization_scenario(scenario: Scenario, goal=None) -> Scenario:
    """The scenario the loop is linearized for: the step task to ``goal`` (default: the
    scenario's target), no sensor noise, the learner frozen, the AIC closed loop, and the
    initial plant state and belief at the goal."""
    if scenario.controller not in LINEARIZED or not scenario.run.close_loop:
        raise ValueError(
            f"controller: stability needs the AIC, u-AIC or MRAC closed loop; got controller: {scenario.controller}, "
            f"run.close_loop: {scenario.run.close_loop}; allowed: controller: {' | '.join(LINEARIZED)} with "
            "run.close_loop: true"
        )
    goal = scenario.per_joint("task.target") if goal is None else np.asarray(goal, float)
    g = goal.tolist()
    return scenario.replace(
        {"aic.blocks": "reference",  # the TemplateSystem blocks: ToAutoDiffXd needs them
         "task.kind": "step", "task.target": g, "sensor.noise_std": [0.0], "learning.learn": [],
         "robot.initial_position": g, "robot.initial_velocity": [0.0], "aic.initial_mu": g,
         "aic.initial_mu_prime": [0.0], "aic.initial_mu_pp": [0.0], "aic.initial_action": [0.0]},
        # the MRAC with its adaptation frozen: the sums keep their initial values (0)
        **({"mrac": dataclasses.replace(scenario.mrac, adaptation_frozen=True)} if scenario.controller == "mrac" else {}),
    )


def _holding_torque(plant, plant_context) -> np.ndarray:
    """The actuation u that holds the plant still at its context's state (v = 0):
    B u = −(the generalized forces of gravity and the force elements)."""
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(plant_context, forces)
    tau = plant.CalcInverseDynamics(plant_context, np.zeros(plant.num_velocities()), forces)
    u, *_ = np.linalg.lstsq(plant.MakeActuationMatrix(), tau, rcond=None)
    return u


def _has(diagram, name) -> bool:
    return any(s.get_name() == name for s in diagram.GetSystems())


def equilibrium_context(aic: AicDiagram, goal=None):
    """A root context of ``aic`` (built from :func:`linearization_scenario`) at the
    equilibrium at ``goal`` (default: the scenario's target): target, plant and belief at
    the goal, the action that holds the plant there, the torque limiter's last torque equal
    to the total torque. Raises ValueError when the holding torque lies outside
    ``action_limit`` (no equilibrium inside the limits)."""
    s = aic.scenario
    context = aic.create_context()
    plant = aic.plant_ports.plant
    if goal is not None:  # the same diagram at another goal: the step target is a ConstantVectorSource
        goal = np.asarray(goal, float)
        target = aic.system("target")
        target.get_mutable_source_value(target.GetMyMutableContextFromRoot(context)).SetFromVector(goal)
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), goal)
        _belief_at(aic, context, goal)
    u = _holding_torque(plant, plant.GetMyContextFromRoot(context))
    controller = aic.system("controller")
    controller_context = controller.GetMyMutableContextFromRoot(context)
    a = controller.GetOutputPort("actuation").Eval(controller_context)  # the controller's torque now
    if _has(aic.diagram, "torque_limiter"):
        from drake_aic.plants.torque_limiter import set_initial_torque

        limiter = aic.system("torque_limiter")
        limiter_context = limiter.GetMyMutableContextFromRoot(context)
        set_initial_torque(limiter, limiter_context, u)
        request = limiter.get_torque_request_input_port().Eval(limiter_context)
        effort = limiter.effort_limits
        if np.any(np.abs(u) >= effort):
            raise ValueError(f"target: holding it needs the torque {u.tolist()}, beyond the effort limits {effort.tolist()}")
    else:
        request = plant.get_actuation_input_port().Eval(plant.GetMyContextFromRoot(context))
    a_eq = u - (request - a)  # the torque path adds (request − a) to the controller's action
    limit = s.per_joint("aic.action_limit")
    if np.any(np.abs(a_eq) >= limit):
        raise ValueError(
            f"action_limit: holding the target needs the action {a_eq.tolist()}, not strictly inside "
            f"action_limit {limit.tolist()}; allowed: an action_limit above it"
        )
    _hold_with(aic, controller_context, a_eq)
    return context


def _belief_at(aic: AicDiagram, context, goal) -> None:
    """The estimator's (the AIC's, the u-AIC's) or the MRAC's reference state at rest at ``goal``."""
    n, zero = len(goal), np.zeros(len(goal))
    if aic.scenario.controller == "mrac":
        from drake_aic.mrac.adaptation import MracState

        controller_context = aic.system("controller").GetMyMutableContextFromRoot(context)
        x = MracState.from_vector(controller_context.get_discrete_state(0).CopyToVector(), n)
        controller_context.SetDiscreteState(0, x._replace(q_r=goal, dq_r=zero).stacked())
        return
    estimator_context = aic.system("estimator").GetMyMutableContextFromRoot(context)
    if aic.scenario.controller == "uaic":  # [μ; μ'] and the previous belief [μ⁻; μ'⁻]
        estimator_context.SetDiscreteState(0, np.concatenate([goal, zero]))
        estimator_context.SetDiscreteState(1, np.concatenate([goal, zero]))
    else:
        estimator_context.SetDiscreteState(0, np.concatenate([goal, zero, zero]))  # μ, μ', μ''


def _hold_with(aic: AicDiagram, controller_context, torque) -> None:
    """Sets the controller's state so that at rest on the goal it outputs ``torque``: the AIC's
    action a; the u-AIC's integral I = torque / K_i (u = K_i I there); the MRAC's
    integral x = torque / α2 (u = α2 x there, the sums frozen at 0)."""
    s = aic.scenario
    if s.controller == "aic":
        controller_context.SetDiscreteState(0, torque)
        return
    group, field_name = ("uaic", "ki") if s.controller == "uaic" else ("mrac", "alpha2")
    gain = np.broadcast_to(np.asarray(getattr(getattr(s, group).resolved(), field_name), float), torque.shape)
    if np.any((gain == 0) & (np.abs(torque) > 1e-9)):  # the Panda's gravity compensation leaves ~0
        raise ValueError(f"{group}.{field_name}: {gain.tolist()} cannot hold the torque {torque.tolist()} at the goal "
                         f"(no equilibrium there without it); allowed: {group}.{field_name} > 0 on those joints")
    state = np.divide(torque, gain, out=np.zeros_like(torque), where=gain != 0)
    if s.controller == "uaic":
        limit = np.broadcast_to(np.asarray(s.uaic.resolved().integral_limit, float), state.shape)
        if np.any(np.abs(state) >= limit):
            raise ValueError(f"uaic.integral_limit: holding the target needs the integral {state.tolist()}, not "
                             f"strictly inside {limit.tolist()}; allowed: a larger integral_limit")
        controller_context.SetDiscreteState(0, state)
        return
    from drake_aic.mrac.adaptation import MracState

    x = MracState.from_vector(controller_context.get_discrete_state(0).CopyToVector(), len(torque))
    controller_context.SetDiscreteState(0, x._replace(integral=state).stacked())


def _check_no_contact(aic: AicDiagram, context) -> None:
    """Raises ValueError when a collision pair penetrates at the equilibrium."""
    plant = aic.plant_ports.plant
    plant_context = plant.GetMyContextFromRoot(context)
    port = plant.get_geometry_query_input_port()
    if not port.HasValue(plant_context):
        return
    pairs = port.Eval(plant_context).ComputePointPairPenetration()
    if pairs:
        raise ValueError(
            f"target: the plant is in contact at the goal ({len(pairs)} penetrating pairs); "
            "the linearization needs a contact-free equilibrium"
        )


def _filter_all_collisions(diagram_ad, context_ad) -> None:
    """Filters every collision pair in the AutoDiffXd context: contact has no first-order
    effect at a contact-free equilibrium (checked in float by :func:`_check_no_contact`),
    and Drake's penetration queries do not support AutoDiffXd for mesh (Convex) shapes."""
    for system in diagram_ad.GetSystems():
        if isinstance(system, SceneGraph_[AutoDiffXd]):
            ids = system.model_inspector().GetAllGeometryIds()
            if ids:
                manager = system.collision_filter_manager(system.GetMyMutableContextFromRoot(context_ad))
                manager.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))


def stacked_discrete_state(context) -> np.ndarray:
    xd = context.get_discrete_state()
    return np.concatenate([xd.get_vector(i).CopyToVector() for i in range(xd.num_groups())])


def set_stacked_discrete_state(context, x) -> None:
    xd = context.get_mutable_discrete_state()
    offset = 0
    for i in range(xd.num_groups()):
        size = xd.get_vector(i).size()
        xd.get_mutable_vector(i).SetFromVector(x[offset : offset + size])
        offset += size


def step(diagram, context) -> np.ndarray:
    """x_{k+1}: the stacked result of one periodic discrete update of every block."""
    values = diagram.EvalUniquePeriodicDiscreteUpdate(context)
    return np.concatenate([values.get_vector(i).CopyToVector() for i in range(values.num_groups())])


def _state_labels(diagram, context, n):
    """(label, joint) of every element of the stacked discrete state, in its order."""
    from drake_aic.aic.aic_controller import AicController

    labels, joints = [], []
    # The AIC's blocks by their own names (estimator, controller, learner), in the root's order.
    systems = [inner for system in diagram.GetSystems()
               for inner in (system.GetSystems() if isinstance(system, AicController) else [system])]
    for system in systems:
        sub = system.GetMyContextFromRoot(context)
        for g in range(sub.num_discrete_state_groups()):
            size = sub.get_discrete_state(g).size()
            for k in range(size):
                labels.append(f"{system.get_name()}[{g}][{k}]")
                joints.append(k % n if size % n == 0 else -1)
    return labels, np.array(joints)


@dataclass
class Mode:
    """One eigenvalue z of the moving block and what it means at the step h."""

    eigenvalue: complex
    magnitude: float
    rate: float  # Re ln(z)/h (1/s): < 0 decays, > 0 grows
    frequency: float  # |Im ln(z)/h| / 2π (Hz)
    damping_ratio: float  # −Re s/|s| (1 for a real positive z)
    dominant_joint: int  # 1-based
    joint_participation: np.ndarray  # share of each joint, sums to 1


@dataclass
class Linearization:
    """A of one step at the goal equilibrium, and its spectrum over the moving states."""

    scenario: Scenario  # the linearized scenario (step to the goal, noise off, learner frozen)
    A: np.ndarray
    x_eq: np.ndarray
    labels: list
    joints: np.ndarray
    moving: np.ndarray  # bool per state: False where its row or its column of A is exactly a unit one
    eigenvalues: np.ndarray  # of the moving block
    participation: np.ndarray  # modes × joints
    seconds: float  # wall time of the linearization

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.eigenvalues))) if self.eigenvalues.size else 0.0

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    def mode(self, k: int) -> Mode:
        z = complex(self.eigenvalues[k])
        h = self.scenario.run.time_step
        s = np.log(z) / h if z != 0 else complex(-np.inf, 0.0)
        mag = abs(s)
        zeta = -s.real / mag if np.isfinite(mag) and mag > 0 else 1.0
        share = self.participation[k]
        return Mode(
            eigenvalue=z,
            magnitude=abs(z),
            rate=float(s.real),
            frequency=float(abs(s.imag) / (2 * math.pi)),
            damping_ratio=float(zeta),
            dominant_joint=int(np.argmax(share)) + 1,
            joint_participation=share,
        )

    def slowest_mode(self) -> Mode:
        """The mode with the largest |z| (the slowest decay, or the fastest growth)."""
        return self.mode(int(np.argmax(np.abs(self.eigenvalues))))

    def least_damped_mode(self) -> Mode | None:
        """The oscillatory mode (Im z > 0) with the smallest damping ratio; None if none."""
        oscillatory = [k for k, z in enumerate(self.eigenvalues) if z.imag > 1e-12 * max(1.0, abs(z))]
        if not oscillatory:
            return None
        return min((self.mode(k) for k in oscillatory), key=lambda m: m.damping_ratio)


def _participation(A_mm, joints, n):
    """Eigenvalues of A_mm and, per mode, each joint's share of |l_ik r_ik| (lᵀr = 1)."""
    z, right = np.linalg.eig(A_mm)
    left = np.linalg.inv(right)  # rows: left eigenvectors normalized so that lᵀr = 1
    p = np.abs(right * left.T)  # p[i, k] = |r_ik l_ki|
    share = np.zeros((len(z), n))
    for j in range(n):
        share[:, j] = p[joints == j].sum(axis=0)
    total = share.sum(axis=1, keepdims=True)
    return z, share / np.where(total > 0, total, 1.0)


def linearize(scenario: Scenario, goal=None) -> Linearization:
    """The closed loop of ``scenario`` linearized at the equilibrium at ``goal`` (default
    the scenario's target); see the module docstring for the what and the rule."""
    return linearize_goals(scenario, {"goal": goal})["goal"]


def linearize_goals(scenario: Scenario, goals: dict) -> dict:
    """:func:`linearize` at each of ``goals`` (name → goal, None for the scenario's
    target), building and converting the diagram once."""
    start = time.perf_counter()
    first = next(iter(goals.values()))
    s = linearization_scenario(scenario, first)
    aic = build_diagram(s, loggers=False)
    diagram_ad = aic.diagram.ToAutoDiffXd()
    context_ad = diagram_ad.CreateDefaultContext()
    out = {}
    for name, goal in goals.items():
        context = equilibrium_context(aic, None if goal is None else goal)
        x_eq = stacked_discrete_state(context)
        _check_no_contact(aic, context)
        context_ad.SetTimeStateAndParametersFrom(context)
        _filter_all_collisions(diagram_ad, context_ad)
        set_stacked_discrete_state(context_ad, InitializeAutoDiff(x_eq).ravel())
        x_next = step(diagram_ad, context_ad)
        A = ExtractGradient(x_next)
        values = np.array([v.value() for v in x_next])
        moved = ~np.isclose(values, x_eq, rtol=1e-9, atol=1e-9)  # τ⁻¹ = inf stays inf
        if np.any(moved):
            raise RuntimeError(f"not an equilibrium: one step moves {np.flatnonzero(moved).tolist()} by {(values - x_eq)[moved]}")
        n = s.num_joints
        labels, joints = _state_labels(aic.diagram, context, n)
        unit = np.eye(len(x_eq))
        # left out: a state nothing moves (a unit row) or that moves nothing (a unit column)
        moving = ~(np.all(A == unit, axis=1) | np.all(A == unit, axis=0))
        eigenvalues, participation = _participation(A[np.ix_(moving, moving)], joints[moving], n)
        out[name] = Linearization(
            scenario=s if goal is first else linearization_scenario(scenario, goal),
            A=A,
            x_eq=x_eq,
            labels=labels,
            joints=joints,
            moving=moving,
            eigenvalues=eigenvalues,
            participation=participation,
            seconds=time.perf_counter() - start,
        )
        start = time.perf_counter()
    return out


def goals(scenario: Scenario) -> dict:
    """The equilibria of the scenario's task, by name: its target for the step task, every
    distinct goal of the schedule for pick-and-place and the goals task."""
    if scenario.task.kind == "step":
        return {"target": scenario.per_joint("task.target")}
    _, values = target_schedule(scenario)
    out = {}
    for column in values.T:
        name = next((k for k, g in named_goals(scenario).items() if np.array_equal(g, column)), None)
        out.setdefault(name or f"goal{len(out)}", column)
    return out


def linearize_scenario(scenario: Scenario) -> tuple[str, Linearization, dict]:
    """Linearizes at every goal of the task; returns (worst goal, its linearization, the
    spectral radius at each goal)."""
    results = linearize_goals(scenario, goals(scenario))
    radii = {name: r.spectral_radius for name, r in results.items()}
    worst = max(radii, key=radii.get)
    return worst, results[worst], radii


# ------------------------------------------------------------------ grids and maps
def replace_field(scenario: Scenario, key: str, value) -> Scenario:
    """``scenario`` with the dotted field ``key`` (``aic.tau_inv``, ``robot.msd.mass``) set to
    ``value`` (a scalar goes into a per-joint field as a one-element list), validated."""
    return scenario.replace({key: value})


def parse_grid(items) -> dict:
    """``["tau_inv=0.5,1,2", "sigma_mu_inv=0.1,0.5"]`` → {"tau_inv": [0.5, 1, 2], ...}
    (the sweep's :func:`~drake_aic.runs.sweep.parse_grid_axis`; a map's values are numbers,
    ``.inf`` allowed, each kept as given: an integer stays an integer, as with ``--set``).
    A value given twice and a ``robot.plant`` axis are refused."""
    from drake_aic.runs.sweep import parse_grid_axis

    grid = {}
    for item in items or []:
        key, values = parse_grid_axis(item)
        if not key or not values:
            raise ValueError(f"--grid: expected key=v1,v2,..., got {excerpt(item, 60)}")
        if key in grid:
            raise ValueError(f"--grid: '{key}' is given twice")
        if key == "robot.plant":
            raise ValueError("--grid robot.plant: a map linearizes one plant (the scenario's gains, limits and initial "
                             "state belong to it); allowed: one map per plant, each from its own scenario")
        for value in values:
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ValueError(f"--grid: {key} value {excerpt(value, 40)} is not a number; allowed: numbers (.inf for infinity)")
        twice = sorted({float(v) for v in values if sum(float(w) == float(v) for w in values) > 1})
        if twice:
            raise ValueError(f"--grid {key}: {excerpt(twice, 40)} given twice (the same point); allowed: distinct values")
        grid[key] = list(values)
    return grid


def grid_points(base: Scenario, grid: dict) -> list[tuple[dict, Scenario]]:
    """Every combination of the grid's values (the first key varies slowest), each one
    change of the scenario like ``--set`` (all of a point's fields at once), validated."""
    keys = list(grid)
    points = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        changes = dict(zip(keys, combo))
        points.append((changes, base.replace(changes)))
    return points


def evaluate(varied: dict, scenario: Scenario) -> tuple[dict, list[dict]]:
    """One table row (the varied fields, then the metrics at the worst goal) and the
    eigenvalues of that goal's moving block (see :func:`eigenvalue_table`)."""
    worst, lin, radii = linearize_scenario(scenario)
    slow, weak = lin.slowest_mode(), lin.least_damped_mode()
    out = dict(varied)
    out.update(
        spectral_radius=lin.spectral_radius,
        stable=lin.stable,
        worst_goal=worst,
        num_states=len(lin.x_eq),
        num_moving_states=int(lin.moving.sum()),
        slowest_abs_eigenvalue=slow.magnitude,
        slowest_rate=slow.rate,
        slowest_frequency_hz=slow.frequency,
        slowest_dominant_joint=slow.dominant_joint,
        least_damped_ratio=weak.damping_ratio if weak else math.nan,
        least_damped_frequency_hz=weak.frequency if weak else math.nan,
        least_damped_abs_eigenvalue=weak.magnitude if weak else math.nan,
        least_damped_dominant_joint=weak.dominant_joint if weak else 0,
        learner="frozen at initial values",
        seconds=lin.seconds,
    )
    if len(radii) > 1:
        out.update({f"spectral_radius_{name}": radius for name, radius in radii.items()})
    eigen = [dict(varied, goal=worst, **e) for e in eigenvalue_table(lin)]
    return out, eigen


def _evaluate_job(job):
    return evaluate(*job)


MIN_PARALLEL = 16  # jobs below which a process pool costs more than it saves


def evaluate_points(jobs, *, workers: int = 1) -> list[tuple[dict, list[dict]]]:
    """:func:`evaluate` over (varied, scenario) jobs, in order, on ``workers`` processes.
    One Panda linearization takes about 0.1 s (mostly building its diagram) and a worker
    process about 2 s to start (importing Drake), so fewer than ``MIN_PARALLEL`` jobs run
    here, serially."""
    jobs = list(jobs)
    if workers <= 1 or len(jobs) < MIN_PARALLEL:
        return [evaluate(*job) for job in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_evaluate_job, jobs, chunksize=max(1, len(jobs) // (4 * workers))))


def check_linearizable(scenario: Scenario) -> None:
    """ValueError (one line) for a scenario the linearization cannot take: a fault layer
    (injected faults, a response, the monitor) is events and thresholds, not a model."""
    if scenario.has_fault_layer:
        raise ValueError("faults: the stability map linearizes the fault-free loop, and this scenario has a fault layer "
                         f"(injected: {len(scenario.faults.injected)}, response: {scenario.faults.response}, monitor: "
                         f"{str(scenario.faults.monitor).lower()}); allowed: faults.injected: [], faults.response: none, "
                         "faults.monitor: false")


def stability_map(base: Scenario, grid: dict, *, workers: int = 1, eigenvalues: bool = False, max_runs: int | None = None):
    """A row per grid point (see :func:`evaluate`), in :func:`grid_points` order. With
    ``eigenvalues=True``, returns (rows, eigenvalue rows with the point's row index).
    The plan is sized before it is built (more than ``max_runs``, default 10,000 points,
    is refused with the numbers), and a scenario with a fault layer is refused."""
    from drake_aic.runs.sweep import check_plan_size, plan_size

    check_linearizable(base)
    if grid:
        sizes = " × ".join(str(len(v)) for v in grid.values())
        check_plan_size(plan_size(grid), max_runs, f"the map's grid {sizes}")
    jobs = grid_points(base, grid) if grid else [({}, validate(base))]
    for _, scenario in jobs:
        check_linearizable(scenario)
    results = evaluate_points(jobs, workers=workers)
    rows = [r for r, _ in results]
    if not eigenvalues:
        return rows
    return rows, [dict(point=i, **e) for i, (_, eig) in enumerate(results) for e in eig]


def boundary(scenario: Scenario, key: str, lo: float, hi: float, *, tol: float = 1e-4) -> float:
    """The value of ``key`` in [lo, hi] where ρ crosses 1 (bisection, relative ``tol``),
    ρ < 1 at ``lo`` and ρ > 1 at ``hi`` (or the reverse); NaN if ρ − 1 has one sign."""
    radius = lambda v: linearize_scenario(replace_field(scenario, key, v))[1].spectral_radius  # noqa: E731
    f_lo, f_hi = radius(lo) - 1.0, radius(hi) - 1.0
    if f_lo * f_hi > 0:
        return math.nan
    while hi - lo > tol * abs(hi):
        mid = 0.5 * (lo + hi)
        f_mid = radius(mid) - 1.0
        if (f_mid > 0) == (f_hi > 0):
            hi, f_hi = mid, f_mid
        else:
            lo, f_lo = mid, f_mid
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------ outputs
def write_table(rows: list[dict], out_dir: str, name: str = "stability") -> list[str]:
    """DIR/NAME.csv and DIR/NAME.parquet of the rows (columns in first-seen order)."""
    import pandas as pd

    from drake_aic.runs.outputs import write_table as write

    columns = list(dict.fromkeys(k for r in rows for k in r))
    return write(pd.DataFrame(rows, columns=columns), out_dir, name)


def eigenvalue_table(lin: Linearization) -> list[dict]:
    """Every eigenvalue of the moving block with its mode figures, slowest first."""
    order = np.argsort(-np.abs(lin.eigenvalues))
    out = []
    for k in order:
        m = lin.mode(int(k))
        out.append(
            dict(
                real=m.eigenvalue.real,
                imag=m.eigenvalue.imag,
                abs=m.magnitude,
                rate_per_s=m.rate,
                frequency_hz=m.frequency,
                damping_ratio=m.damping_ratio,
                dominant_joint=m.dominant_joint,
            )
        )
    return out


# ------------------------------------------------------------------ checks by simulation
def perturbation_response(scenario: Scenario, *, goal=None, delta=1e-4, duration=3.0, sample_every=10):
    """A noise-free float simulation of the linearized loop from its equilibrium with every
    joint position moved by ``delta``: (sample times, max_j |q_j − μ_d,j|). The state is
    set after ``Simulator.Initialize()`` (whose initialization event would reset the
    torque limiter's last torque)."""
    from pydrake.systems.analysis import Simulator

    s = linearization_scenario(scenario, goal)
    aic = build_diagram(s, loggers=False)
    context = equilibrium_context(aic)
    x_eq = stacked_discrete_state(context)
    simulator = Simulator(aic.diagram, context)
    simulator.Initialize()
    set_stacked_discrete_state(context, x_eq)
    plant = aic.plant_ports.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    mu_d = s.per_joint("task.target")
    plant.SetPositions(plant_context, mu_d + delta)
    h = s.run.time_step
    steps = int(round(duration / h))
    times, deviation = [0.0], [delta]
    for k in range(sample_every, steps + 1, sample_every):
        simulator.AdvanceTo(k * h)
        q = plant.GetPositions(plant_context)
        times.append(k * h)
        deviation.append(float(np.max(np.abs(q - mu_d))))
    return np.array(times), np.array(deviation)
