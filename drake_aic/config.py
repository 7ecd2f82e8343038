"""Scenarios: every number of an experiment, in one dataclass loaded from YAML.

Field names are the paper's. Every gain, precision, bound and limit is a list:
one element means that value on every joint (times I), n elements give one
value per joint. In YAML a plain scalar is accepted for a list field and read
as a one-element list. ``tau_inv`` accepts YAML's ``.inf`` (the PID limit) and
``0`` (the filter limit).

Load with :func:`load_scenario`; it applies ``key=value`` overrides, parses with
Drake's ``yaml_load_typed`` (unknown keys and wrong types are errors) and then
validates every value, raising ``ValueError`` that names the field and the
allowed range.
"""

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from typing import List

import numpy as np
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

from drake_aic.learner import LEARNABLE

PLANTS = {"msd": 1, "panda": 7}
TASKS = ("step", "pick_and_place")
CONTROLLERS = ("aic", "pid", "pd", "none")
BLOCKS = ("fast", "reference")


def _list(*values):
    return field(default_factory=lambda: list(values))


@dataclass
class MassSpringDamper:
    """ẍ = (a − k1 x − k2 ẋ)/m (paper §IV-C)."""

    mass: float = 1.0
    stiffness: float = 1.0
    damping: float = 0.1


@dataclass
class Scenario:
    """One experiment. Per-joint fields are lists (length 1 = same on every joint)."""

    plant: str = "msd"  # msd | panda
    task: str = "step"  # step | pick_and_place (panda only)
    controller: str = "aic"  # aic | pid | pd (Drake's PidController; pd has ki = 0) | none (zero torque)
    time_step: float = 1e-3  # s, the control period (and the plant's step)
    duration: float = 15.0  # s
    close_loop: bool = True  # False: estimation only, zero torque on the plant
    # fast: float-only AIC blocks with numba kernels (drake_aic.fast); reference: the
    # TemplateSystem blocks (also AutoDiffXd, Expression). Same results to the last bit.
    blocks: str = "fast"
    # s between logged samples; 0 = every control step. A multiple of time_step.
    log_period: float = 0.0

    target: List[float] = _list(1.0)  # μ_d for the step task
    initial_position: List[float] = _list(0.0)
    initial_velocity: List[float] = _list(0.0)
    # Initial belief; empty means "the initial state" (μ = q(0), μ' = v(0)).
    initial_mu: List[float] = field(default_factory=list)
    initial_mu_prime: List[float] = field(default_factory=list)
    initial_mu_pp: List[float] = _list(0.0)
    initial_action: List[float] = _list(0.0)

    kappa_mu: List[float] = _list(20.0)  # 1/s
    kappa_a: List[float] = _list(500.0)  # 1/s
    kappa_sigma: List[float] = _list(0.0)  # 1/s
    kappa_tau: List[float] = _list(0.0)  # 1/s
    sigma_mu_inv: List[float] = _list(1.0)
    sigma_mu_prime_inv: List[float] = _list(1.0)
    sigma_o_inv: List[float] = _list(1.0)
    sigma_o_prime_inv: List[float] = _list(1.0)
    tau_inv: List[float] = _list(1.0)
    tau_inv_min: List[float] = _list(0.5)
    precision_min: List[float] = _list(0.01)
    precision_max: List[float] = _list(100.0)
    learn: List[str] = field(default_factory=list)  # any of: tau, sensory_precision
    log_det_terms: bool = True  # False: F without −ln|P| (the baseline AIC)

    action_limit: List[float] = _list(math.inf)  # |a| ≤ limit (N or Nm)
    noise_std: List[float] = _list(0.0)  # std of the noise on o and o'
    seed: int = 0

    # Drake-controller gains (controller: pid | pd); empty = the AIC's equivalent gains.
    kp: List[float] = field(default_factory=list)
    ki: List[float] = field(default_factory=list)
    kd: List[float] = field(default_factory=list)

    payload_mass: float = 0.0  # kg, panda only
    msd: MassSpringDamper = field(default_factory=MassSpringDamper)

    # ------------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        return PLANTS[self.plant]

    @property
    def num_steps(self) -> int:
        return int(round(self.duration / self.time_step))

    @property
    def log_every(self) -> int:
        """Control steps between logged samples (1 = every step)."""
        return 1 if self.log_period == 0 else int(round(self.log_period / self.time_step))

    @property
    def pid_joints(self) -> np.ndarray:
        """Mask of joints in the τ⁻¹ → ∞ (PID) limit."""
        return np.isinf(self.per_joint("tau_inv"))

    def per_joint(self, name: str) -> np.ndarray:
        """Field ``name`` as an n-vector (a one-element list broadcast to n)."""
        value = np.asarray(getattr(self, name), dtype=float)
        n = self.num_joints
        if value.size == 1:
            return np.full(n, float(value[0]))
        if value.size != n:
            raise ValueError(f"{name}: expected 1 value or {n} (one per joint), got {value.size}")
        return value.copy()

    def resolved(self) -> dict:
        """Every field, per-joint lists expanded to n, non-finite numbers as strings (JSON-safe)."""
        out = dataclasses.asdict(self)
        for name in _PER_JOINT:
            if len(out[name]) > 0:
                out[name] = self.per_joint(name).tolist()
        return json_safe(out)

    def replace(self, **changes) -> "Scenario":
        """A validated copy with ``changes`` applied."""
        new = dataclasses.replace(self, **changes)
        validate(new)
        return new


_PER_JOINT = [
    f.name
    for f in dataclasses.fields(Scenario)
    if f.name not in ("learn",) and ("List" in str(f.type) or "list" in str(f.type))
]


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
_MAY_BE_EMPTY = ("initial_mu", "initial_mu_prime", "kp", "ki", "kd")


def json_safe(x):
    """x with numpy scalars made Python numbers and non-finite floats made strings (JSON has no inf)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else str(float(x))
    if isinstance(x, np.integer):
        return int(x)
    return x


# ----------------------------------------------------------------------
# Validation
def _check(name, values, ok, allowed):
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if np.any(np.isnan(values)) or not np.all(ok(values)):
        raise ValueError(f"{name}: {values.tolist()} is out of range; allowed: {allowed}")


def validate(s: Scenario) -> Scenario:
    """Raises ValueError naming the first bad field and its allowed range."""
    if s.plant not in PLANTS:
        raise ValueError(f"plant: '{s.plant}' is unknown; allowed: {list(PLANTS)}")
    if s.task not in TASKS:
        raise ValueError(f"task: '{s.task}' is unknown; allowed: {list(TASKS)}")
    if s.task == "pick_and_place" and s.plant != "panda":
        raise ValueError("task: 'pick_and_place' needs plant: panda")
    if s.controller not in CONTROLLERS:
        raise ValueError(f"controller: '{s.controller}' is unknown; allowed: {list(CONTROLLERS)}")
    if s.blocks not in BLOCKS:
        raise ValueError(f"blocks: '{s.blocks}' is unknown; allowed: {list(BLOCKS)}")
    unknown = set(s.learn) - set(LEARNABLE)
    if unknown:
        raise ValueError(f"learn: unknown entries {sorted(unknown)}; allowed: any of {list(LEARNABLE)}")

    finite = np.isfinite
    _check("time_step", s.time_step, lambda v: finite(v) & (v > 0) & (v <= 0.1), "0 < time_step <= 0.1 s")
    _check("duration", s.duration, lambda v: finite(v) & (v >= s.time_step), f"time_step ({s.time_step}) <= duration < inf")
    allowed = f"0 (every control step) or a whole multiple of time_step ({s.time_step} s), at most duration"
    _check("log_period", s.log_period, lambda v: finite(v) & (v >= 0) & (v <= s.duration), allowed)
    if s.log_period > 0:
        ratio = s.log_period / s.time_step
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"log_period: {s.log_period} is out of range; allowed: {allowed}")
    n = s.num_joints
    for name in _PER_JOINT:
        value = getattr(s, name)
        if len(value) == 0 and name in _MAY_BE_EMPTY:
            continue
        size = len(value)
        if size not in (1, n):
            raise ValueError(f"{name}: expected 1 value or {n} (one per joint), got {size}")
        if np.any(np.isnan(np.asarray(value, dtype=float))):
            raise ValueError(f"{name}: NaN is not allowed; allowed: {_ALLOWED.get(name, 'finite numbers')}")

    state_like = ["target", "initial_position", "initial_velocity", "initial_mu_pp", "initial_action"]
    state_like += [k for k in ("initial_mu", "initial_mu_prime") if getattr(s, k)]
    for name in state_like:
        _check(name, getattr(s, name), finite, "finite numbers")
    for name in ("kappa_mu", "kappa_a", "kappa_sigma", "kappa_tau"):
        _check(name, getattr(s, name), lambda v: finite(v) & (v >= 0), _ALLOWED[name])
    for name in ("sigma_mu_inv", "sigma_mu_prime_inv", "sigma_o_inv", "sigma_o_prime_inv"):
        _check(name, getattr(s, name), lambda v: finite(v) & (v > 0), _ALLOWED[name])
    _check("precision_min", s.precision_min, lambda v: finite(v) & (v > 0), _ALLOWED["precision_min"])
    _check(
        "precision_max",
        s.per_joint("precision_max"),
        lambda v: v > s.per_joint("precision_min"),
        _ALLOWED["precision_max"],
    )
    _check("tau_inv_min", s.tau_inv_min, lambda v: finite(v) & (v > 0), _ALLOWED["tau_inv_min"])
    _check("tau_inv", s.tau_inv, lambda v: v >= 0, _ALLOWED["tau_inv"])
    if "tau" in s.learn:
        _check(
            "tau_inv",
            s.per_joint("tau_inv"),
            lambda v: finite(v) & (v >= s.per_joint("tau_inv_min")),
            "tau_inv_min <= tau_inv < inf while tau is learned (learn: [tau])",
        )
    if "sensory_precision" in s.learn:
        lo, hi = s.per_joint("precision_min"), s.per_joint("precision_max")
        for name in ("sigma_o_inv", "sigma_o_prime_inv"):
            _check(
                name,
                s.per_joint(name),
                lambda v: (v >= lo) & (v <= hi),
                f"precision_min ({lo.tolist()}) <= value <= precision_max ({hi.tolist()}) "
                "while sensory_precision is learned",
            )
    _check("action_limit", s.action_limit, lambda v: v > 0, _ALLOWED["action_limit"])
    _check("noise_std", s.noise_std, lambda v: finite(v) & (v >= 0), _ALLOWED["noise_std"])
    _check("seed", s.seed, lambda v: (v >= 0) & (v < 2**31), "0 <= seed < 2^31")
    for name in ("kp", "ki", "kd"):
        if getattr(s, name):
            _check(name, getattr(s, name), lambda v: finite(v) & (v >= 0), _ALLOWED[name])
    _check("payload_mass", s.payload_mass, lambda v: finite(v) & (v >= 0) & (v <= 3), "0 <= payload_mass <= 3 kg")
    if s.payload_mass > 0 and s.plant != "panda":
        raise ValueError("payload_mass: only the panda plant carries a payload; allowed: 0 for msd")
    for name in ("mass", "stiffness", "damping"):
        bound = (lambda v: finite(v) & (v > 0)) if name == "mass" else (lambda v: finite(v) & (v >= 0))
        _check(f"msd.{name}", getattr(s.msd, name), bound, "0 < mass < inf; 0 <= stiffness, damping < inf")
    return s


# ----------------------------------------------------------------------
# Loading
def scenario_path(name: str) -> str:
    """Path of a shipped scenario (``msd`` or ``panda``)."""
    path = resources.files("drake_aic") / "scenarios" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"scenario: '{name}' is not shipped; allowed: {list(PLANTS)}")
    return str(path)


def _set_dotted(d: dict, key: str, value):
    parts = key.split(".")
    for part in parts[:-1]:
        d = d.setdefault(part, {})
    d[parts[-1]] = value


def parse_overrides(overrides) -> dict:
    """``["kappa_a=200", "learn=[tau]", "msd.mass=2"]`` → nested dict (values parsed as YAML)."""
    out: dict = {}
    for item in overrides or []:
        if "=" not in item:
            raise ValueError(f"--set: expected key=value, got '{item}'")
        key, text = item.split("=", 1)
        value = yaml_load(data=f"value: {text}")["value"]
        _set_dotted(out, key.strip(), value)
    return out


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def scenario_from_dict(data: dict) -> Scenario:
    """Typed load through Drake's yaml_load_typed, then :func:`validate`."""
    data = dict(data)
    for name in _PER_JOINT:
        if name in data and data[name] is not None and not isinstance(data[name], list):
            data[name] = [data[name]]
    if "learn" in data and isinstance(data["learn"], str):
        data["learn"] = [data["learn"]]
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml_dump(data) if data else "{}")
    except (RuntimeError, ValueError, TypeError) as e:
        raise ValueError(_typed_load_error(data, e)) from None
    return validate(scenario)


def _typed_load_error(data: dict, error: Exception) -> str:
    """Names the field that Drake's typed loader refused (its own message may not)."""
    for key, value in data.items():
        try:
            yaml_load_typed(schema=Scenario, data=yaml_dump({key: value}))
        except (RuntimeError, ValueError, TypeError) as e:
            f = next((f for f in dataclasses.fields(Scenario) if f.name == key), None)
            names = {"typing.List[float]": "a number or a list of numbers", "typing.List[str]": "a list of names",
                     "<class 'float'>": "a number", "<class 'int'>": "an integer", "<class 'bool'>": "true or false",
                     "<class 'str'>": "a name"}
            if f is None:
                expected = f"one of the fields {[f.name for f in dataclasses.fields(Scenario)]}"
            else:
                expected = names.get(str(f.type), f"a {getattr(f.type, '__name__', f.type)} mapping")
            return f"{key}: {value!r} is not valid ({e}); allowed: {expected}"
    return f"scenario: {error}"


def load_scenario(name_or_path: str = "msd", overrides=None, *, config_file=None, **changes) -> Scenario:
    """Loads a shipped scenario by name (``msd``, ``panda``) or a YAML file, then merges
    ``config_file`` (YAML, any subset of fields) over it, then ``key=value`` overrides,
    then keyword changes, and validates the result."""
    path = scenario_path(name_or_path) if name_or_path in PLANTS else name_or_path
    data = yaml_load(filename=path) or {}
    if config_file is not None:
        data = _merge(data, yaml_load(filename=config_file) or {})
    data = _merge(data, parse_overrides(overrides))
    data = _merge(data, changes)
    return scenario_from_dict(data)
