"""Validation: every value of a :class:`~drake_aic.config.scenario.Scenario` in range,
and settings that contradict each other refused.

:func:`validate` raises ``ValueError`` naming the first bad field (dotted: ``aic.kappa_mu``)
and the allowed range. Settings that are merely unused (a learning bound while that
quantity is not learned, a learning rate without learning) give a
:class:`ScenarioWarning`. docs/reference.md lists every such case.
"""

import contextvars
import math
import warnings

import numpy as np

from drake_aic.aic.params import ACTION_BELIEFS, BLOCKS, LEARNABLE, PRECISION_UPDATES
from drake_aic.config.scenario import CONTROLLERS, EFFECT_FIELDS, MOVED, PER_JOINT, PLANTS, TASKS, Scenario
from drake_aic.runs.status import excerpt
from drake_aic.plants.franka_effects import FRICTIONS, LIBFRANKA_MAX_CUTOFF_HZ, REFLECTED_INERTIAS, ROBOTS

FAULT_KINDS = ("nan", "dropout", "stuck", "outlier", "bias", "drift", "noise_burst")
FAULT_CHANNELS = ("position", "velocity")
FAULT_RESPONSES = ("none", "exclude", "safe_stop")


class ScenarioWarning(UserWarning):
    """A scenario setting that is accepted but has no effect (see :func:`validate`)."""


def _D(name: str) -> str:
    """The dotted name of a field given by its leaf (``kappa_mu`` → ``aic.kappa_mu``)."""
    return MOVED.get(name, name)


_ALLOWED = {
    **{k: "0 <= value < inf (1/s)" for k in ("kappa_mu", "kappa_a", "kappa_sigma", "kappa_tau")},
    **{k: "0 < precision < inf" for k in ("sigma_mu_inv", "sigma_mu_prime_inv", "sigma_o_inv", "sigma_o_prime_inv")},
    "precision_min": "0 < precision_min < inf",
    "precision_max": "precision_min < precision_max (inf allowed)",
    "tau_inv": "0 <= tau_inv <= .inf (0: filter limit, .inf: PID limit)",
    "tau_inv_min": "0 < tau_inv_min < inf",
    "action_limit": "0 < action_limit <= .inf",
    "noise_std": "0 <= noise_std < inf",
    **{k: "0 <= gain < inf" for k in ("kp", "ki", "kd")},
}
_MAY_BE_EMPTY = ("aic.initial_mu", "aic.initial_mu_prime", "gains.kp", "gains.ki", "gains.kd")


def _check(name, values, ok, allowed):
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if np.any(np.isnan(values)) or not np.all(ok(values)):
        raise ValueError(f"{_D(name)}: {excerpt(values.tolist())} is out of range; allowed: {allowed}")


def validate(s: Scenario) -> Scenario:
    """Raises ValueError naming the first bad field and its allowed range."""
    if s.robot.plant not in PLANTS:
        raise ValueError(f"robot.plant: '{s.robot.plant}' is unknown; allowed: {list(PLANTS)}")
    if s.task.kind not in TASKS:
        raise ValueError(f"task.kind: '{s.task.kind}' is unknown; allowed: {list(TASKS)}")
    _validate_arm_fields(s)
    if s.controller not in CONTROLLERS:
        raise ValueError(f"controller: '{s.controller}' is unknown; allowed: {list(CONTROLLERS)}")
    if s.aic.blocks not in BLOCKS:
        raise ValueError(f"aic.blocks: '{s.aic.blocks}' is unknown; allowed: {list(BLOCKS)}")
    unknown = set(s.learning.learn) - set(LEARNABLE)
    if unknown:
        raise ValueError(f"learning.learn: unknown entries {sorted(unknown)}; allowed: any of {list(LEARNABLE)}")
    if s.learning.precision_update not in PRECISION_UPDATES:
        raise ValueError(f"learning.precision_update: '{s.learning.precision_update}' is unknown; "
                         f"allowed: {list(PRECISION_UPDATES)}")

    finite = np.isfinite
    _check("time_step", s.run.time_step, lambda v: finite(v) & (v > 0) & (v <= 0.1), "0 < time_step <= 0.1 s")
    _check("duration", s.run.duration, lambda v: finite(v) & (v >= s.run.time_step), f"time_step ({s.run.time_step}) <= duration < inf")
    steps = s.run.duration / s.run.time_step
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        below, above = math.floor(steps) * s.run.time_step, math.ceil(steps) * s.run.time_step
        raise ValueError(
            f"run.duration: {s.run.duration} is not a whole number of time steps ({s.run.time_step} s), so it would be "
            f"rounded; allowed: a whole multiple of time_step, e.g. {below:.10g} or {above:.10g}"
        )
    allowed = f"0 (every control step) or a whole multiple of time_step ({s.run.time_step} s), at most duration"
    _check("log_period", s.run.log_period, lambda v: finite(v) & (v >= 0) & (v <= s.run.duration), allowed)
    if s.run.log_period > 0:
        ratio = s.run.log_period / s.run.time_step
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"run.log_period: {s.run.log_period} is out of range; allowed: {allowed}")
    n = s.num_joints
    for name in PER_JOINT:
        value = s.field(name)
        if len(value) == 0 and name in _MAY_BE_EMPTY:
            continue
        size = len(value)
        if size not in (1, n):
            raise ValueError(f"{_D(name)}: expected 1 value or {n} (one per joint), got {size}")
        if np.any(np.isnan(np.asarray(value, dtype=float))):
            raise ValueError(f"{_D(name)}: NaN is not allowed; allowed: {_ALLOWED.get(name.split('.')[-1], 'finite numbers')}")

    state_like = ["target", "initial_position", "initial_velocity", "initial_mu_pp", "initial_action"]
    state_like += [k for k in ("initial_mu", "initial_mu_prime") if s.field(_D(k))]
    for name in state_like:
        _check(name, s.field(_D(name)), finite, "finite numbers")
    for name in ("kappa_mu", "kappa_a", "kappa_sigma", "kappa_tau"):
        _check(name, s.field(_D(name)), lambda v: finite(v) & (v >= 0), _ALLOWED[name])
    for name in ("sigma_mu_inv", "sigma_mu_prime_inv", "sigma_o_inv", "sigma_o_prime_inv"):
        _check(name, s.field(_D(name)), lambda v: finite(v) & (v > 0), _ALLOWED[name])
    _check("precision_min", s.learning.precision_min, lambda v: finite(v) & (v > 0), _ALLOWED["precision_min"])
    _check(
        "precision_max",
        s.per_joint("learning.precision_max"),
        lambda v: v > s.per_joint("learning.precision_min"),
        _ALLOWED["precision_max"],
    )
    _check("tau_inv_min", s.learning.tau_inv_min, lambda v: finite(v) & (v > 0), _ALLOWED["tau_inv_min"])
    _check("tau_inv", s.aic.tau_inv, lambda v: v >= 0, _ALLOWED["tau_inv"])
    if "tau" in s.learning.learn:
        _check(
            "tau_inv",
            s.per_joint("aic.tau_inv"),
            lambda v: finite(v) & (v >= s.per_joint("learning.tau_inv_min")),
            "tau_inv_min <= tau_inv < inf while tau is learned (learning.learn: [tau])",
        )
    if "sensory_precision" in s.learning.learn:
        lo, hi = s.per_joint("learning.precision_min"), s.per_joint("learning.precision_max")
        for name in ("sigma_o_inv", "sigma_o_prime_inv"):
            _check(
                name,
                s.per_joint(_D(name)),
                lambda v: (v >= lo) & (v <= hi),
                f"precision_min ({lo.tolist()}) <= value <= precision_max ({hi.tolist()}) "
                "while sensory_precision is learned",
            )
    _check("action_limit", s.aic.action_limit, lambda v: v > 0, _ALLOWED["action_limit"])
    _check("noise_std", s.sensor.noise_std, lambda v: finite(v) & (v >= 0), _ALLOWED["noise_std"])
    _check("seed", s.run.seed, lambda v: (v >= 0) & (v < 2**31), "0 <= seed < 2^31")
    for name in ("kp", "ki", "kd"):
        if s.field(_D(name)):
            _check(name, s.field(_D(name)), lambda v: finite(v) & (v >= 0), _ALLOWED[name])
    if s.controller == "inverse_dynamics":
        for name in ("kp", "kd"):
            if not s.field(_D(name)):
                raise ValueError(
                    f"{_D(name)}: controller: inverse_dynamics needs it (acceleration gain, "
                    f"{'1/s²' if name == 'kp' else '1/s'}, one value or one per joint); allowed: 0 <= gain < inf"
                )
    if s.aic.action_belief not in ACTION_BELIEFS:
        raise ValueError(f"aic.action_belief: '{s.aic.action_belief}' is unknown; allowed: {list(ACTION_BELIEFS)}")
    if s.aic.action_belief == "after_update" and (s.controller != "aic" or not s.run.close_loop):
        raise ValueError("aic.action_belief: 'after_update' needs controller: aic and run.close_loop: true (no action "
                         "law reads the belief otherwise); allowed: before_update")
    if s.aic.blocks == "linear":
        if s.controller != "aic":
            raise ValueError(f"aic.blocks: 'linear' needs controller: aic (got '{s.controller}'); allowed for "
                             f"controller: {s.controller}: fast, reference")
        if s.learning.learn:
            raise ValueError(f"aic.blocks: 'linear' needs learning.learn: [] (got {list(s.learning.learn)}): with learning the AIC is not "
                             "linear; allowed with learning: fast, reference")
        if s.faults.response == "exclude":
            raise ValueError("aic.blocks: 'linear' bakes the sensory precisions in, and faults.response: 'exclude' "
                             "changes them as it runs; allowed with exclude: fast, reference")
    _validate_robot(s)
    _check_contradictions(s)
    _check("max_log_gib", s.run.max_log_gib, lambda v: v > 0, "0 < max_log_gib <= .inf (GiB)")
    arm = s.robot.plant == "arm"
    most = s.robot.arm.max_payload if arm else 3.0
    _check("payload_mass", s.robot.payload_mass, lambda v: finite(v) & (v >= 0) & (v <= most),
           f"0 <= payload_mass <= {most:g} kg" + (" (robot.arm.max_payload)" if arm else ""))
    if s.robot.payload_mass > 0 and s.robot.plant == "msd":
        raise ValueError("robot.payload_mass: only the panda plant carries a payload; allowed: 0 for msd")
    for name in ("mass", "stiffness", "damping"):
        bound = (lambda v: finite(v) & (v > 0)) if name == "mass" else (lambda v: finite(v) & (v >= 0))
        _check(f"robot.msd.{name}", getattr(s.robot.msd, name), bound, "0 < mass < inf; 0 <= stiffness, damping < inf")
    _validate_faults(s)
    _validate_uaic_mrac(s)
    if s.robot.plant == "arm":
        from drake_aic.plants.arm_checks import check_robot

        check_robot(s.robot.arm, {"robot.initial_position": s.per_joint("robot.initial_position"),
                                  "task.target": s.per_joint("task.target")})
    return s


def _validate_uaic_mrac(s: Scenario) -> None:
    """The uaic and mrac groups: a known preset, and, for the controller that uses one, every
    field in range with 1 or n values."""
    from drake_aic.aic import unbiased
    from drake_aic.mrac import adaptation

    uaic, mrac = s.uaic.resolved(), s.mrac.resolved()  # raise for an unknown preset
    if s.controller == "uaic":
        unbiased.check_params(uaic, s.num_joints)
    if s.controller == "mrac":
        adaptation.check_params(mrac, s.num_joints)


def _validate_arm_fields(s: Scenario) -> None:
    """The robot model's fields that the per-joint checks need (the rest: drake_aic.plants.arm_checks)."""
    from drake_aic.plants.arm import RobotModel, check_joint_names
    from drake_aic.runs.targets import PICK_AND_PLACE_GOALS, STARTS, named_goals

    r = s.robot
    if r.plant == "arm":
        if not r.arm.model:
            raise ValueError("robot.arm.model: empty; allowed: a URDF or SDF file (a path or a package:// URL) with "
                             "robot.plant: arm")
        check_joint_names(r.arm)
    elif r.arm != RobotModel():
        raise ValueError(f"robot.arm: set, but robot.plant is '{r.plant}'; allowed: robot.arm only with robot.plant: arm")
    length = s.task.segment_length
    if isinstance(length, bool) or not isinstance(length, (int, float)) or not (math.isfinite(length) and length > 0):
        raise ValueError(f"task.segment_length: {length!r} is out of range; allowed: 0 < segment_length < inf (s)")
    if s.task.start not in STARTS:
        raise ValueError(f"task.start: '{s.task.start}' is unknown; allowed: {list(STARTS)}")
    if s.task.start == "center" and "center" not in named_goals(s):
        raise ValueError(f"task.start: 'center' needs a Center goal (the Panda's, or robot.arm.goals.center), which "
                         f"robot.plant: {r.plant} lacks; allowed: task.start: home")
    if s.task.kind == "step":
        return
    if r.plant == "msd":
        raise ValueError(f"task.kind: '{s.task.kind}' needs robot.plant: panda or arm")
    goals = named_goals(s)
    needed = sorted(set(PICK_AND_PLACE_GOALS)) if s.task.kind == "pick_and_place" else []
    missing = [g for g in needed if g not in goals]
    if missing or not goals:
        raise ValueError(f"task.kind: '{s.task.kind}' needs the goals {missing or 'of robot.arm.goals'}, which "
                         f"robot.arm.goals lacks; allowed: task.kind: step, or robot.arm.goals with "
                         f"{needed or 'at least one goal'}")


def _validate_robot(s: Scenario) -> None:
    if s.robot.effects not in ROBOTS:
        raise ValueError(f"robot.effects: '{s.robot.effects}' is unknown; allowed: {list(ROBOTS)}")
    given = [name for name in EFFECT_FIELDS if getattr(s.robot, name) is not None]
    if s.robot.plant != "panda" and (s.robot.effects != "ideal" or given):
        field_name = "robot.effects" if s.robot.effects != "ideal" else f"robot.{given[0]}"
        raise ValueError(f"{field_name}: only the panda plant has the real robot's imperfections; allowed: robot.effects: ideal "
                         f"and the effect fields left empty for {s.robot.plant}")
    e = s.franka_effects
    f_c = _as_number("torque_filter_hz", e.torque_filter_hz)
    if math.isnan(f_c) or not (0 < f_c < LIBFRANKA_MAX_CUTOFF_HZ or f_c == math.inf):
        raise ValueError(
            f"robot.torque_filter_hz: {e.torque_filter_hz!r} is out of range; allowed: 0 < value < "
            f"{LIBFRANKA_MAX_CUTOFF_HZ:g} Hz (libfranka filters only below kMaxCutoffFrequency), or .inf for no filter"
        )
    k = e.command_delay_steps
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= 1000:
        raise ValueError(f"robot.command_delay_steps: {k!r} is out of range; allowed: an integer, 0 <= value <= 1000")
    if e.friction not in FRICTIONS:
        raise ValueError(f"robot.friction: '{e.friction}' is unknown; allowed: {list(FRICTIONS)}")
    fraction = _as_number("friction_residual_fraction", e.friction_residual_fraction)
    if not 0 < fraction <= 1:
        raise ValueError(f"robot.friction_residual_fraction: {fraction!r} is out of range; allowed: 0 < value <= 1")
    if s.robot.friction_residual_fraction is not None and e.friction != "residual":
        raise ValueError(f"robot.friction_residual_fraction: set, but friction is '{e.friction}'; allowed: only with "
                         "robot.friction: residual")
    error = _as_number("gravity_model_error", e.gravity_model_error)
    if not (math.isfinite(error) and -1 < error <= 1):
        raise ValueError(f"robot.gravity_model_error: {error!r} is out of range; allowed: -1 < value <= 1 "
                         "(the compensation's link masses × (1 + value))")
    if e.reflected_inertia not in REFLECTED_INERTIAS:
        raise ValueError(f"robot.reflected_inertia: '{e.reflected_inertia}' is unknown; allowed: {list(REFLECTED_INERTIAS)}")


def _as_number(name, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{_D(name)}: {value!r} is not a number") from None


def _check_contradictions(s: Scenario) -> None:
    """Refuses settings that contradict each other; warns about settings that have no effect."""
    for name in ("kp", "ki", "kd"):
        if s.field(_D(name)) and s.controller in ("aic", "uaic", "mrac", "none"):
            own = f" (the u-AIC's is uaic.{name})" if s.controller == "uaic" else ""
            raise ValueError(
                f"{_D(name)}: {s.field(_D(name))} is set but controller is '{s.controller}', which does not use it{own}; "
                f"allowed: {_D(name)} only with controller: pid, pd or inverse_dynamics (or leave it empty)"
            )
    if s.gains.ki and s.controller == "pd" and np.any(np.asarray(s.gains.ki, dtype=float) != 0):
        raise ValueError(f"gains.ki: {s.gains.ki} is set but controller 'pd' has ki = 0; allowed: controller: pid, or no ki")
    for what, rate in (("tau", "kappa_tau"), ("sensory_precision", "kappa_sigma")):
        rates = np.asarray(s.field(_D(rate)), dtype=float)
        if what in s.learning.learn and not np.any(rates > 0):
            raise ValueError(
                f"{_D(rate)}: {rates.tolist()} with learning.learn: [{what}] learns nothing; allowed: {_D(rate)} > 0 on at "
                f"least one joint (e.g. --set {_D(rate)}=1), or remove {what} from learning.learn"
            )
        if what not in s.learning.learn and np.any(rates > 0):
            _warn(f"{_D(rate)}: {rates.tolist()} has no effect: {what} is not in learning.learn ({s.learning.learn})")
    if s.controller not in ("aic",):
        limit = s.per_joint("aic.action_limit")
        # The torque limiter clips every command at the plant's effort limits: an action_limit
        # equal to them is enforced whatever the controller (the arm's limits as stated in
        # robot.arm.effort_limits; the model's own are not read here).
        effort = (_panda_effort_limits() if s.robot.plant == "panda" else
                  np.broadcast_to(np.asarray(s.robot.arm.effort_limits, float), limit.shape)
                  if s.robot.plant == "arm" and len(s.robot.arm.effort_limits) in (1, s.num_joints) else None)
        enforced = effort is not None and np.array_equal(limit, effort)
        if np.any(np.isfinite(limit)) and not enforced:
            _warn(f"aic.action_limit: {excerpt(s.aic.action_limit)} has no effect: controller '{s.controller}' does not "
                  "clip to it (only controller: aic does; the torque may exceed it)")
    if not s.run.close_loop and s.controller in ("pid", "pd", "inverse_dynamics", "mrac"):
        raise ValueError(f"run.close_loop: false (estimation only, zero torque) with controller '{s.controller}', which "
                         "estimates nothing; allowed: close_loop false only with controller: aic or uaic (or none)")
    if s.learning.learn and s.controller != "aic":
        _warn(f"learning.learn: {s.learning.learn} has no effect: controller '{s.controller}' has no learner (only controller: aic)")
    # A bound warns only when it was changed from its default: a user who sets only
    # aic.tau_inv (tau_inv=0, the pure filter) hears nothing about a bound they never set.
    if "tau" not in s.learning.learn and not _at_default(s, "tau_inv_min"):
        finite_tau = s.per_joint("aic.tau_inv")[~s.pid_joints]
        low = s.per_joint("learning.tau_inv_min")[~s.pid_joints]
        if np.any(finite_tau < low):
            _warn(
                f"learning.tau_inv_min: {s.learning.tau_inv_min} is above aic.tau_inv ({s.aic.tau_inv}); it bounds τ⁻¹ only while tau is "
                "learned, so it has no effect here"
            )
    if "sensory_precision" not in s.learning.learn and not (
            _at_default(s, "precision_min") and _at_default(s, "precision_max")):
        lo, hi = s.per_joint("learning.precision_min"), s.per_joint("learning.precision_max")
        for name in ("sigma_o_inv", "sigma_o_prime_inv"):
            value = s.per_joint(_D(name))
            if np.any((value < lo) | (value > hi)):
                _warn(
                    f"learning.precision_min ({s.learning.precision_min}) and learning.precision_max ({s.learning.precision_max}) do not "
                    f"contain {_D(name)} ({s.field(_D(name))}); they bound the precisions only while sensory_precision is "
                    "learned, so they have no effect here"
                )


def _validate_fault_overlaps(s: Scenario) -> None:
    """Two faults on one joint's channel at once are refused: their order would decide the
    reading (a stuck fault after a NaN one hid it)."""
    from drake_aic.faults.sensor_faults import overlapping_faults

    pair = overlapping_faults(s.faults.injected, s.run.time_step)
    if pair is not None:
        i, j, joint, channel, start, end = pair
        raise ValueError(
            f"faults.injected[{j}]: overlaps faults.injected[{i}] on joint {joint}'s {channel} channel from {start:g} s "
            f"to {end:g} s; allowed: one fault per joint and channel at a time (end one before the next starts)")


def _at_default(s: Scenario, name: str) -> bool:
    """Whether the per-joint learning bound ``name`` holds its default on every joint."""
    from drake_aic.aic.params import LearningParams

    default = np.resize(np.asarray(getattr(LearningParams(), name), dtype=float), s.num_joints)
    return bool(np.array_equal(s.per_joint(f"learning.{name}"), default))


#: True while a scenario that was already loaded (and warned about) is checked again.
QUIET = contextvars.ContextVar("drake_aic_validation_quiet", default=False)


def _panda_effort_limits():
    from drake_aic.plants.panda import PANDA_EFFORT_LIMITS

    return PANDA_EFFORT_LIMITS


def _warn(message: str) -> None:
    if not QUIET.get():
        warnings.warn(message, ScenarioWarning, stacklevel=4)


def _validate_faults(s: Scenario) -> None:
    """The sensor-fault fields: each fault's kind, channel, joints, timing and magnitude."""
    if s.faults.response not in FAULT_RESPONSES:
        raise ValueError(f"faults.response: '{s.faults.response}' is unknown; allowed: {list(FAULT_RESPONSES)}")
    if s.faults.response != "none" and s.controller not in ("aic", "uaic"):
        raise ValueError(
            f"faults.response: '{s.faults.response}' needs controller: aic or uaic (the monitor reads the "
            f"estimator's prediction errors); allowed with controller: {s.controller}: none"
        )
    finite = np.isfinite
    if len(s.faults.threshold) != 2:
        raise ValueError(f"faults.threshold: expected 2 values [position, velocity], got {len(s.faults.threshold)}")
    _check("fault_threshold", s.faults.threshold, lambda v: finite(v) & (v > 0), "0 < threshold < inf, [position, velocity]")
    _check("fault_arm_time", s.faults.arm_time, lambda v: finite(v) & (v >= 0), "0 <= fault_arm_time < inf s")
    _check("safe_stop_damping", s.faults.safe_stop_damping, lambda v: finite(v) & (v >= 0), "0 <= damping < inf")
    _check("fault_window", s.faults.window, lambda v: finite(v) & (v > 0), "0 < fault_window < inf s")
    from drake_aic.config.scenario import FaultsConfig

    default = FaultsConfig()
    monitored = s.has_fault_layer and s.controller in ("aic", "uaic")
    if not monitored:
        unused = [name for name in ("window", "threshold", "arm_time") if getattr(s.faults, name) != getattr(default, name)]
        if s.faults.response != "safe_stop" and s.faults.safe_stop_damping != default.safe_stop_damping:
            unused.append("safe_stop_damping")
        if unused:
            why = ("there is no fault monitor (faults.injected empty, faults.response: none, faults.monitor: false)"
                   if not s.has_fault_layer else f"controller '{s.controller}' has no fault monitor (aic and uaic do)")
            _warn(f"faults.{unused[0]}: set, but has no effect: {why}")
    else:
        _check("fault_window", s.faults.window, lambda v: v >= s.run.time_step,
               f"time_step ({s.run.time_step}) <= fault_window < inf s")
        if s.controller == "uaic" and s.faults.response != "none" and s.faults.threshold == default.threshold:
            _warn(f"faults.threshold: {default.threshold} are the AIC's thresholds; the u-AIC's prediction errors are of "
                  "another scale and pass them in fault-free runs at a goal step, so faults.response "
                  f"'{s.faults.response}' acts on false alarms; set the u-AIC's own (docs/faults.md calibrates them from "
                  "fault-free runs)")
        if s.faults.arm_time >= s.run.duration:
            _warn(f"faults.arm_time: {s.faults.arm_time:g} s is not before the run's end (run.duration {s.run.duration:g} s): "
                  "the monitor's residuals never flag in this run (only rejected, non-finite samples do)")
        if s.faults.response == "none" and s.faults.safe_stop_damping != default.safe_stop_damping:
            _warn("faults.safe_stop_damping: set, but has no effect: faults.response is 'none' (only safe_stop holds the arm)")
    if s.faults.response == "safe_stop" and not s.run.close_loop:
        raise ValueError("faults.response: 'safe_stop' holds the arm through the torque, and run.close_loop: false "
                         "applies no torque; allowed with close_loop false: none or exclude")
    n = s.num_joints
    for i, f in enumerate(s.faults.injected):
        name = f"faults.injected[{i}]"
        if f.kind not in FAULT_KINDS:
            raise ValueError(f"{name}.kind: '{f.kind}' is unknown; allowed: {list(FAULT_KINDS)}")
        if f.channel not in FAULT_CHANNELS:
            raise ValueError(f"{name}.channel: '{f.channel}' is unknown; allowed: {list(FAULT_CHANNELS)}")
        if not f.joints or any(j < 1 or j > n for j in f.joints) or len(set(f.joints)) != len(f.joints):
            raise ValueError(f"{name}.joints: {list(f.joints)} is out of range; allowed: distinct joint numbers 1..{n}")
        on_grid = f"a whole multiple of time_step ({s.run.time_step} s)"
        steps = f.start / s.run.time_step
        if not (finite(f.start) and 0 <= f.start < s.run.duration and abs(steps - round(steps)) <= 1e-6):
            raise ValueError(f"{name}.start: {f.start} is out of range; allowed: 0 <= start < duration ({s.run.duration} s), {on_grid}")
        steps = f.duration / s.run.time_step
        if not (f.duration == math.inf or (finite(f.duration) and steps >= 1 - 1e-9 and abs(steps - round(steps)) <= 1e-6)):
            raise ValueError(f"{name}.duration: {f.duration} is out of range; allowed: .inf or {on_grid}, at least one step")
        m = f.magnitude
        allowed = {
            "nan": (m == 0, "0 (unused for nan)"),
            "stuck": (m == 0, "0 (unused for stuck: the reading freezes at its value at start)"),
            "dropout": (0 < m <= 1, "0 < magnitude <= 1 (the probability that a sample is lost)"),
            "outlier": (finite(m) and m != 0, "a finite, non-zero spike size"),
            "bias": (finite(m) and m != 0, "a finite, non-zero offset"),
            "drift": (finite(m) and m != 0, "a finite, non-zero rate (per s)"),
            "noise_burst": (finite(m) and m > 0, "0 < magnitude < inf (the burst's std)"),
        }[f.kind]
        if not allowed[0]:
            raise ValueError(f"{name}.magnitude: {m} is out of range for kind {f.kind}; allowed: {allowed[1]}")
    _validate_fault_overlaps(s)
    loss = s.faults.sensor_loss_stop
    if not (isinstance(loss, (int, float)) and not isinstance(loss, bool) and loss > 0):
        raise ValueError(f"faults.sensor_loss_stop: {excerpt(loss)} is out of range; allowed: 0 < sensor_loss_stop <= .inf s "
                         "(.inf: never stop for a lost sensor)")
    if math.isfinite(loss) and not s.has_fault_layer:
        _warn(f"faults.sensor_loss_stop: {loss:g} s has no effect: samples are rejected (held) only by the fault layer "
              "(faults.injected, or faults.monitor: true); without it a non-finite sample ends the run as diverged")
    if s.faults.belief_limit_stop:
        if s.controller not in ("aic", "uaic"):
            raise ValueError(f"faults.belief_limit_stop: needs a belief (controller: aic or uaic), got controller "
                             f"'{s.controller}'; allowed: false")
        if s.robot.plant == "msd":
            raise ValueError("faults.belief_limit_stop: the msd has no joint limits, so it would never stop; allowed: "
                             "false, or robot.plant: panda or arm")


# ----------------------------------------------------------------------
