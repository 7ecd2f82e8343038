"""numba compilations of :mod:`drake_aic.aic.free_energy`'s functions, and the step kernels.

One copy of the math: the functions below are not rewritten. :func:`_compile`
takes each function of :mod:`drake_aic.aic.free_energy` (its code object, defaults
and docstring) and compiles it with ``numba.njit`` in a namespace where the
functions it calls are the compiled ones, so ``belief_rate`` calls the compiled
``gradient_belief``, and so on. The step kernels at the end only glue those
calls into one Euler step per block, in the same order of operations as the
reference blocks, so the results are the same to the last bit (numba compiles
without ``fastmath``: no reassociation, no fused multiply-add).

``free_energy`` is written as one scalar loop (no ``@``: numba's needs SciPy's
BLAS), so numpy, numba and the symbolic scalars add its terms in the same order.

numba's file cache (``cache=True``) keeps the machine code between processes.
It is written to ``$NUMBA_CACHE_DIR`` when that is set, else beside the source
(``drake_aic/aic/__pycache__``) when that is writable, else under
``$XDG_CACHE_HOME/numba`` (``~/.cache/numba``). Without numba, or where it cannot
load, :data:`AVAILABLE` is False and :func:`drake_aic.runs.diagram.build_diagram` uses
the reference blocks (slower, same results).
"""

import math
import os
import types

import numpy as np

from drake_aic.aic import free_energy as fe

try:
    import numba

    AVAILABLE = True
    WHY_NOT = ""
except Exception as error:  # ImportError, or llvmlite failing to load its library
    numba = None
    AVAILABLE = False
    WHY_NOT = f"{type(error).__name__}: {error}"

#: The functions of free_energy the kernels use (compiled in this order: callees first).
FUNCTIONS = (
    "prediction_errors",
    "sensory_prediction_errors",
    "gradient_belief",
    "gradient_action",
    "gradient_sensory_precision",
    "gradient_tau_inv",
    "belief_rate",
    "action_rate",
    "sensory_precision_rate",
    "sensory_precision_ramp_rate",
    "tau_inv_rate",
    "pid_limit_belief",
    "pid_limit_errors",
    "equivalent_pid_gains",
    "free_energy",
)


def _jit(function):
    return numba.njit(cache=True)(function) if AVAILABLE else function


def _compile(module, names) -> dict:
    """{name: compiled copy of module.name}; each copy's globals hold the compiled callees
    (and ``log`` is ``math.log``, which numba compiles to the C library's, as the module's
    ``log`` is for floats)."""
    namespace = dict(vars(module), log=math.log)
    for name in names:
        f = getattr(module, name)
        copy = types.FunctionType(f.__code__, namespace, name, f.__defaults__, f.__closure__)
        copy.__kwdefaults__ = f.__kwdefaults__
        copy.__doc__ = f.__doc__
        copy.__qualname__ = f.__qualname__
        namespace[name] = _jit(copy)
    return {name: namespace[name] for name in names}


_fe = _compile(fe, FUNCTIONS)
prediction_errors = _fe["prediction_errors"]
sensory_prediction_errors = _fe["sensory_prediction_errors"]
belief_rate = _fe["belief_rate"]
action_rate = _fe["action_rate"]
sensory_precision_rate = _fe["sensory_precision_rate"]
sensory_precision_ramp_rate = _fe["sensory_precision_ramp_rate"]
tau_inv_rate = _fe["tau_inv_rate"]
pid_limit_belief = _fe["pid_limit_belief"]
pid_limit_errors = _fe["pid_limit_errors"]
equivalent_pid_gains = _fe["equivalent_pid_gains"]
free_energy = _fe["free_energy"]
Belief, PredictionErrors, Precisions = fe.Belief, fe.PredictionErrors, fe.Precisions


# --- step kernels (glue only: slicing, Euler, clip, the PID-mode mask) -------------
# u is the role's inputs stacked in port order followed by its parameters (k rows of n),
# x its state.


def _estimator_terms(u, x, n, pid, any_pid):
    """(belief, τ⁻¹ as used, prediction errors, o, μ_d) as the reference estimator's _evaluate."""
    o, o_prime = u[:n], u[n : 2 * n]
    mu_d = u[2 * n : 3 * n]
    tau_inv = u[5 * n : 6 * n]
    x = x.copy()  # a writable copy: the PID branch's belief must have the same type
    belief = Belief(x[:n], x[n : 2 * n], x[2 * n : 3 * n])
    if not any_pid:
        return belief, tau_inv, prediction_errors(o, o_prime, belief, mu_d, tau_inv)
    limit = pid_limit_belief(mu_d)
    belief = Belief(
        np.where(pid, limit.mu, belief.mu),
        np.where(pid, limit.mu_prime, belief.mu_prime),
        np.where(pid, limit.mu_pp, belief.mu_pp),
    )
    tau_inv = np.where(pid, 0.0 * mu_d, tau_inv)
    e = prediction_errors(o, o_prime, belief, mu_d, tau_inv)
    lim = pid_limit_errors(o, o_prime, mu_d)
    errors = PredictionErrors(
        np.where(pid, lim.o, e.o),
        np.where(pid, lim.o_prime, e.o_prime),
        np.where(pid, lim.mu, e.mu),
        np.where(pid, lim.mu_prime, e.mu_prime),
    )
    return belief, tau_inv, errors


def estimator_belief(u, x, n, pid, any_pid):
    """The ``belief`` port: the state, with PID-mode joints at the prior's mode."""
    b = _estimator_terms(u, x, n, pid, any_pid)[0]
    return np.concatenate((b.mu, b.mu_prime, b.mu_pp))


def estimator_errors(u, x, n, pid, any_pid):
    """The ``prediction_errors`` port [ε_o; ε_o'; ε_μ; ε_μ']."""
    e = _estimator_terms(u, x, n, pid, any_pid)[2]
    return np.concatenate((e.o, e.o_prime, e.mu, e.mu_prime))


def estimator_free_energy(u, x, n, pid, any_pid, log_det):
    """The ``free_energy`` port: F of the port's prediction errors and the precisions."""
    errors = _estimator_terms(u, x, n, pid, any_pid)[2]
    precisions = Precisions(u[3 * n : 4 * n], u[4 * n : 5 * n], u[7 * n : 8 * n], u[8 * n :])
    return free_energy(errors, precisions, log_det)


def estimator_step(u, x, h, n, pid, any_pid):
    """The belief after one Euler step of eq. (6), as the reference estimator's _update."""
    belief, tau_inv, errors = _estimator_terms(u, x, n, pid, any_pid)
    p_sense = u[3 * n : 5 * n]
    p = u[6 * n :]
    kappa_mu = p[:n]
    precisions = Precisions(p_sense[:n], p_sense[n:], p[n : 2 * n], p[2 * n : 3 * n])
    rate = belief_rate(errors, precisions, belief, tau_inv, kappa_mu)
    new = np.concatenate((belief.mu, belief.mu_prime, belief.mu_pp)) + h * np.concatenate(
        (rate.mu, rate.mu_prime, rate.mu_pp)
    )
    if any_pid:
        limit = pid_limit_belief(u[2 * n : 3 * n])
        stacked = np.concatenate((limit.mu, limit.mu_prime, limit.mu_pp))
        pid3 = np.concatenate((pid, pid, pid))
        new = np.where(pid3, stacked, new)
    return new


def controller_step(u, h, n):
    """[a after one Euler step of eq. (8) and the clip; 1 where the clip acted], or an
    empty vector when an input is not finite (the block then names the port)."""
    if not np.isfinite(u[: 7 * n]).all():
        return np.empty(0)
    p = u[8 * n :]
    o, o_prime = u[:n], u[n : 2 * n]
    belief = Belief(u[2 * n : 3 * n], u[3 * n : 4 * n], u[4 * n : 5 * n])
    p_sense = u[5 * n : 7 * n]
    a = u[7 * n : 8 * n]
    kappa_a, limit = p[:n], p[n : 2 * n]
    errors = sensory_prediction_errors(o, o_prime, belief)
    precisions = Precisions(p_sense[:n], p_sense[n:], None, None)
    a_new = a + h * action_rate(errors, precisions, kappa_a)
    clipped = np.minimum(np.maximum(a_new, -limit), limit)
    flags = (clipped != a_new).astype(np.float64)
    return np.concatenate((clipped, flags))


def learner_step(u, x, h, n, pid, any_pid, learn_precision, learn_tau, log_det, ramp):
    """[Σ_o⁻¹; Σ_o'⁻¹; τ⁻¹] after one Euler step of eq. (11)–(12) and the projections
    (``ramp``: eq. (11) with ε² = 0, the time-ramp control)."""
    p = u[8 * n :]
    o, o_prime = u[:n], u[n : 2 * n]
    belief = Belief(u[2 * n : 3 * n], u[3 * n : 4 * n], u[4 * n : 5 * n])
    mu_d = u[5 * n : 6 * n]
    p_prior = u[6 * n : 8 * n]
    kappa_sigma, kappa_tau = p[:n], p[n : 2 * n]
    precision_min, precision_max, tau_inv_min = p[2 * n : 3 * n], p[3 * n : 4 * n], p[4 * n : 5 * n]
    p_sense = x[: 2 * n]
    tau_inv = x[2 * n : 3 * n]
    precisions = Precisions(p_sense[:n], p_sense[n:], p_prior[:n], p_prior[n:])
    finite_tau = np.where(pid, 0.0 * mu_d, tau_inv) if any_pid else tau_inv
    errors = prediction_errors(o, o_prime, belief, mu_d, finite_tau)
    new_p = p_sense
    new_tau = tau_inv
    if learn_precision:
        if ramp and log_det:
            g_o, g_op = sensory_precision_ramp_rate(precisions, kappa_sigma)
        elif ramp:
            g_o, g_op = 0.0 * kappa_sigma, 0.0 * kappa_sigma
        else:
            g_o, g_op = sensory_precision_rate(errors, precisions, kappa_sigma, log_det=log_det)
        lo = np.concatenate((precision_min, precision_min))
        hi = np.concatenate((precision_max, precision_max))
        new_p = np.minimum(np.maximum(p_sense + h * np.concatenate((g_o, g_op)), lo), hi)
    if learn_tau:
        d_tau = tau_inv_rate(errors, precisions, belief, mu_d, kappa_tau)
        new_tau = np.maximum(finite_tau + h * d_tau, tau_inv_min)
        if any_pid:
            new_tau = np.where(pid, tau_inv, new_tau)
    return np.concatenate((new_p, new_tau))


def torque_limit_step(request, x, step, effort, n):
    """The TorqueLimiter's next state [torque; effort counts; rate counts] from its state
    x = [previous torque; counts] (rate limit first, then effort limit, as
    :func:`drake_aic.plants.torque_limiter._limit`); an empty vector if the request
    holds NaN."""
    if np.isnan(request).any():
        return np.empty(0)
    prev = x[:n]
    delta = request - prev
    rate_active = np.abs(delta) > step
    rate_limited = prev + np.minimum(np.maximum(delta, -step), step)
    effort_active = np.abs(rate_limited) > effort
    out = np.minimum(np.maximum(rate_limited, -effort), effort)
    effort_counts = x[n : 2 * n] + effort_active.astype(np.float64)
    rate_counts = x[2 * n :] + rate_active.astype(np.float64)
    return np.concatenate((out, effort_counts, rate_counts))


_estimator_terms = _jit(_estimator_terms)
estimator_belief = _jit(estimator_belief)
estimator_errors = _jit(estimator_errors)
estimator_free_energy = _jit(estimator_free_energy)
estimator_step = _jit(estimator_step)
controller_step = _jit(controller_step)
learner_step = _jit(learner_step)
torque_limit_step = _jit(torque_limit_step)


def kernels_cached() -> bool:
    """Whether numba's file cache already holds the blocks' kernels, so that a run starts
    without compiling (a first run compiles them once, 10–30 s). True without numba (nothing
    to compile) and when numba's cache cannot be inspected."""
    if not AVAILABLE:
        return True
    for kernel in (estimator_step, controller_step, learner_step, torque_limit_step):
        try:
            index = kernel._cache._cache_file._index_path  # numba's cache index of that kernel
        except AttributeError:
            return True
        if not os.path.exists(index):
            return False
    return True
