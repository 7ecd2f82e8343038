"""The time-ramp control (``learning.precision_update: time_ramp``): eq. (11) with the errors
dropped, Ṗ = κ_σ/(2P), so P(t) = √(P₀² + κ_σ t). It equals learning where P ε² is
negligible and departs from it where the errors bind (the learned P's equilibrium 1/ε²)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_aic.aic import free_energy as fe
from drake_aic.aic.fast.blocks import FastLearner
from drake_aic.aic.learner import HyperparameterLearner

H = 1e-3
P0 = np.array([1.5, 0.5])  # Σ_o⁻¹ = Σ_o'⁻¹ start, two joints
KAPPA = 1.0


def _learn(block_class, error, *, update, seconds=10.0, kappa=KAPPA):
    """Σ_o⁻¹ after ``seconds`` of the learner alone, its inputs fixed so that ε_o = ε_o' = ``error``."""
    n = 2
    block = block_class(num_joints=n, time_step=H, sigma_o_inv=P0, sigma_o_prime_inv=P0, tau_inv=1.0,
                        learn=("sensory_precision",), kappa_sigma=kappa, precision_max=1e6,
                        precision_update=update)
    context = block.CreateDefaultContext()
    mu = np.array([0.2, -0.1])
    block.GetInputPort("observation").FixValue(context, np.concatenate([mu + error, np.full(n, error)]))
    block.GetInputPort("belief").FixValue(context, np.concatenate([mu, np.zeros(2 * n)]))
    block.GetInputPort("target").FixValue(context, mu)
    block.GetInputPort("prior_precision").FixValue(context, np.ones(2 * n))
    simulator = Simulator(block, context)
    simulator.AdvanceTo(seconds)
    return block.GetOutputPort("sensory_precision").Eval(context)[:n]


@pytest.mark.parametrize("block_class", [HyperparameterLearner, FastLearner])
def test_time_ramp_equals_learning_where_the_errors_are_negligible(block_class):
    # ε = 1e-4 rad (the shipped sensor noise): P ε² ≤ 5e-8, so learning is the ramp to 1e-6.
    learned = _learn(block_class, 1e-4, update="free_energy")
    ramp = _learn(block_class, 1e-4, update="time_ramp")
    np.testing.assert_allclose(learned, ramp, rtol=1e-6)
    # and the ramp is √(P₀² + κ_σ t): forward Euler's error is O(h κ_σ / P²), below 1e-4 here.
    np.testing.assert_allclose(ramp, fe.time_ramp_precision(P0, KAPPA, 10.0), rtol=1e-4)


@pytest.mark.parametrize("block_class", [HyperparameterLearner, FastLearner])
def test_time_ramp_departs_from_learning_where_the_errors_bind(block_class):
    # ε = 0.3 at κ_σ = 100: learning settles near its equilibrium P = 1/ε² ≈ 11.1 (time constant
    # 2P²/κ_σ ≈ 2.5 s there); the ramp ignores it and reaches √(P₀² + κ_σ t) ≈ 32.
    learned = _learn(block_class, 0.3, update="free_energy", kappa=100.0)
    ramp = _learn(block_class, 0.3, update="time_ramp", kappa=100.0)
    np.testing.assert_allclose(learned, 1 / 0.3**2, rtol=1e-2)  # within 1 % of it after 10 s
    # Euler's P_k² exceeds P₀² + κ_σ t by about (hκ_σ/4) ln(1 + κ_σ t/P₀²) ≤ 0.21 here, ≈ 1.1e-4 of P.
    np.testing.assert_allclose(ramp, fe.time_ramp_precision(P0, 100.0, 10.0), rtol=2e-4)
    assert np.all(ramp > 2.5 * learned)


def test_time_ramp_is_a_named_mode():
    with pytest.raises(ValueError, match="^precision_update:"):
        HyperparameterLearner(num_joints=1, learn=("sensory_precision",), precision_update="clock")
    with pytest.raises(ValueError, match="^precision_update:"):
        FastLearner(num_joints=1, learn=("sensory_precision",), precision_update="clock")


def test_time_ramp_is_a_scenario_field_with_one_clear_error():
    from drake_aic.config import load_scenario

    assert load_scenario("msd").learning.precision_update == "free_energy"
    s = load_scenario("panda", ["learning.precision_update=time_ramp", "learning.learn=[sensory_precision]",
                                  "learning.kappa_sigma=1"])
    assert s.learning.precision_update == "time_ramp"
    with pytest.raises(ValueError, match=r"^learning\.precision_update: 'clock' is unknown; allowed: \['free_energy', 'time_ramp'\]$"):
        load_scenario("msd", ["learning.precision_update=clock"])
