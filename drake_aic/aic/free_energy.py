r"""The free-energy model of Baioumy et al. (ICRA 2021), written once.

Everything here is per joint (all covariance matrices are diagonal), acts
elementwise on numpy arrays, and is generic over the scalar type: the same
functions run on ``float`` arrays, on arrays of ``AutoDiffXd`` and on arrays of
``symbolic.Expression``. The three Drake blocks (estimator, controller,
learner) call these functions and contain no math of their own; the fast float
blocks call the same functions compiled by numba (:mod:`drake_aic.aic.fast.compiled`),
so everything here must stay within what numba compiles: numpy calls on float
arrays, the named tuples below, no keyword-only arguments.

Notation (P = Σ⁻¹ is a precision, β = τ⁻¹; paper §III-B, eq. (5); equation numbers are those of the paper's LaTeX source)::

    ε_o  = o  − μ            ε_o' = o' − μ'
    ε_μ  = μ' − β(μ_d − μ)   ε_μ' = μ'' + β μ'
    F    = ½ Σ_i (P_i ε_i² − ln P_i)       i ∈ {o, o', μ, μ'}

Gradients, with the paper's typos corrected (derived in ``docs/equations.md``)::

    ∂F/∂μ   = β P_μ ε_μ − P_o ε_o
    ∂F/∂μ'  = P_μ ε_μ + β P_μ' ε_μ' − P_o' ε_o'
    ∂F/∂μ'' = P_μ' ε_μ'
    ∂F/∂P_i = ½ (ε_i² − 1/P_i)         (½ ε_i² without the log-det terms)
    ∂F/∂β   = −P_μ ε_μ (μ_d − μ) + P_μ' ε_μ' μ'
    ∂F/∂a   = P_o ε_o + P_o' ε_o'        (∂o/∂a taken as I)

Gradient-flow update laws (κ's in 1/s; eq. (6)–(7), (8)–(9), (11), (12))::

    μ̇ = μ' − κ_μ ∂F/∂μ     μ̇' = μ'' − κ_μ ∂F/∂μ'     μ̇'' = −κ_μ ∂F/∂μ''
    ȧ = −κ_a ∂F/∂a          Ṗ_o = −κ_σ ∂F/∂P_o         β̇ = −κ_τ ∂F/∂β

The τ limits (paper §IV-E). As β → ∞ the belief is pinned to the prior's mode,
μ = μ_d, μ' = μ'' = 0, and both prior errors vanish (:func:`pid_limit_belief`);
the action law is then a PI controller with P gain κ_a P_o' and I gain κ_a P_o
(:func:`equivalent_pid_gains`). β = 0 is exact as it stands: the prior no
longer mentions the target and the estimator is a filter in generalised
coordinates.
"""

import math
from typing import NamedTuple

import numpy as np


class PredictionErrors(NamedTuple):
    """ε_o, ε_o', ε_μ, ε_μ' (each n)."""

    o: np.ndarray
    o_prime: np.ndarray
    mu: np.ndarray
    mu_prime: np.ndarray

    def stacked(self) -> np.ndarray:
        """The 4n vector [ε_o; ε_o'; ε_μ; ε_μ'] of the ``prediction_errors`` port."""
        return np.concatenate(self)


class Precisions(NamedTuple):
    """Diagonals of Σ_o⁻¹, Σ_o'⁻¹, Σ_μ⁻¹, Σ_μ'⁻¹ (each n)."""

    o: np.ndarray
    o_prime: np.ndarray
    mu: np.ndarray
    mu_prime: np.ndarray


class Belief(NamedTuple):
    """The generalised-coordinate belief μ̃ = (μ, μ', μ'') (each n)."""

    mu: np.ndarray
    mu_prime: np.ndarray
    mu_pp: np.ndarray

    @staticmethod
    def from_vector(x, n: int) -> "Belief":
        return Belief(x[:n], x[n : 2 * n], x[2 * n : 3 * n])

    def stacked(self) -> np.ndarray:
        return np.concatenate(self)


def sensory_prediction_errors(o, o_prime, belief: Belief) -> PredictionErrors:
    """ε_o and ε_o' only (the prior errors left as None): all the action law needs."""
    return PredictionErrors(o - belief.mu, o_prime - belief.mu_prime, None, None)


def prediction_errors(o, o_prime, belief: Belief, mu_d, tau_inv) -> PredictionErrors:
    """The four prediction errors of paper §III-B."""
    mu, mu_prime, mu_pp = belief
    return PredictionErrors(
        o - mu,
        o_prime - mu_prime,
        mu_prime - tau_inv * (mu_d - mu),
        mu_pp + tau_inv * mu_prime,
    )


def log(x):
    """ln x: the C library's for a float (numpy's vectorised log can differ from it in the
    last bit, and the compiled copy of this module uses the C library's), the scalar's
    own for AutoDiffXd and Expression."""
    return math.log(x) if isinstance(x, float) else np.log(x)


def free_energy(errors: PredictionErrors, precisions: Precisions, log_det: bool = True):
    """F = ½ Σ_i (P_i ε_i² − ln P_i), eq. (5), up to its constant.

    With ``log_det=False`` the ln P terms are dropped, as in the baseline AIC
    of Pezzato et al. (RA-L 2020).
    """
    total = 0.0
    for e, p in zip(errors, precisions):
        for i in range(len(e)):  # one scalar order for numpy, numba and the symbolic scalars
            total = total + p[i] * e[i] * e[i]
            if log_det:
                total = total - log(p[i])
    return 0.5 * total


def gradient_belief(errors: PredictionErrors, precisions: Precisions, tau_inv):
    """(∂F/∂μ, ∂F/∂μ', ∂F/∂μ'')."""
    e, p = errors, precisions
    weighted_mu = p.mu * e.mu  # P_μ ε_μ
    weighted_mu_prime = p.mu_prime * e.mu_prime  # P_μ' ε_μ' = ∂F/∂μ''
    d_mu = tau_inv * weighted_mu - p.o * e.o
    d_mu_p = weighted_mu + tau_inv * weighted_mu_prime - p.o_prime * e.o_prime
    return d_mu, d_mu_p, weighted_mu_prime


def gradient_action(errors: PredictionErrors, precisions: Precisions):
    """∂F/∂a = P_o ε_o + P_o' ε_o', with ∂õ/∂a taken as the identity (eq. (8)–(9))."""
    return precisions.o * errors.o + precisions.o_prime * errors.o_prime


def gradient_sensory_precision(errors: PredictionErrors, precisions: Precisions, log_det: bool = True):
    """(∂F/∂P_o, ∂F/∂P_o') = ½(ε² − 1/P) per diagonal element (eq. (11))."""
    if log_det:
        return (
            0.5 * (errors.o * errors.o - 1.0 / precisions.o),
            0.5 * (errors.o_prime * errors.o_prime - 1.0 / precisions.o_prime),
        )
    return 0.5 * errors.o * errors.o, 0.5 * errors.o_prime * errors.o_prime


def gradient_tau_inv(errors: PredictionErrors, precisions: Precisions, belief: Belief, mu_d):
    """∂F/∂τ⁻¹ = −P_μ ε_μ (μ_d − μ) + P_μ' ε_μ' μ' per diagonal element (eq. (12), corrected)."""
    return -precisions.mu * errors.mu * (mu_d - belief.mu) + precisions.mu_prime * errors.mu_prime * belief.mu_prime


def belief_rate(errors: PredictionErrors, precisions: Precisions, belief: Belief, tau_inv, kappa_mu) -> Belief:
    """dμ̃/dt = Dμ̃ − κ_μ ∂F/∂μ̃ (eq. (6)–(7)); D shifts (μ, μ', μ'') to (μ', μ'', 0)."""
    d_mu, d_mu_p, d_mu_pp = gradient_belief(errors, precisions, tau_inv)
    return Belief(
        mu=belief.mu_prime - kappa_mu * d_mu,
        mu_prime=belief.mu_pp - kappa_mu * d_mu_p,
        mu_pp=-kappa_mu * d_mu_pp,
    )


def action_rate(errors: PredictionErrors, precisions: Precisions, kappa_a):
    """da/dt = −κ_a (P_o ε_o + P_o' ε_o') (eq. (9))."""
    return -kappa_a * gradient_action(errors, precisions)


def sensory_precision_rate(errors: PredictionErrors, precisions: Precisions, kappa_sigma, log_det: bool = True):
    """(dP_o/dt, dP_o'/dt) = −κ_σ ∂F/∂P (eq. (11))."""
    g_o, g_op = gradient_sensory_precision(errors, precisions, log_det=log_det)
    return -kappa_sigma * g_o, -kappa_sigma * g_op


def sensory_precision_ramp_rate(precisions: Precisions, kappa_sigma):
    """(dP_o/dt, dP_o'/dt) = κ_σ/(2P): eq. (11) with the errors dropped (ε² = 0), a pure
    time ramp. With the log-det terms the precision law is Ṗ = (κ_σ/2P)(1 − P ε²), so
    where P ε² ≪ 1 the learned precision follows this ramp; its solution is
    P(t) = √(P₀² + κ_σ t) (:func:`time_ramp_precision`). A control for learning, not
    the paper's method."""
    return 0.5 * kappa_sigma / precisions.o, 0.5 * kappa_sigma / precisions.o_prime


def time_ramp_precision(p0, kappa_sigma, t):
    """P(t) = √(P₀² + κ_σ t), the solution of Ṗ = κ_σ/(2P) (:func:`sensory_precision_ramp_rate`)."""
    return np.sqrt(p0 * p0 + kappa_sigma * t)


def tau_inv_rate(errors: PredictionErrors, precisions: Precisions, belief: Belief, mu_d, kappa_tau):
    """dτ⁻¹/dt = −κ_τ ∂F/∂τ⁻¹ (eq. (12))."""
    return -kappa_tau * gradient_tau_inv(errors, precisions, belief, mu_d)


# The rate convention of the authors' mass-spring-damper script
# (MoBaioumy/active_inference_panda_paper, examples/mass_spring_damper/main.py) and of the
# printed eq. (12): ∂F/∂τ⁻¹ written with a factor 2, the precision gradient without the ½,
# so both of its flows are −2 κ times the gradient of F. The same behaviour here needs
# κ (ours) = AUTHORS_RATE_FACTOR · κ (authors'), for κ_τ and κ_σ (docs/equations.md §5).
AUTHORS_RATE_FACTOR = 2.0


def rate_from_authors(kappa_authors):
    """κ_τ or κ_σ in this project's convention from a rate in the authors' (docs/equations.md §5)."""
    return AUTHORS_RATE_FACTOR * kappa_authors


def rate_to_authors(kappa):
    """κ_τ or κ_σ of this project in the authors' convention (the inverse of :func:`rate_from_authors`)."""
    return kappa / AUTHORS_RATE_FACTOR


def pid_limit_belief(mu_d) -> Belief:
    """The belief in the τ⁻¹ → ∞ limit: μ = μ_d, μ' = μ'' = 0 (paper §IV-D/E)."""
    zero = 0.0 * mu_d
    return Belief(mu=1.0 * mu_d, mu_prime=zero, mu_pp=zero)


def pid_limit_errors(o, o_prime, mu_d) -> PredictionErrors:
    """Prediction errors in the τ⁻¹ → ∞ limit.

    The belief sits on the prior's mode, so ε_μ = ε_μ' = 0 (the limit of
    β(μ_d − μ) along the flow is 0, not ∞·0) and ε_o = o − μ_d, ε_o' = o'.
    """
    zero = 0.0 * mu_d
    return PredictionErrors(o=o - mu_d, o_prime=1.0 * o_prime, mu=zero, mu_prime=zero)


def equivalent_pid_gains(kappa_a, precisions_o, precisions_o_prime):
    """(kp, ki) = (κ_a P_o', κ_a P_o): the PI controller the AIC becomes as τ⁻¹ → ∞."""
    return kappa_a * precisions_o_prime, kappa_a * precisions_o
