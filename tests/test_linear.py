"""``blocks: linear``: the AIC without learning as its exact discrete linear system
(drake_aic.aic.fast.linear) against the reference blocks, closed loop, msd and Panda."""

import re

import numpy as np
import pytest

from drake_aic.config import load_scenario
from drake_aic.runs.diagram import build_diagram
from drake_aic.runs.simulate import simulate

TOLERANCE = 1e-9  # the matrices come from AutoDiffXd: the same numbers, summed in another order


def _both(scenario):
    return simulate(scenario.replace({"aic.blocks": "reference"})), simulate(scenario.replace({"aic.blocks": "linear"}))


def _agree(reference, linear, ports=("belief", "actuation", "prediction_errors")):
    for port in ports:
        np.testing.assert_allclose(linear.data[port], reference.data[port], rtol=0, atol=TOLERANCE, err_msg=port)
    np.testing.assert_array_equal(linear.data["clipped_steps"], reference.data["clipped_steps"])
    assert linear.summary["clipped_steps"] == reference.summary["clipped_steps"]


@pytest.mark.parametrize("action_belief", ["before_update", "after_update"])
def test_msd_closed_loop_with_the_action_clipped(action_belief):
    # τ⁻¹ = 8 drives the action into its ±50 N limit (docs/msd.md): the clip must be exact too.
    scenario = load_scenario("msd", ["aic.tau_inv=8", f"aic.action_belief={action_belief}"]).replace({"run.duration": 1.5})
    reference, linear = _both(scenario)
    assert reference.summary["clipped_steps"] > 10
    assert np.ptp(reference.data["belief"][0]) > 0.5  # the loop moved
    _agree(reference, linear)


def test_msd_in_the_pid_mode():
    reference, linear = _both(load_scenario("msd", ["aic.tau_inv=.inf"]).replace({"run.duration": 1.0}))
    _agree(reference, linear)


@pytest.mark.parametrize("action_belief", ["before_update", "after_update"])
def test_panda_pick_and_place(action_belief):
    scenario = load_scenario("panda", [f"aic.action_belief={action_belief}"]).replace({"run.duration": 0.3})
    reference, linear = _both(scenario)
    assert np.max(np.abs(reference.data["actuation"])) > 0.1
    _agree(reference, linear)
    np.testing.assert_allclose(linear.data["q"], reference.data["q"], rtol=0, atol=TOLERANCE)


def test_roles_keep_their_names_and_the_ports_they_can():
    aic = build_diagram(load_scenario("msd", ["aic.blocks=linear", "aic.action_belief=after_update"]))
    ports = {name: ([aic.system(name).get_input_port(i).get_name() for i in range(aic.system(name).num_input_ports())],
                    [aic.system(name).get_output_port(i).get_name() for i in range(aic.system(name).num_output_ports())])
             for name in ("estimator", "controller", "learner")}
    assert ports["estimator"] == (["observation", "target"],
                                  ["belief", "prediction_errors", "updated_belief", "prior_precision"])
    assert ports["controller"] == (["observation", "belief"], ["actuation", "equivalent_pid_gains", "clipped_steps"])
    assert ports["learner"] == ([], ["sensory_precision", "tau_inverse"])
    assert "free_energy" not in aic.channels and "belief" in aic.channels


@pytest.mark.parametrize("sets, field", [
    (["learning.learn=[tau]", "learning.kappa_tau=0.01"], "learning.learn: []"),
    (["controller=pid"], "controller: aic"),
    (["faults.response=exclude"], "faults.response: 'exclude'"),
])
def test_linear_is_refused_where_the_aic_is_not_linear(sets, field):
    with pytest.raises(ValueError, match=f"blocks: 'linear'.*{re.escape(field)}"):
        load_scenario("msd", ["aic.blocks=linear", *sets])


def test_jacobians_refuse_a_block_that_is_not_linear():
    from drake_aic.aic.estimator import FreeEnergyEstimator
    from drake_aic.aic.fast.linear import jacobians

    estimator = FreeEnergyEstimator(num_joints=1, kappa_mu=10.0)
    fixed = {"sensory_precision": [1.0, 1.0]}
    A, B, _, _ = jacobians(estimator, ["observation", "target"], ["belief"], {**fixed, "tau_inverse": [2.0]})
    assert A.shape == (3, 3) and B.shape == (3, 3) and np.any(A != np.eye(3))
    # With τ⁻¹ an input, ε_μ = μ' − τ⁻¹ (μ_d − μ) is bilinear: zero gradient at zero, not linear.
    with pytest.raises(ValueError, match="not linear"):
        jacobians(estimator, ["observation", "target", "tau_inverse"], ["belief"], fixed)
