"""The experiments' plans: YAML shipped in the package, read through importlib.resources."""

from importlib import resources

from pydrake.common.yaml import yaml_load


def load_plan(name: str) -> dict:
    """The shipped plan ``name`` (``panda``, ``msd``) as a dict of plain values."""
    path = resources.files(__name__) / f"{name}.yaml"
    if not path.is_file():
        shipped = sorted(p.name[:-5] for p in resources.files(__name__).iterdir() if p.name.endswith(".yaml"))
        raise ValueError(f"plan: '{name}' is not shipped; allowed: {shipped}")
    return yaml_load(data=path.read_text())
