"""Hyperparameter learning by free-energy descent: Σ_o⁻¹, Σ_o'⁻¹ and τ⁻¹."""

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_aic.aic import free_energy as fe
from drake_aic.aic._systems import NamedParameters, at_least, clip, per_joint
from drake_aic.aic.params import LEARNABLE, PRECISION_UPDATES


@TemplateSystem.define("HyperparameterLearner_")
def HyperparameterLearner_(T):
    class Impl(LeafSystem_[T], NamedParameters):
        """Precision and temporal-parameter updates, paper eq. (11)–(12) (corrected).

        .. pydrake_system::

            name: learner
            input_ports:
            - observation
            - belief
            - target
            - prior_precision
            output_ports:
            - sensory_precision
            - tau_inverse

        Ports (n joints): ``observation`` = [o; o'] (2n), ``belief`` =
        [μ; μ'; μ''] (3n), ``target`` = μ_d (n), ``prior_precision`` =
        [diag Σ_μ⁻¹; diag Σ_μ'⁻¹] (2n, from the estimator's parameters; only
        the τ⁻¹ gradient uses it). ``sensory_precision`` = [diag Σ_o⁻¹;
        diag Σ_o'⁻¹] (2n) and ``tau_inverse`` = diag τ⁻¹ (n) are the state.

        Updates, forward Euler every ``time_step`` seconds, only for what
        ``learn`` enables:

        * ``sensory_precision``: P ← P − h κ_σ ½(ε² − 1/P) (½ε² without the
          log-det terms), then projected onto [precision_min, precision_max].
          With ``precision_update="time_ramp"`` the errors are dropped:
          P ← P + h κ_σ/(2P), the ramp P(t) ≈ √(P₀² + κ_σ t) (a control for
          learning; without the log-det terms it holds P still).
        * ``tau``: τ⁻¹ ← τ⁻¹ + h κ_τ (P_μ ε_μ (μ_d − μ) − P_μ' ε_μ' μ'), then
          projected onto [tau_inv_min, ∞).

        With nothing enabled the outputs hold the configured constants, so the
        wiring never changes. An infinite τ⁻¹ (the PID limit) is passed
        through unchanged and never learned. Numeric parameters:
        ``kappa_sigma``, ``kappa_tau`` (1/s), ``precision_min``,
        ``precision_max``, ``tau_inv_min``.

        Args:
            num_joints: n.
            time_step: update period h (s).
            sigma_o_inv, sigma_o_prime_inv, tau_inv: initial values (scalar
                or n).
            learn: any of ``"tau"``, ``"sensory_precision"``.
            kappa_sigma, kappa_tau, precision_min, precision_max, tau_inv_min:
                default parameter values (scalar or n).
            log_det: the F being descended has the −ln|P| terms.
            precision_update: ``free_energy`` (eq. (11)) or ``time_ramp``
                (eq. (11) with ε² = 0).
        """

        def _construct(
            self,
            num_joints=1,
            time_step=1e-3,
            sigma_o_inv=1.0,
            sigma_o_prime_inv=1.0,
            tau_inv=1.0,
            learn=(),
            kappa_sigma=0.0,
            kappa_tau=0.0,
            precision_min=0.01,
            precision_max=np.inf,
            tau_inv_min=0.5,
            log_det=True,
            precision_update="free_energy",
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            n = int(num_joints)
            unknown = set(learn) - set(LEARNABLE)
            if unknown:
                raise ValueError(f"learn: unknown entries {sorted(unknown)}; allowed: {list(LEARNABLE)}")
            self._args = dict(
                num_joints=n,
                time_step=float(time_step),
                sigma_o_inv=per_joint(sigma_o_inv, n),
                sigma_o_prime_inv=per_joint(sigma_o_prime_inv, n),
                tau_inv=per_joint(tau_inv, n),
                learn=tuple(learn),
                kappa_sigma=per_joint(kappa_sigma, n),
                kappa_tau=per_joint(kappa_tau, n),
                precision_min=per_joint(precision_min, n),
                precision_max=per_joint(precision_max, n),
                tau_inv_min=per_joint(tau_inv_min, n),
                log_det=bool(log_det),
                precision_update=str(precision_update),
            )
            a = self._args
            if a["precision_update"] not in PRECISION_UPDATES:
                raise ValueError(f"precision_update: '{precision_update}' is unknown; allowed: {list(PRECISION_UPDATES)}")
            self._n = n
            self._learn_tau = "tau" in a["learn"]
            self._learn_precision = "sensory_precision" in a["learn"]
            self._ramp = a["precision_update"] == "time_ramp"
            self._pid = np.isinf(a["tau_inv"])

            self._observation = self.DeclareVectorInputPort("observation", 2 * n)
            self._belief = self.DeclareVectorInputPort("belief", 3 * n)
            self._target = self.DeclareVectorInputPort("target", n)
            self._prior_precision = self.DeclareVectorInputPort("prior_precision", 2 * n)

            self._precision = self.DeclareDiscreteState(
                BasicVector_[T](np.concatenate([a["sigma_o_inv"], a["sigma_o_prime_inv"]]))
            )
            self._tau = self.DeclareDiscreteState(BasicVector_[T](a["tau_inv"]))
            names = ("kappa_sigma", "kappa_tau", "precision_min", "precision_max", "tau_inv_min")
            self._declare_parameters(T, n, {k: a[k] for k in names})
            self._any_pid = bool(np.any(self._pid))
            self._h = a["time_step"]

            self.DeclareStateOutputPort("sensory_precision", self._precision)
            self.DeclareStateOutputPort("tau_inverse", self._tau)
            if self._learn_tau or self._learn_precision:
                self.DeclarePeriodicDiscreteUpdateEvent(a["time_step"], 0.0, self._update)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, **other._args, converter=converter)

        def _update(self, context, discrete_state):
            n, h = self._n, self._h
            obs = self._observation.Eval(context)
            belief = fe.Belief.from_vector(self._belief.Eval(context), n)
            mu_d = self._target.Eval(context)
            p_prior = self._prior_precision.Eval(context)
            kappa_sigma, kappa_tau, precision_min, precision_max, tau_inv_min = self._parameters(context)
            p_sense = context.get_discrete_state(self._precision).CopyToVector()
            tau_inv = context.get_discrete_state(self._tau).CopyToVector()
            precisions = fe.Precisions(p_sense[:n], p_sense[n:], p_prior[:n], p_prior[n:])
            finite_tau = np.where(self._pid, 0.0 * mu_d, tau_inv) if self._any_pid else tau_inv
            errors = fe.prediction_errors(obs[:n], obs[n:], belief, mu_d, finite_tau)

            if self._learn_precision:
                if self._ramp:
                    rate = fe.sensory_precision_ramp_rate(precisions, kappa_sigma) if self._log_det else (
                        0.0 * kappa_sigma, 0.0 * kappa_sigma)
                else:
                    rate = fe.sensory_precision_rate(errors, precisions, kappa_sigma, log_det=self._log_det)
                lo, hi = np.concatenate((precision_min, precision_min)), np.concatenate((precision_max, precision_max))
                new_p = clip(p_sense + h * np.concatenate(rate), lo, hi)
                discrete_state.get_mutable_vector(self._precision).SetFromVector(new_p)
            if self._learn_tau:
                d_tau = fe.tau_inv_rate(errors, precisions, belief, mu_d, kappa_tau)
                new_tau = at_least(finite_tau + h * d_tau, tau_inv_min)
                if self._any_pid:
                    new_tau = np.where(self._pid, tau_inv, new_tau)
                discrete_state.get_mutable_vector(self._tau).SetFromVector(new_tau)

        @property
        def _log_det(self):
            return self._args["log_det"]

    return Impl


HyperparameterLearner = HyperparameterLearner_[None]
