"""The controller's parameters, as typed groups that travel whole.

:class:`AicParams` (the scenario's ``aic`` group) holds the gains, precisions and τ⁻¹ of
the free energy F (paper eq. (3)–(9); :mod:`drake_aic.aic.free_energy`), the action limit
and which blocks implement them; :class:`LearningParams` (the ``learning`` group) says
what the learner descends F for and at which rates, and its bounds. Drake's
``yaml_load_typed`` / ``yaml_dump_typed`` read and write both.

Every gain, precision, bound and limit is a list: one element means that value on every
joint (times I), n elements give one value per joint (:func:`per_joint`). ``tau_inv``
accepts ``.inf`` (the PID limit) and ``0`` (the filter limit).
"""

import math
from dataclasses import dataclass, field
from typing import List

import numpy as np

#: What the learner can learn: τ⁻¹ and the sensory precisions Σ_o⁻¹, Σ_o'⁻¹.
LEARNABLE = ("tau", "sensory_precision")
#: How a learned Σ_o⁻¹, Σ_o'⁻¹ moves: ``free_energy`` (the paper's eq. (11), gradient
#: descent on F) or ``time_ramp`` (the same law with the errors dropped, Ṗ = κ_σ/(2P):
#: P(t) = √(P₀² + κ_σ t) whatever happens, a control for learning).
PRECISION_UPDATES = ("free_energy", "time_ramp")
#: Which belief the action law reads at step k.
ACTION_BELIEFS = ("before_update", "after_update")
#: Which implementation of the three blocks.
BLOCKS = ("fast", "reference", "linear")


def _list(*values):
    return field(default_factory=lambda: list(values))


@dataclass
class AicParams:
    """The AIC's gains and precisions (per joint; one value = the same on every joint).

    Attributes:
        kappa_mu: κ_μ (1/s), the belief's gradient-descent rate.
        kappa_a: κ_a (1/s), the action's gradient-descent rate.
        sigma_mu_inv, sigma_mu_prime_inv: the prior precisions Σ_μ⁻¹, Σ_μ'⁻¹.
        sigma_o_inv, sigma_o_prime_inv: the sensory precisions Σ_o⁻¹, Σ_o'⁻¹ (their
            starting values when learned).
        tau_inv: τ⁻¹ (1/s), the prior's temporal parameter (its start when learned);
            ``.inf`` is the PID limit, ``0`` the filter limit.
        log_det_terms: False: F without −ln|P| (the baseline AIC of Pezzato et al.).
        action_limit: |a| ≤ limit (N or N·m; ``.inf``: no limit).
        action_belief: which belief the action law reads at step k: ``before_update``
            (μ̃_k, a joint Euler step of the gradient flow) or ``after_update`` (μ̃_{k+1},
            as Pezzato's AICpandapickplace.cpp).
        blocks: ``fast`` (float-only blocks with numba kernels), ``reference`` (the
            TemplateSystems: float, AutoDiffXd, Expression; the same numbers) or
            ``linear`` (without learning: the exact discrete linear system in C++).
        initial_mu, initial_mu_prime: the initial belief μ(0), μ'(0); empty: the
            initial state (μ = q(0), μ' = v(0)).
        initial_mu_pp: μ''(0).
        initial_action: a(0).
    """

    kappa_mu: List[float] = _list(20.0)
    kappa_a: List[float] = _list(500.0)
    sigma_mu_inv: List[float] = _list(1.0)
    sigma_mu_prime_inv: List[float] = _list(1.0)
    sigma_o_inv: List[float] = _list(1.0)
    sigma_o_prime_inv: List[float] = _list(1.0)
    tau_inv: List[float] = _list(1.0)
    log_det_terms: bool = True
    action_limit: List[float] = _list(math.inf)
    action_belief: str = "before_update"
    blocks: str = "fast"
    initial_mu: List[float] = field(default_factory=list)
    initial_mu_prime: List[float] = field(default_factory=list)
    initial_mu_pp: List[float] = _list(0.0)
    initial_action: List[float] = _list(0.0)


@dataclass
class LearningParams:
    """What the learner learns, how fast, and its bounds.

    Attributes:
        learn: any of ``tau`` (τ⁻¹) and ``sensory_precision`` (Σ_o⁻¹ and Σ_o'⁻¹).
        kappa_sigma: κ_σ (1/s), the precisions' rate.
        kappa_tau: κ_τ (1/s), τ⁻¹'s rate.
        tau_inv_min: the lower bound of a learned τ⁻¹.
        precision_min, precision_max: the bounds of the learned precisions.
        precision_update: how a learned Σ_o⁻¹, Σ_o'⁻¹ moves (:data:`PRECISION_UPDATES`):
            ``free_energy`` (eq. (11)) or ``time_ramp`` (eq. (11) with ε² = 0, the control
            that ignores the errors).
    """

    learn: List[str] = field(default_factory=list)
    kappa_sigma: List[float] = _list(0.0)
    kappa_tau: List[float] = _list(0.0)
    tau_inv_min: List[float] = _list(0.5)
    precision_min: List[float] = _list(0.01)
    precision_max: List[float] = _list(100.0)
    precision_update: str = "free_energy"


def per_joint(group, name: str, num_joints: int) -> np.ndarray:
    """Field ``name`` of ``group`` as an n-vector (a one-element list broadcast to n)."""
    value = np.asarray(getattr(group, name), dtype=float)
    if value.size == 1:
        return np.full(num_joints, float(value[0]))
    if value.size != num_joints:
        raise ValueError(f"{name}: expected 1 value or {num_joints} (one per joint), got {value.size}")
    return value.copy()
