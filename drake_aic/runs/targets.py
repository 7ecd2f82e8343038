"""Target μ_d(t) for each task: a constant for ``step``, the baseline's
pick-and-place schedule (Pezzato et al. 2020) for ``pick_and_place``, and where the arm starts.

The schedule is typed scenario data: the goals' order is the baseline's
(:data:`PICK_AND_PLACE_GOALS`), each held ``task.segment_length`` seconds (the baseline: 6 s),
and ``task.start`` says where the arm is at t = 0: ``home`` (``robot.initial_position``, the
shipped home pose) or ``center`` (already at the first goal, Center)."""

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

# Pick-and-place goals of the baseline AIC (rad): mu_dCenter, mu_dRight, mu_dRelease of cpezzato/active_inference,
# AICpandapickplace.cpp, rounded to 1e-4 rad.
PANDA_GOALS = {
    "center": np.array([0.0345, -0.1678, -0.0003, -1.7453, 0.0091, 1.5659, 0.8246]),
    "right": np.array([0.1509, 0.2359, -0.4589, -2.4479, 0.0600, 2.6241, 0.4504]),
    "release": np.array([0.7426, 0.3365, -0.3944, -2.4355, 0.2647, 2.7464, 0.9016]),
}
#: The baseline's goals in order (AICpandapickplace.cpp): Center, Right, Center, Release, Center;
#: each held ``task.segment_length`` s (the baseline's loop: 6 s, Center to 30 s).
PICK_AND_PLACE_GOALS = ("center", "right", "center", "release", "center")
#: Where the arm starts (``task.start``): ``home`` (``robot.initial_position``) or ``center`` (the first goal).
STARTS = ("home", "center")


def pick_and_place(scenario) -> list:
    """(start time in s, goal name) of each segment of the scenario's pick-and-place."""
    return [(k * float(scenario.task.segment_length), goal) for k, goal in enumerate(PICK_AND_PLACE_GOALS)]


def initial_position(scenario) -> np.ndarray:
    """q(0) (n): ``robot.initial_position``, or the plant's Center goal with ``task.start: center``."""
    if scenario.task.start == "center":
        return np.array(named_goals(scenario)["center"], dtype=float)
    return scenario.per_joint("robot.initial_position")


def named_goals(scenario) -> dict:
    """The plant's named goals (rad): the Panda's pick-and-place goals, or an arm's ``arm.goals``."""
    if scenario.robot.plant == "panda":
        return PANDA_GOALS
    if scenario.robot.plant == "arm":
        from drake_aic.plants.arm import FIELD

        n, out = scenario.num_joints, {}
        for name, q in scenario.robot.arm.goals.items():
            q = np.asarray(q, float).reshape(-1)
            if q.size not in (1, n):
                raise ValueError(f"{FIELD}.goals.{name}: expected 1 value or {n} (one per joint), got {q.size}")
            out[name] = np.full(n, q[0]) if q.size == 1 else q
        return out
    return {}


def target_schedule(scenario):
    """(switch times, targets as an n×k array) of the scenario's task: ``step`` the target;
    ``pick_and_place`` the baseline's schedule of the goals center, right and release;
    ``goals`` each named goal in the order of their names, held for an equal share of the duration."""
    goals = named_goals(scenario)
    if scenario.task.kind == "pick_and_place":
        schedule = pick_and_place(scenario)
        times = np.array([t for t, _ in schedule])
        values = np.stack([goals[g] for _, g in schedule], axis=1)
        return times, values
    if scenario.task.kind == "goals":
        share = scenario.run.duration / len(goals)
        times = np.array([i * share for i in range(len(goals))])
        return times, np.stack([goals[name] for name in sorted(goals)], axis=1)
    return np.array([0.0]), scenario.per_joint("task.target")[:, None]


def add_target_source(builder, scenario, *, start_time: float = 0.0):
    """Adds the subsystem ``target`` (piecewise-constant μ_d(t)) and returns its output port.

    ``start_time``: the Simulator time at which the task starts (0, except for an LCM client
    on the wall clock, :mod:`drake_aic.hardware.lcm_client`); the schedule is shifted by it."""
    times, values = target_schedule(scenario)
    times = times + start_time
    if len(times) == 1:
        source = ConstantVectorSource(values[:, 0])
    else:
        # A zero-order hold needs a final breakpoint; hold the last target past the end.
        breaks = np.append(times, max(times[-1], start_time + scenario.run.duration) + 1.0)
        knots = np.hstack([values, values[:, -1:]])
        source = TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, knots))
    builder.AddNamedSystem("target", source)
    return source.get_output_port()
