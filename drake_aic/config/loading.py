"""Loading scenarios: shipped names or YAML files, ``--config`` layers, ``--set`` overrides.

:func:`load_scenario` merges the shipped scenario (or a YAML file), a ``config_file``
and ``key=value`` overrides, parses the result with Drake's ``yaml_load_typed``
(unknown keys and wrong types are errors) and validates every value
(:mod:`drake_aic.config.validation`), raising ``ValueError`` that names the field and
the allowed range (or the file, for a missing or malformed YAML file). A field of the
flat scenario of earlier versions (``kappa_mu``) is refused with its new name
(``aic.kappa_mu``). :func:`save_scenario` writes the ``scenario.yaml`` that
``load_scenario`` reads back unchanged.
"""

import dataclasses
import math
import os
from importlib import resources
from typing import Any, Mapping

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load, yaml_load_typed

from drake_aic.config.scenario import GROUPS, MOVED, MOVED_INTO_GROUP, PLANTS, SCALAR_LISTS, UNCHECKED, Scenario
from drake_aic.config.bounded import check_value_text, check_yaml_text, read_config_text, yaml_problem
from drake_aic.config.validation import validate
from drake_aic.runs.status import excerpt

def json_safe(x):
    """x with numpy scalars and arrays made Python numbers and lists, and non-finite floats
    made the strings "inf", "-inf" and "nan" (strict JSON has no spelling for them; this is
    the one spelling every file of the project uses)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else str(float(x))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    return x



def from_json_safe(x):
    """json_safe's inverse for numbers: the strings "inf", "-inf" and "nan" are floats again
    (in dicts and lists, at any depth)."""
    if isinstance(x, dict):
        return {k: from_json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [from_json_safe(v) for v in x]
    if isinstance(x, str) and x in ("inf", "-inf", "nan"):
        return float(x)
    return x

def shipped_scenarios() -> list[str]:
    """Names of the shipped scenarios (``drake_aic/scenarios/NAME.yaml``): msd, panda and the arms."""
    folder = resources.files("drake_aic") / "scenarios"
    names = sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))
    return [n for n in ("msd", "panda") if n in names] + [n for n in names if n not in ("msd", "panda")]


def scenario_path(name: str) -> str:
    """Path of a shipped scenario (``msd``, ``panda`` or an arm of :func:`shipped_scenarios`)."""
    path = resources.files("drake_aic") / "scenarios" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"scenario: '{name}' is not shipped; allowed: {shipped_scenarios()}")
    return str(path)


def _set_dotted(d: dict, key: str, value):
    parts = key.split(".")
    for part in parts[:-1]:
        d = d.setdefault(part, {})
        if not isinstance(d, dict):
            raise ValueError(f"--set {key}: '{part}' is set to a value and to sub-fields; allowed: one of them")
    d[parts[-1]] = value


_yaml_problem = yaml_problem


def read_yaml_file(path: str, what: str) -> dict:
    """The top-level mapping of YAML file ``path``; ValueError naming ``what`` and the file
    when it is missing, a folder, not a regular file, too large, not YAML (with line and
    column), too deeply nested, an alias bomb, has a key twice or a ``_`` root key, or is not
    a mapping (:mod:`drake_aic.config.bounded`: every bound checked before it is parsed)."""
    import yaml

    text = read_config_text(path, what)
    check_yaml_text(text, f"{what}: {excerpt(path)}")
    if not text.lstrip("\ufeff").strip():
        return {}  # an empty file: no changes (Drake's loader takes an empty string for no data)
    try:
        data = yaml_load(data=text)
    except (yaml.YAMLError, RuntimeError) as e:
        raise ValueError(f"{what}: {excerpt(path)} is not valid YAML: {_yaml_problem(e)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(
            f"{what}: {excerpt(path)} holds a YAML {type(data).__name__}, not a mapping; allowed: a mapping of "
            "scenario groups (robot, task, aic, learning, gains, sensor, faults, run) and controller"
        )
    return data


def parse_overrides(overrides) -> dict:
    """``["aic.kappa_a=200", "learning.learn=[tau]"]`` → nested dict (values parsed as YAML,
    each one line and bounded: :mod:`drake_aic.config.bounded`)."""
    import yaml

    if isinstance(overrides, (str, bytes)):
        raise ValueError(f"--set: {excerpt(overrides)} is one string; allowed: a list of key=value strings")

    out: dict = {}
    for item in overrides or []:
        if not isinstance(item, str):
            raise ValueError(f"--set: {excerpt(item)} is not a key=value string")
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ValueError(f"--set: expected key=value (e.g. aic.kappa_a=200 or robot.msd.mass=2), got {excerpt(item, 60)}")
        check_value_text(text, f"--set {excerpt(key, 40)[1:-1]}")
        check_yaml_text(f"value: {text}", f"--set {key}", root_underscore=False, syntax=False)
        try:
            value = yaml_load(data=f"value: {text}")["value"]
        except yaml.YAMLError as e:
            problem = getattr(e, "problem", None) or "not valid YAML"
            raise ValueError(
                f"--set {key}: {excerpt(text, 60)} is not a valid YAML value ({problem}); allowed: e.g. 3, .inf, [1, 2] or "
                "[tau, sensory_precision]"
            ) from None
        except (TypeError, KeyError):
            raise ValueError(f"--set {key}: {excerpt(text, 60)} is not a single YAML value; allowed: e.g. 3, .inf or [1, 2]") from None
        _check_moved(key.split(".")[0], value if "." not in key else {})
        _set_dotted(out, key, value)
    return out


def _check_moved(key: str, value) -> None:
    """Refuses a field of the flat scenario of earlier versions, naming where it went."""
    new = MOVED.get(key)
    if new is None and key in MOVED_INTO_GROUP and not isinstance(value, dict):
        new = MOVED_INTO_GROUP[key]
    if new is not None:
        raise ValueError(
            f"{key}: the scenario's fields are grouped now; allowed: {new} (e.g. --set {new}=... or, in YAML, "
            f"{new.split('.')[0]}: {{{new.split('.', 1)[1]}: ...}})"
        )


def _check_layer(data: dict) -> dict:
    """One layer (the scenario file, --config, the --set values) checked for flat names,
    unknown keys and groups that are not mappings before it is merged: a later layer
    must not hide an earlier one's mistake (``run: [1, 2]`` in a file, then ``--set
    run.duration=1``)."""
    for key, value in data.items():
        _check_moved(key, value)
    _check_structure(Scenario, data, "")
    return data


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def scenario_from_dict(data: dict) -> Scenario:
    """Typed load through Drake's yaml_load_typed, then :func:`validate`."""
    if not isinstance(data, dict):
        raise ValueError(f"scenario: {excerpt(data)} is not a mapping; allowed: a mapping of scenario groups")
    for key, value in data.items():
        _check_moved(key, value)
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for name in SCALAR_LISTS + ("learning.learn",):
        group, leaf = name.split(".")
        if isinstance(data.get(group), dict) and data[group].get(leaf) is not None:
            if not isinstance(data[group][leaf], list):
                data[group][leaf] = [data[group][leaf]]
    _check_structure(Scenario, data, "")
    token = UNCHECKED.set(True)
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml_dump(plain(data)) if data else "{}")
    except (RuntimeError, ValueError, TypeError, AssertionError, yaml.YAMLError) as e:
        raise ValueError(_typed_load_error(Scenario, plain(data), e, "")) from None
    finally:
        UNCHECKED.reset(token)
    return validate(scenario)


def plain(x):
    """``x`` with numpy scalars and arrays (at any depth) made Python numbers and lists."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def _plain_in_place(obj) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            _plain_in_place(value)
        elif isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
            for item in value:
                _plain_in_place(item)
        elif isinstance(value, (np.ndarray, np.generic, list, tuple)):
            setattr(obj, f.name, plain(value))


def check_scenario(scenario, *, in_place: bool = False, quiet: bool = False) -> Scenario:
    """The one validation for a Scenario built in code (``Scenario(...)``, a changed field,
    :func:`~drake_aic.runs.diagram.build_diagram`'s argument): it goes through the same
    typed load and :func:`validate` as a YAML file, and the checked copy is returned
    (numpy values made Python's; ``in_place``: ``scenario`` itself is made so).
    ``quiet``: no warnings (they were given when the scenario was loaded)."""
    from drake_aic.config import validation

    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: {excerpt(scenario)} is a {type(scenario).__name__}, not a Scenario; allowed: a "
                         "Scenario (e.g. load_scenario('msd')) or a shipped scenario's name")
    if in_place:
        _plain_in_place(scenario)
    token = validation.QUIET.set(True) if quiet else None
    try:
        return scenario_from_dict(plain(dataclasses.asdict(scenario)))
    finally:
        if token is not None:
            validation.QUIET.reset(token)


def _check_structure(schema, data: dict, prefix: str) -> None:
    """Unknown keys and non-mappings for nested dataclass fields (Drake's typed loader asserts on those)."""
    fields = {f.name: f for f in dataclasses.fields(schema)}
    for key, value in data.items():
        if key not in fields:
            raise ValueError(f"{prefix}{excerpt(key, 40)[1:-1] if isinstance(key, str) else excerpt(key, 40)}: unknown field; allowed: one of {sorted(fields)}")
        kind = fields[key].type
        if dataclasses.is_dataclass(kind):
            if not isinstance(value, dict):
                raise ValueError(
                    f"{prefix}{key}: {excerpt(value)} is not valid; allowed: a mapping with the fields "
                    f"{[f.name for f in dataclasses.fields(kind)]} (e.g. --set {prefix}{key}.{dataclasses.fields(kind)[0].name}=1)"
                )
            _check_structure(kind, value, f"{prefix}{key}.")


_TYPE_NAMES = {
    "typing.List[float]": "a number or a list of numbers",
    "typing.List[str]": "a list of names",
    "typing.List[int]": "a list of integers",
    "<class 'float'>": "a number",
    "<class 'int'>": "an integer",
    "<class 'bool'>": "true or false",
    "<class 'str'>": "a name",
    "typing.Optional[float]": "a number, or null for the robot preset's",
    "typing.Optional[int]": "an integer, or null for the robot preset's",
    "typing.Optional[str]": "a name, or null for the robot preset's",
    "typing.List[drake_aic.config.scenario.SensorFault]": "a list of mappings with keys kind, channel, joints, start, "
    "duration, magnitude",
}


def _typed_load_error(schema, data: dict, error: Exception, prefix: str) -> str:
    """Names the (possibly nested) field that Drake's typed loader refused (its own message may not)."""
    for key, value in data.items():
        f = next((f for f in dataclasses.fields(schema) if f.name == key), None)
        if f is not None and dataclasses.is_dataclass(f.type) and isinstance(value, dict):
            message = _typed_load_error(f.type, value, error, f"{prefix}{key}.")
            if message is not None:
                return message
            continue
        try:
            yaml_load_typed(schema=schema, data=yaml_dump({key: value}))
        except (RuntimeError, ValueError, TypeError, AssertionError) as e:
            expected = _TYPE_NAMES.get(str(f.type), f"a {getattr(f.type, '__name__', f.type)}") if f else "a known field"
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            reason = reason if len(reason) <= 120 else reason[:100] + "..."
            return f"{prefix}{key}: {excerpt(value)} is not valid ({reason}); allowed: {expected}"
    return None if prefix else f"scenario: {excerpt(str(error).splitlines()[0] if str(error) else type(error).__name__, 160)}"


def apply(scenario: Scenario, changes: Mapping[str, Any]) -> Scenario:
    """``scenario`` with typed ``changes`` (dotted fields: ``aic.tau_inv``, ``robot.msd.mass``)
    layered over it and loaded again through the typed loader (validated; a scalar for a
    per-joint field is a one-element list)."""
    data = dataclasses.asdict(scenario)
    if not isinstance(changes, Mapping):
        raise ValueError(f"changes: {excerpt(changes)} is not a mapping; allowed: dotted fields → values, e.g. "
                         "{'run.duration': 3.0}")
    for key, value in changes.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"changes: the key {excerpt(key)} is not a dotted field name; allowed: e.g. 'aic.kappa_mu'")
        parts = key.split(".")
        if len(parts) == 1 or parts[0] not in GROUPS:
            _check_moved(parts[0], {} if len(parts) > 1 else value)
        target = data
        for part in parts[:-1]:
            if not isinstance(target.get(part), dict):
                raise ValueError(f"{key}: '{part}' is not a group of the scenario")
            target = target[part]
        if parts[-1] not in target:
            raise ValueError(f"{key}: unknown field; allowed: one of {sorted(target)}")
        target[parts[-1]] = plain(value)
    if data["robot"]["plant"] != scenario.robot.plant:
        raise ValueError(
            f"robot.plant: changing '{scenario.robot.plant}' to {excerpt(data['robot']['plant'], 40)} would run this "
            "scenario's gains, limits and initial state on another plant; allowed: start from that plant's scenario "
            "(load_scenario)")
    return scenario_from_dict(data)


def load_scenario(name_or_path: str = "msd", overrides=None, *, config_file=None, changes: Mapping | None = None) -> Scenario:
    """Loads a shipped scenario by name (``msd``, ``panda``) or a YAML file, then merges
    ``config_file`` (YAML, any subset of fields) over it, then ``key=value`` overrides
    (``["aic.kappa_mu=10"]``), then ``changes`` (dotted fields → typed values), and
    validates the result.

    A shipped scenario's ``robot.plant`` cannot be changed (its gains, limits and initial
    state belong to that plant): start from the other shipped scenario instead."""
    if isinstance(name_or_path, os.PathLike):
        name_or_path = os.fspath(name_or_path)
    if isinstance(name_or_path, bool) or not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f"scenario: {excerpt(name_or_path)} is not a name or a path; allowed: a shipped scenario "
                         f"({', '.join(shipped_scenarios())}) or a YAML file's path")
    if overrides is not None and (isinstance(overrides, (str, bytes)) or not all(isinstance(o, str) for o in overrides)):
        raise ValueError(f"overrides: {excerpt(overrides)} is not a list of 'key=value' strings; allowed: e.g. "
                         "['aic.kappa_mu=10']")
    shipped = name_or_path in shipped_scenarios()
    path = scenario_path(name_or_path) if shipped else name_or_path
    data = read_yaml_file(path, "scenario")

    def plant_of(d):
        return d["robot"].get("plant", "msd") if isinstance(d.get("robot"), dict) else "msd"

    _check_layer(data)
    plant = plant_of(data)
    if config_file is not None:
        data = _merge(data, _check_layer(read_yaml_file(config_file, "--config")))
    data = _merge(data, _check_layer(parse_overrides(overrides)))
    other = plant_of(data)
    if shipped and other != plant and other in PLANTS:
        raise ValueError(
            f"robot.plant: '{other}' would run the shipped '{name_or_path}' scenario (its gains, limits and "
            f"initial state) on another plant; allowed: robot.plant: {plant}, or start from "
            + (f"the '{other}' scenario (drake-aic simulate {other} ...)" if other != "arm" else
               f"an arm's scenario (one of {shipped_scenarios()[2:]})")
        )
    scenario = scenario_from_dict(data)
    return apply(scenario, changes) if changes else scenario


def save_scenario(scenario: Scenario, path: str) -> str:
    """Writes ``scenario`` as YAML (Drake's ``yaml_dump_typed``; every field, atomically) to
    ``path``; :func:`load_scenario` reads it back to an equal Scenario."""
    from drake_aic.runs.outputs import write_atomic

    text = "# drake-aic scenario (load_scenario / --config reads it back)\n" + yaml_dump_typed(scenario)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    return write_atomic(path, write)
