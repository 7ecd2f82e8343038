"""Reports from templates: Markdown with named placeholders (Jinja2), shipped in the package.

The prose lives in ``drake_aic/experiments/templates/*.md``; the experiment modules
compute the numbers and the facts a sentence depends on (booleans, counts, lists) and
pass them in. Formatting filters: ``g`` (``{:g}``), ``fmt(spec)`` (``format(x, spec)``,
∞ for infinity, — for a missing value: None or NaN), ``gset`` (``{0.5, 1}``), ``gjoin`` (``0.5, 1``), ``time`` (a settling time).
A placeholder the code does not fill is an error, not a blank. Another package's templates
(``drake_aic/bench/templates``) use the same filters through :func:`environment`.
"""

import functools
import math
from importlib import resources

import jinja2


def _inf(x):
    return isinstance(x, float) and math.isinf(x)


def _fmt(x, spec=".3f"):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return "∞" if _inf(x) else format(x, spec)


def _g(x):
    return format(x, "g")


def _gjoin(values, sep=", "):
    return sep.join(format(v, "g") for v in values)


def _time(x):
    from drake_aic.runs.metrics import SETTLING_BAND

    return f"never within {SETTLING_BAND:.0%}" if _inf(x) else f"{x:.2f} s"


def _loader(package: str):
    def load(name):
        path = resources.files(package) / "templates" / name
        return path.read_text() if path.is_file() else None

    return jinja2.FunctionLoader(load)


@functools.cache
def environment(package: str = __package__) -> jinja2.Environment:
    """The Jinja2 environment of the templates shipped in ``<package>/templates/``."""
    env = jinja2.Environment(
        loader=_loader(package),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )
    env.filters.update(g=_g, fmt=_fmt, gjoin=_gjoin, gset=lambda v: "{" + _gjoin(v) + "}", time=_time)
    return env


def render(name: str, **context) -> str:
    """The template ``templates/<name>`` of this package filled with ``context``."""
    return environment().get_template(name).render(**context)
