"""Plumbing shared by the three active-inference blocks (no math lives here).

* :class:`NamedParameters` keeps per-joint numeric parameters in the Context by
  name, so one built diagram serves a whole sweep.
* :func:`clip` and :func:`exceeds` are scalar-type-generic (float, AutoDiffXd,
  symbolic.Expression) versions of ``np.clip`` and ``abs(x) > limit``.
"""

import numpy as np
import pydrake.math as dmath
from pydrake.symbolic import Expression, if_then_else
from pydrake.systems.framework import BasicVector_


class NamedParameters:
    """Mixin for LeafSystem_[T]: numeric parameters addressed by name."""

    def _init_parameters(self, T):
        self._T = T
        self._param_index = {}
        self._param_size = {}

    def _declare_parameter(self, name: str, default) -> int:
        default = np.asarray(default, dtype=float)
        index = self.DeclareNumericParameter(BasicVector_[self._T](default))
        self._param_index[name] = index
        self._param_size[name] = default.size
        return index

    def parameter_names(self) -> list[str]:
        """Names of this block's numeric parameters, in declaration order."""
        return list(self._param_index)

    def get_parameter(self, context, name: str) -> np.ndarray:
        """The per-joint value of parameter ``name`` in ``context`` (this block's own context)."""
        return context.get_numeric_parameter(self._param_index[name]).CopyToVector()

    def set_parameter(self, context, name: str, value) -> None:
        """Sets parameter ``name`` (a scalar means the same value on every joint)."""
        if name not in self._param_index:
            raise ValueError(f"{self.get_name()}: unknown parameter '{name}'; known: {self.parameter_names()}")
        value = per_joint(value, self._param_size[name])
        context.get_mutable_numeric_parameter(self._param_index[name]).SetFromVector(value)


def per_joint(value, n: int) -> np.ndarray:
    """A scalar (the same on every joint) or an n-vector, as a float n-vector."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


def clip(x, lo, hi):
    """Elementwise min(max(x, lo), hi) for any scalar type."""
    if x.dtype != object:
        return np.clip(x, lo, hi)
    return np.array([dmath.min(dmath.max(xi, li), hi_) for xi, li, hi_ in zip(x, lo, hi)])


def exceeds(x, lo, hi):
    """Elementwise 1.0 where x lies outside [lo, hi], else 0.0, for any scalar type."""
    if x.dtype != object:
        return ((x < lo) | (x > hi)).astype(float)
    out = []
    for xi, li, hi_ in zip(x, lo, hi):
        if isinstance(xi, Expression):
            out.append(if_then_else(xi < li, Expression(1.0), if_then_else(xi > hi_, Expression(1.0), Expression(0.0))))
        else:
            out.append(type(xi)(1.0 if (xi < li or xi > hi_) else 0.0))
    return np.array(out)


def all_finite(*arrays) -> bool:
    """True unless a float array holds NaN or ±inf (non-float scalar types are not checked)."""
    return all(a.dtype == object or np.all(np.isfinite(a)) for a in arrays)
