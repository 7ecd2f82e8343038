"""The three Drake blocks, one step at a time, against closed forms.

Each block gets FixValue'd inputs (n = 2 joints, different numbers per joint)
and its one-step discrete update is compared with the forward-Euler update of
docs/equations.md §3 written out here, joint by joint, in plain Python floats:

    μ ← μ + h(μ' − κ_μ ∂F/∂μ)   μ' ← μ' + h(μ'' − κ_μ ∂F/∂μ')   μ'' ← μ'' − hκ_μ ∂F/∂μ''
    a ← clip(a − hκ_a(P_o ε_o + P_o' ε_o'), ±limit)
    P ← proj[P_min, P_max](P − hκ_σ ½(ε² − 1/P))      τ⁻¹ ← max(τ⁻¹ − hκ_τ ∂F/∂τ⁻¹, τ⁻¹_min)

Also: the PID mode of the estimator, scalar conversion of each block and of
the msd diagram, and a learner with nothing to learn.
"""

import math

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.symbolic import Expression, Variable
from pydrake.systems.analysis import Simulator, Simulator_

from drake_aic.config import load_scenario
from drake_aic.aic.controller import ActiveInferenceController
from drake_aic.runs.diagram import build_diagram
from drake_aic.aic.estimator import FreeEnergyEstimator
from drake_aic.aic.learner import HyperparameterLearner
from drake_aic.runs.simulate import simulate

N = 2
H = 2e-3  # a non-default period, so a block that ignored time_step would fail

# One set of inputs, different on each joint.
O = [0.31, -1.20]
O_PRIME = [-0.45, 0.80]
MU = [0.10, -0.70]
MU_PRIME = [-0.25, 1.10]
MU_PP = [0.60, -0.35]
MU_D = [1.00, -0.40]
TAU_INV = [1.3, 0.4]
P_O = [1.4, 0.7]
P_O_PRIME = [0.6, 2.2]
P_MU = [0.1, 0.9]
P_MU_PRIME = [0.5, 1.7]
KAPPA_MU = [20.0, 7.5]


def errors_closed_form(j, o=O, o_prime=O_PRIME, mu=MU, mu_prime=MU_PRIME, mu_pp=MU_PP, mu_d=MU_D, tau_inv=TAU_INV):
    """(ε_o, ε_o', ε_μ, ε_μ') of joint j."""
    b = tau_inv[j]
    return (
        o[j] - mu[j],
        o_prime[j] - mu_prime[j],
        mu_prime[j] - b * (mu_d[j] - mu[j]),
        mu_pp[j] + b * mu_prime[j],
    )


def estimator_step_closed_form(j, kappa_mu=KAPPA_MU, p_o=P_O, p_op=P_O_PRIME, p_mu=P_MU, p_mup=P_MU_PRIME, h=H):
    """(μ, μ', μ'') of joint j after one forward-Euler step of the belief flow."""
    e_o, e_op, e_mu, e_mup = errors_closed_form(j)
    b, k = TAU_INV[j], kappa_mu[j]
    d_mu = b * p_mu[j] * e_mu - p_o[j] * e_o
    d_mu_p = p_mu[j] * e_mu + b * p_mup[j] * e_mup - p_op[j] * e_op
    d_mu_pp = p_mup[j] * e_mup
    return (
        MU[j] + h * (MU_PRIME[j] - k * d_mu),
        MU_PRIME[j] + h * (MU_PP[j] - k * d_mu_p),
        MU_PP[j] + h * (-k * d_mu_pp),
    )


def stack_per_joint(rows):
    """[(x0, y0, z0), (x1, y1, z1)] -> [x0, x1, y0, y1, z0, z1] (the ports' layout)."""
    return np.array([rows[j][i] for i in range(len(rows[0])) for j in range(N)])


def belief_vector():
    return np.array(MU + MU_PRIME + MU_PP)


# ----------------------------------------------------------------------
# Estimator
def make_estimator(**kw):
    args = dict(
        num_joints=N,
        time_step=H,
        initial_belief=belief_vector(),
        kappa_mu=KAPPA_MU,
        sigma_mu_inv=P_MU,
        sigma_mu_prime_inv=P_MU_PRIME,
    )
    args.update(kw)
    return FreeEnergyEstimator(**args)


def fix_estimator_inputs(block, ctx, tau_inv=TAU_INV, value=lambda x: np.asarray(x, float)):
    block.GetInputPort("observation").FixValue(ctx, value(O + O_PRIME))
    block.GetInputPort("target").FixValue(ctx, value(MU_D))
    block.GetInputPort("sensory_precision").FixValue(ctx, value(P_O + P_O_PRIME))
    block.GetInputPort("tau_inverse").FixValue(ctx, value(tau_inv))


def test_estimator_ports():
    est = make_estimator()
    sizes = {est.get_input_port(i).get_name(): est.get_input_port(i).size() for i in range(est.num_input_ports())}
    assert sizes == {"observation": 4, "target": 2, "sensory_precision": 4, "tau_inverse": 2}
    sizes = {est.get_output_port(i).get_name(): est.get_output_port(i).size() for i in range(est.num_output_ports())}
    assert sizes == {"belief": 6, "prediction_errors": 8, "free_energy": 1, "prior_precision": 4}
    assert est.parameter_names() == ["kappa_mu", "sigma_mu_inv", "sigma_mu_prime_inv"]


def test_estimator_one_step_matches_closed_form():
    est = make_estimator()
    ctx = est.CreateDefaultContext()
    fix_estimator_inputs(est, ctx)
    new = est.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector()
    expected = stack_per_joint([estimator_step_closed_form(j) for j in range(N)])
    np.testing.assert_allclose(new, expected, rtol=1e-13, atol=1e-15)
    # The update really moves the belief (this is not a no-op comparison).
    assert np.max(np.abs(new - belief_vector())) > 1e-3


def test_estimator_outputs_match_closed_form():
    est = make_estimator()
    ctx = est.CreateDefaultContext()
    fix_estimator_inputs(est, ctx)
    np.testing.assert_array_equal(est.GetOutputPort("belief").Eval(ctx), belief_vector())
    expected_errors = stack_per_joint([errors_closed_form(j) for j in range(N)])
    np.testing.assert_allclose(est.GetOutputPort("prediction_errors").Eval(ctx), expected_errors, rtol=1e-14, atol=1e-15)
    F = 0.0
    for j in range(N):
        for e, p in zip(errors_closed_form(j), (P_O[j], P_O_PRIME[j], P_MU[j], P_MU_PRIME[j])):
            F += 0.5 * (p * e * e - math.log(p))
    assert est.GetOutputPort("free_energy").Eval(ctx)[0] == pytest.approx(F, rel=1e-13)
    np.testing.assert_array_equal(est.GetOutputPort("prior_precision").Eval(ctx), P_MU + P_MU_PRIME)


def test_estimator_without_log_det():
    est = make_estimator(log_det=False)
    ctx = est.CreateDefaultContext()
    fix_estimator_inputs(est, ctx)
    F = sum(
        0.5 * p * e * e
        for j in range(N)
        for e, p in zip(errors_closed_form(j), (P_O[j], P_O_PRIME[j], P_MU[j], P_MU_PRIME[j]))
    )
    assert est.GetOutputPort("free_energy").Eval(ctx)[0] == pytest.approx(F, rel=1e-13)


def test_estimator_parameters_live_in_the_context():
    """set_parameter changes the next step exactly as the closed form with those numbers."""
    est = make_estimator(kappa_mu=1.0, sigma_mu_inv=1.0, sigma_mu_prime_inv=1.0)
    ctx = est.CreateDefaultContext()
    fix_estimator_inputs(est, ctx)
    est.set_parameter(ctx, "kappa_mu", KAPPA_MU)
    est.set_parameter(ctx, "sigma_mu_inv", P_MU)
    est.set_parameter(ctx, "sigma_mu_prime_inv", P_MU_PRIME)
    np.testing.assert_array_equal(est.get_parameter(ctx, "kappa_mu"), KAPPA_MU)
    new = est.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector()
    expected = stack_per_joint([estimator_step_closed_form(j) for j in range(N)])
    np.testing.assert_allclose(new, expected, rtol=1e-13, atol=1e-15)
    # A scalar broadcasts to every joint.
    est.set_parameter(ctx, "kappa_mu", 3.0)
    np.testing.assert_array_equal(est.get_parameter(ctx, "kappa_mu"), [3.0, 3.0])
    with pytest.raises(ValueError, match="kappa_a"):
        est.set_parameter(ctx, "kappa_a", 1.0)


def test_estimator_tau_zero_is_a_filter():
    """β = 0: the step does not depend on the target."""
    est = make_estimator()
    steps = []
    for mu_d in ([5.0, -3.0], [-2.0, 7.0]):
        ctx = est.CreateDefaultContext()
        fix_estimator_inputs(est, ctx, tau_inv=[0.0, 0.0])
        est.GetInputPort("target").FixValue(ctx, mu_d)
        steps.append(est.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector())
    np.testing.assert_array_equal(steps[0], steps[1])


# ----------------------------------------------------------------------
# Estimator, PID mode (joint 0 in the τ⁻¹ → ∞ limit)
def test_estimator_pid_mode():
    est = make_estimator(pid_joints=[True, False])
    ctx = est.CreateDefaultContext()
    # Joint 0's τ⁻¹ input is infinite (as the diagram wires it); it must be ignored.
    fix_estimator_inputs(est, ctx, tau_inv=[math.inf, TAU_INV[1]])
    belief = est.GetOutputPort("belief").Eval(ctx)
    # Joint 0: exactly (μ_d, 0, 0), whatever its state holds; joint 1: its state.
    assert (belief[0], belief[2], belief[4]) == (MU_D[0], 0.0, 0.0)
    assert (belief[1], belief[3], belief[5]) == (MU[1], MU_PRIME[1], MU_PP[1])

    errors = est.GetOutputPort("prediction_errors").Eval(ctx)
    # Joint 0: ε_o = o − μ_d, ε_o' = o', prior errors exactly 0.
    assert errors[0] == pytest.approx(O[0] - MU_D[0], rel=1e-15)
    assert errors[2] == O_PRIME[0]
    assert errors[4] == 0.0 and errors[6] == 0.0
    # Joint 1: as normal.
    np.testing.assert_allclose(errors[[1, 3, 5, 7]], errors_closed_form(1), rtol=1e-14)
    assert np.isfinite(est.GetOutputPort("free_energy").Eval(ctx)[0])

    new = est.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector()
    assert (new[0], new[2], new[4]) == (MU_D[0], 0.0, 0.0)
    np.testing.assert_allclose(new[[1, 3, 5]], estimator_step_closed_form(1), rtol=1e-13, atol=1e-15)


def test_controller_equivalent_pid_gains():
    kappa_a = [500.0, 120.0]
    ctl = ActiveInferenceController(num_joints=N, time_step=H, kappa_a=kappa_a)
    ctx = ctl.CreateDefaultContext()
    ctl.GetInputPort("sensory_precision").FixValue(ctx, P_O + P_O_PRIME)
    gains = ctl.GetOutputPort("equivalent_pid_gains").Eval(ctx)
    # [κ_a Σ_o'⁻¹; κ_a Σ_o⁻¹] = [kp; ki]
    np.testing.assert_allclose(
        gains, [500 * 0.6, 120 * 2.2, 500 * 1.4, 120 * 0.7], rtol=1e-15
    )


# ----------------------------------------------------------------------
# Controller
KAPPA_A = [500.0, 120.0]
A0 = [10.0, -4.0]


def controller_request(j, a0=A0, kappa_a=KAPPA_A, h=H):
    """a − hκ_a(P_o ε_o + P_o' ε_o'), before clipping."""
    e_o, e_op = O[j] - MU[j], O_PRIME[j] - MU_PRIME[j]
    return a0[j] - h * kappa_a[j] * (P_O[j] * e_o + P_O_PRIME[j] * e_op)


def make_controller(action_limit=math.inf, a0=A0):
    return ActiveInferenceController(
        num_joints=N, time_step=H, initial_action=a0, kappa_a=KAPPA_A, action_limit=action_limit
    )


def fix_controller_inputs(block, ctx, value=lambda x: np.asarray(x, float)):
    block.GetInputPort("observation").FixValue(ctx, value(O + O_PRIME))
    block.GetInputPort("belief").FixValue(ctx, value(MU + MU_PRIME + MU_PP))
    block.GetInputPort("sensory_precision").FixValue(ctx, value(P_O + P_O_PRIME))


def test_controller_one_step_matches_closed_form():
    ctl = make_controller()
    ctx = ctl.CreateDefaultContext()
    fix_controller_inputs(ctl, ctx)
    expected = [controller_request(j) for j in range(N)]
    # The state holds a before the step; the command sent at this step is the updated a.
    np.testing.assert_array_equal(ctx.get_discrete_state(0).CopyToVector(), A0)
    np.testing.assert_allclose(ctl.GetOutputPort("actuation").Eval(ctx), expected, rtol=1e-14)
    update = ctl.EvalUniquePeriodicDiscreteUpdate(ctx)
    np.testing.assert_allclose(update.get_vector(0).CopyToVector(), expected, rtol=1e-14)
    assert abs(expected[0] - A0[0]) > 0.1  # the step is not a no-op
    np.testing.assert_array_equal(update.get_vector(1).CopyToVector(), [0.0, 0.0])


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_controller_clips_and_counts(sign):
    # Joint 0 starts just inside the limit and its request leaves it; joint 1 stays inside.
    limit0 = 5.0
    step0 = controller_request(0, a0=[0.0, 0.0])  # a⁺ = a + step0 before clipping
    a0 = [sign * (limit0 + 0.3) - step0, 0.0]  # so joint 0 asks for ±(limit + 0.3)
    ctl = make_controller(action_limit=[limit0, 1e3], a0=a0)
    ctx = ctl.CreateDefaultContext()
    fix_controller_inputs(ctl, ctx)
    ctx.get_mutable_discrete_state(1).SetFromVector([3.0, 5.0])  # earlier clip counts
    update = ctl.EvalUniquePeriodicDiscreteUpdate(ctx)
    a_new = update.get_vector(0).CopyToVector()
    assert abs(a0[0] + step0) > limit0  # the request really is beyond the limit
    assert a_new[0] == sign * limit0
    assert a_new[1] == pytest.approx(controller_request(1, a0=a0), rel=1e-14)
    np.testing.assert_array_equal(update.get_vector(1).CopyToVector(), [4.0, 5.0])
    assert ctl.GetOutputPort("clipped_steps").Eval(ctx).tolist() == [3.0, 5.0]


@pytest.mark.parametrize(
    "port, index",
    [("observation", 1), ("belief", 4), ("sensory_precision", 2)],
)
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_controller_refuses_non_finite_inputs(port, index, bad):
    ctl = make_controller()
    ctx = ctl.CreateDefaultContext()
    fix_controller_inputs(ctl, ctx)
    values = {"observation": O + O_PRIME, "belief": MU + MU_PRIME + MU_PP, "sensory_precision": P_O + P_O_PRIME}
    corrupted = np.array(values[port], float)
    corrupted[index] = bad
    ctl.GetInputPort(port).FixValue(ctx, corrupted)
    with pytest.raises(RuntimeError, match=port) as info:
        ctl.EvalUniquePeriodicDiscreteUpdate(ctx)
    others = set(values) - {port}
    assert not any(f"'{o}'" in str(info.value) for o in others)


# ----------------------------------------------------------------------
# Learner
SIGMA_O_INV0 = [1.4, 0.3]
SIGMA_OP_INV0 = [0.6, 2.0]
TAU0 = [1.0, 2.5]
KAPPA_SIGMA = [2.0, 5.0]
KAPPA_TAU = [3.0, 0.5]
P_MIN = [0.01, 0.02]
P_MAX = [100.0, 50.0]
TAU_MIN = [0.5, 0.2]


def make_learner(learn, **kw):
    args = dict(
        num_joints=N,
        time_step=H,
        sigma_o_inv=SIGMA_O_INV0,
        sigma_o_prime_inv=SIGMA_OP_INV0,
        tau_inv=TAU0,
        learn=learn,
        kappa_sigma=KAPPA_SIGMA,
        kappa_tau=KAPPA_TAU,
        precision_min=P_MIN,
        precision_max=P_MAX,
        tau_inv_min=TAU_MIN,
    )
    args.update(kw)
    return HyperparameterLearner(**args)


def fix_learner_inputs(block, ctx, value=lambda x: np.asarray(x, float)):
    block.GetInputPort("observation").FixValue(ctx, value(O + O_PRIME))
    block.GetInputPort("belief").FixValue(ctx, value(MU + MU_PRIME + MU_PP))
    block.GetInputPort("target").FixValue(ctx, value(MU_D))
    block.GetInputPort("prior_precision").FixValue(ctx, value(P_MU + P_MU_PRIME))


def learner_precision_unprojected(
    j, p_o=SIGMA_O_INV0, p_op=SIGMA_OP_INV0, kappa=KAPPA_SIGMA, log_det=True, h=H, o=O, o_prime=O_PRIME
):
    """(P_o, P_o') of joint j after P ← P − hκ_σ ½(ε² − 1/P) (½ε² without log-det), unprojected."""
    e_o, e_op = o[j] - MU[j], o_prime[j] - MU_PRIME[j]
    ld = 1.0 if log_det else 0.0
    return (
        p_o[j] - h * kappa[j] * 0.5 * (e_o * e_o - ld / p_o[j]),
        p_op[j] - h * kappa[j] * 0.5 * (e_op * e_op - ld / p_op[j]),
    )


def learner_tau_unprojected(j, tau=TAU0, kappa=KAPPA_TAU, h=H):
    b = tau[j]
    e_mu = MU_PRIME[j] - b * (MU_D[j] - MU[j])
    e_mup = MU_PP[j] + b * MU_PRIME[j]
    grad = -P_MU[j] * e_mu * (MU_D[j] - MU[j]) + P_MU_PRIME[j] * e_mup * MU_PRIME[j]
    return b - h * kappa[j] * grad


def clamp(x, lo, hi):
    return min(max(x, lo), hi)


@pytest.mark.parametrize(
    "learn", [("tau", "sensory_precision"), ("sensory_precision",), ("tau",)], ids=["both", "precision", "tau"]
)
@pytest.mark.parametrize("log_det", [True, False])
def test_learner_one_step_matches_closed_form(learn, log_det):
    lrn = make_learner(learn, log_det=log_det)
    ctx = lrn.CreateDefaultContext()
    fix_learner_inputs(lrn, ctx)
    update = lrn.EvalUniquePeriodicDiscreteUpdate(ctx)
    p_new, tau_new = update.get_vector(0).CopyToVector(), update.get_vector(1).CopyToVector()

    if "sensory_precision" in learn:
        rows = [learner_precision_unprojected(j, log_det=log_det) for j in range(N)]
        expected_p = [clamp(rows[j][0], P_MIN[j], P_MAX[j]) for j in range(N)]
        expected_p += [clamp(rows[j][1], P_MIN[j], P_MAX[j]) for j in range(N)]
        assert max(abs(a - b) for a, b in zip(expected_p, SIGMA_O_INV0 + SIGMA_OP_INV0)) > 1e-4
        np.testing.assert_allclose(p_new, expected_p, rtol=1e-14)
    else:
        np.testing.assert_array_equal(p_new, SIGMA_O_INV0 + SIGMA_OP_INV0)
    if "tau" in learn:
        expected_tau = [max(learner_tau_unprojected(j), TAU_MIN[j]) for j in range(N)]
        assert max(abs(a - b) for a, b in zip(expected_tau, TAU0)) > 1e-4
        np.testing.assert_allclose(tau_new, expected_tau, rtol=1e-14)
    else:
        np.testing.assert_array_equal(tau_new, TAU0)
    # The outputs are the state.
    np.testing.assert_array_equal(lrn.GetOutputPort("sensory_precision").Eval(ctx), SIGMA_O_INV0 + SIGMA_OP_INV0)
    np.testing.assert_array_equal(lrn.GetOutputPort("tau_inverse").Eval(ctx), TAU0)


def _authors_step(j, kappa_tau_inv, k_omega, dt=H):
    """One step of the learner as the authors' script writes it (MoBaioumy/active_inference_panda_paper,
    examples/mass_spring_damper/main.py at 47503156c4b2924050ab7d27b8c524480a868ca0, its names): τ⁻¹ and
    Σ_o⁻¹, Σ_o'⁻¹ of joint j, before the script's bounds (the values here stay inside them)."""
    x_target, mu, mu_p, mu_pp = MU_D[j], MU[j], MU_PRIME[j], MU_PP[j]
    tau_inv, sigma_mu0_inv, sigma_mu1_inv = TAU0[j], P_MU[j], P_MU_PRIME[j]
    sigma_obs0_inv, sigma_obs1_inv = SIGMA_O_INV0[j], SIGMA_OP_INV0[j]
    eps_obs, eps_obs_p = O[j] - mu, O_PRIME[j] - mu_p
    df_dtau_inv = (-2 * sigma_mu0_inv * (x_target - mu) * (mu_p - tau_inv * (x_target - mu))
                   + 2 * sigma_mu1_inv * (mu_pp + tau_inv * mu_p) * mu_p)
    return (
        tau_inv - kappa_tau_inv * df_dtau_inv * dt,
        sigma_obs0_inv - dt * k_omega * (-1 / sigma_obs0_inv + eps_obs**2),
        sigma_obs1_inv - dt * k_omega * (-1 / sigma_obs1_inv + eps_obs_p**2),
    )


def test_learner_at_the_converted_rate_takes_the_authors_step():
    """κ (ours) = AUTHORS_RATE_FACTOR · κ (script) gives the script's step; κ (ours) = κ (script) does not."""
    from drake_aic.aic.free_energy import AUTHORS_RATE_FACTOR, rate_from_authors

    assert AUTHORS_RATE_FACTOR == 2.0
    kappa_tau_script, kappa_sigma_script = [1.5, 0.25], [1.0, 2.5]
    script = np.array([_authors_step(j, kappa_tau_script[j], kappa_sigma_script[j]) for j in range(N)])

    def step(kappa_tau, kappa_sigma):
        lrn = make_learner(("tau", "sensory_precision"), kappa_tau=kappa_tau, kappa_sigma=kappa_sigma,
                           tau_inv_min=[0.0, 0.0], precision_min=[1e-9, 1e-9], precision_max=[1e9, 1e9])
        ctx = lrn.CreateDefaultContext()
        fix_learner_inputs(lrn, ctx)
        update = lrn.EvalUniquePeriodicDiscreteUpdate(ctx)
        p, tau = update.get_vector(0).CopyToVector(), update.get_vector(1).CopyToVector()
        return np.column_stack([tau, p[:N], p[N:]])

    converted = step([rate_from_authors(k) for k in kappa_tau_script], [rate_from_authors(k) for k in kappa_sigma_script])
    np.testing.assert_allclose(converted, script, rtol=0, atol=1e-14)
    unconverted = step(kappa_tau_script, kappa_sigma_script)
    start = np.column_stack([TAU0, SIGMA_O_INV0, SIGMA_OP_INV0])
    # Same rate number: half of the script's step, for every entry.
    np.testing.assert_allclose(unconverted - start, 0.5 * (script - start), rtol=1e-12)
    assert np.min(np.abs(script - start)) > 1e-4


def test_learner_projection():
    """Requests beyond [precision_min, precision_max] and below tau_inv_min are projected."""
    # Larger sensory errors than the shared inputs: ε_o = (1.9, 3.2), ε_o' = (0.05, 0.1).
    o, o_prime = [2.0, 2.5], [-0.20, 1.20]
    # Joint 0: P_o falls below min (ε_o² > 1/P_o), P_o' starts just under max and grows past it.
    # Joint 1: P_o falls below min, P_o' grows but stays inside. τ⁻¹: joint 0 pushed below min.
    p_o0, p_op0 = [1.4, 0.3], [1.99, 2.0]
    kappa_sigma = [1000.0, 2000.0]
    p_min, p_max = [0.5, 0.25], [2.0, 50.0]
    tau0, kappa_tau, tau_min = [0.55, 2.5], [1.0e4, 0.5], [0.5, 0.2]
    lrn = make_learner(
        ("tau", "sensory_precision"),
        sigma_o_inv=p_o0,
        sigma_o_prime_inv=p_op0,
        kappa_sigma=kappa_sigma,
        precision_min=p_min,
        precision_max=p_max,
        tau_inv=tau0,
        kappa_tau=kappa_tau,
        tau_inv_min=tau_min,
    )
    ctx = lrn.CreateDefaultContext()
    fix_learner_inputs(lrn, ctx)
    lrn.GetInputPort("observation").FixValue(ctx, o + o_prime)
    update = lrn.EvalUniquePeriodicDiscreteUpdate(ctx)
    p_new, tau_new = update.get_vector(0).CopyToVector(), update.get_vector(1).CopyToVector()

    raw = [
        learner_precision_unprojected(j, p_o=p_o0, p_op=p_op0, kappa=kappa_sigma, o=o, o_prime=o_prime)
        for j in range(N)
    ]
    raw_tau = [learner_tau_unprojected(j, tau=tau0, kappa=kappa_tau) for j in range(N)]
    # The chosen numbers really leave the box where intended.
    assert raw[0][0] < p_min[0] and raw[0][1] > p_max[0] and raw[1][0] < p_min[1]
    assert p_min[1] < raw[1][1] < p_max[1] and raw[1][1] != p_op0[1]
    assert raw_tau[0] < tau_min[0] and raw_tau[1] > tau_min[1]

    # Layout [P_o(0), P_o(1), P_o'(0), P_o'(1)].
    np.testing.assert_allclose(p_new, [p_min[0], p_min[1], p_max[0], raw[1][1]], rtol=1e-14)
    np.testing.assert_allclose(tau_new, [tau_min[0], raw_tau[1]], rtol=1e-14)


def test_learner_passes_infinite_tau_through():
    lrn = make_learner(("tau", "sensory_precision"), tau_inv=[math.inf, TAU0[1]])
    ctx = lrn.CreateDefaultContext()
    fix_learner_inputs(lrn, ctx)
    tau_new = lrn.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(1).CopyToVector()
    assert tau_new[0] == math.inf
    assert tau_new[1] == pytest.approx(max(learner_tau_unprojected(1), TAU_MIN[1]), rel=1e-14)


def test_learner_rejects_unknown_learn_entry():
    with pytest.raises(ValueError, match="learn"):
        make_learner(("tau", "kappa_mu"))


# ----------------------------------------------------------------------
# Scalar conversion, block by block
def as_autodiff(x):
    return np.array([AutoDiffXd(float(v)) for v in x], dtype=object)


def as_expression(x):
    return np.array([Expression(float(v)) for v in x], dtype=object)


BLOCKS = {
    "estimator": (lambda: make_estimator(), fix_estimator_inputs),
    "estimator_pid": (lambda: make_estimator(pid_joints=[True, False]), None),
    "controller": (lambda: make_controller(action_limit=[A0[0] + 0.5, 1e3]), fix_controller_inputs),
    "learner": (lambda: make_learner(("tau", "sensory_precision")), fix_learner_inputs),
}


def fix_inputs(name, block, ctx, value):
    if name == "estimator_pid":
        fix_estimator_inputs(block, ctx, tau_inv=[math.inf, TAU_INV[1]], value=value)
    else:
        BLOCKS[name][1](block, ctx, value=value)


def float_update(name):
    block = BLOCKS[name][0]()
    ctx = block.CreateDefaultContext()
    fix_inputs(name, block, ctx, lambda x: np.asarray(x, float))
    update = block.EvalUniquePeriodicDiscreteUpdate(ctx)
    return [update.get_vector(i).CopyToVector() for i in range(update.num_groups())]


def symbolic_update_inputs(x):
    """Expression inputs holding free variables, and the environment that gives them values."""
    variables = [Variable(f"u{k}") for k in range(len(x))]
    return np.array([Expression(v) for v in variables], dtype=object), dict(zip(variables, map(float, x)))


def converted_update(name, convert, value):
    """(each state group's update of block ``name`` converted by ``convert``, its inputs
    made by ``value``; the float block's update of the same inputs)."""
    block = convert(BLOCKS[name][0]())
    ctx = block.CreateDefaultContext()
    fix_inputs(name, block, ctx, value)
    update = block.EvalUniquePeriodicDiscreteUpdate(ctx)
    expected = float_update(name)
    assert update.num_groups() == len(expected)
    return [update.get_vector(i).CopyToVector() for i in range(len(expected))], expected


@pytest.mark.parametrize("name", list(BLOCKS))
def test_block_autodiff_update_equals_float(name):
    groups, expected = converted_update(name, lambda block: block.ToAutoDiffXd(), as_autodiff)
    for got, want in zip(groups, expected):
        assert all(isinstance(g, AutoDiffXd) for g in got)
        np.testing.assert_allclose(ExtractValue(got).ravel(), want, rtol=1e-14, atol=1e-15)


def test_controller_autodiff_gradient_wrt_observation():
    """da⁺/do = −hκ_a P_o, da⁺/do' = −hκ_a P_o' (unclipped), via AutoDiff inputs."""
    block = make_controller().ToAutoDiffXd()
    ctx = block.CreateDefaultContext()
    fix_controller_inputs(block, ctx, value=as_autodiff)
    block.GetInputPort("observation").FixValue(ctx, InitializeAutoDiff(np.array(O + O_PRIME)).ravel())
    a_new = block.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector()
    grad = ExtractGradient(a_new)
    expected = np.zeros((N, 2 * N))
    for j in range(N):
        expected[j, j] = -H * KAPPA_A[j] * P_O[j]
        expected[j, N + j] = -H * KAPPA_A[j] * P_O_PRIME[j]
    np.testing.assert_allclose(grad, expected, rtol=1e-14)


# numpy reports a spurious FPU "invalid" flag after object-dtype loops on pydrake
# Expressions (see test_free_energy.py); ignore only that warning here.
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("name", list(BLOCKS))
def test_block_symbolic_update_equals_float(name):
    envs = {}

    def symbolic(x):
        expr, env = symbolic_update_inputs(x)
        envs.update(env)
        return expr

    groups, expected = converted_update(name, lambda block: block.ToSymbolic(), symbolic)
    for got, want in zip(groups, expected):
        assert all(isinstance(g, Expression) for g in got)
        values = np.array([g.Evaluate(envs) for g in got])
        np.testing.assert_allclose(values, want, rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------
# Scalar conversion of the whole msd diagram
def all_discrete_state(context):
    return np.concatenate(
        [context.get_discrete_state(i).CopyToVector() for i in range(context.num_discrete_state_groups())]
    )


def test_msd_diagram_converts_to_autodiff_and_steps_like_float():
    aic = build_diagram(load_scenario("msd", ["run.duration=0.02", "aic.blocks=reference"]))
    ad = aic.diagram.ToAutoDiffXd()
    ctx = aic.create_context()
    ad_ctx = ad.CreateDefaultContext()
    ad_ctx.SetTimeStateAndParametersFrom(ctx)

    sim = Simulator(aic.diagram, ctx)
    sim.Initialize()
    sim.AdvanceTo(0.01)
    ad_sim = Simulator_[AutoDiffXd](ad, ad_ctx)
    ad_sim.Initialize()
    ad_sim.AdvanceTo(0.01)
    got = ExtractValue(all_discrete_state(ad_ctx)).ravel()
    np.testing.assert_allclose(got, all_discrete_state(ctx), rtol=1e-12, atol=1e-14)


def test_msd_diagram_symbolic_conversion():
    """Expression: only as far as Drake allows.

    The shipped msd scenario has sensor noise, and Drake's RandomSource has no
    Expression form, so its diagram cannot convert at all. Without noise the
    diagram converts (every block of ours supports Expression), but it cannot
    be stepped symbolically: the discrete MultibodyPlant's SAP solver throws
    "Discrete updates with the SAP solver are not supported for T =
    symbolic::Expression". So the diagram-level symbolic check is conversion
    only; the blocks' symbolic updates are checked one by one above.
    """
    with pytest.raises(RuntimeError, match="RandomSource"):
        build_diagram(load_scenario("msd", ["aic.blocks=reference"])).diagram.ToSymbolic()
    symbolic = build_diagram(load_scenario("msd", ["sensor.noise_std=0", "aic.blocks=reference"])).diagram.ToSymbolic()
    assert symbolic.GetSubsystemByName("aic").GetSubsystemByName("estimator") is not None


# ----------------------------------------------------------------------
# A learner with nothing to learn
def test_learner_without_learning_has_no_update():
    lrn = make_learner(())
    assert lrn.GetUniquePeriodicDiscreteUpdateAttribute() is None
    assert make_learner(("tau",)).GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == H


def test_learner_without_learning_holds_constants_in_msd():
    sigma_o, sigma_op, tau = 2.5, 0.35, 0.8  # non-default constants
    run = simulate(
        load_scenario(
            "msd",
            [
                "run.duration=1.0",
                "learning.learn=[]",
                f"aic.sigma_o_inv={sigma_o}",
                f"aic.sigma_o_prime_inv={sigma_op}",
                f"aic.tau_inv={tau}",
                "learning.kappa_sigma=50",  # rates set, but nothing enabled: must not matter
                "learning.kappa_tau=5",
            ],
        )
    )
    d = run.data
    assert d["t"].size == 1001
    assert np.all(d["sensory_precision"][0] == sigma_o)
    assert np.all(d["sensory_precision"][1] == sigma_op)
    assert np.all(d["tau_inverse"][0] == tau)
    # The loop did run: the belief moved.
    assert np.ptp(d["belief"][0]) > 0.1
