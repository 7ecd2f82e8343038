"""Reports from templates: Markdown with named placeholders (Jinja2), shipped in the package.

The prose lives in ``drake_aic/experiments/templates/*.md``; the experiment modules
compute the numbers and the facts a sentence depends on (booleans, counts, lists) and
pass them in. Formatting filters: ``g`` (``{:g}``), ``fmt(spec)`` (``format(x, spec)``,
∞ for infinity, — for a missing value), ``gset`` (``{0.5, 1}``), ``gjoin`` (``0.5, 1``), ``time`` (a settling time).
A placeholder the code does not fill is an error, not a blank.
"""

import math
from importlib import resources

import jinja2


def _inf(x):
    return isinstance(x, float) and math.isinf(x)


def _fmt(x, spec=".3f"):
    if x is None:
        return "—"
    return "∞" if _inf(x) else format(x, spec)


def _g(x):
    return format(x, "g")


def _gjoin(values, sep=", "):
    return sep.join(format(v, "g") for v in values)


def _time(x):
    from drake_aic.metrics import SETTLING_BAND

    return f"never within {SETTLING_BAND:.0%}" if _inf(x) else f"{x:.2f} s"


def _load(name):
    path = resources.files(__package__) / "templates" / name
    if not path.is_file():
        return None
    return path.read_text()


_ENV = jinja2.Environment(
    loader=jinja2.FunctionLoader(_load),
    undefined=jinja2.StrictUndefined,
    trim_blocks=True,
    lstrip_blocks=True,
    keep_trailing_newline=True,
    autoescape=False,
)
_ENV.filters.update(g=_g, fmt=_fmt, gjoin=_gjoin, gset=lambda v: "{" + _gjoin(v) + "}", time=_time)


def render(name: str, **context) -> str:
    """The template ``templates/<name>`` filled with ``context``."""
    return _ENV.get_template(name).render(**context)
