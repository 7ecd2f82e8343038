"""``controller: uaic`` and ``controller: mrac`` in the scenario diagram.

::

    observation ─► estimator ─► updated_belief ─► controller ─► actuation       (uaic)
    sensory_precision (constant, or the fault monitor's gated one) ─► estimator
    target ─► desired_state [μ_d; 0] ─► controller

    observation (estimated_state) ─► controller ─► actuation                    (mrac)
    target ─► desired_state [μ_d; 0] ─► controller

Subsystem names: ``estimator`` and ``controller`` (the u-AIC's, fast float blocks unless
``blocks: reference``), ``sensory_precision`` (the u-AIC's constant precisions),
``desired_state``; for the MRAC ``controller`` alone.
"""

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource

from drake_aic.runs.targets import initial_position


def uaic_block_classes(scenario):
    """(estimator, controller) classes: the fast float blocks unless ``blocks: reference`` or
    numba cannot load, else the TemplateSystems (same results to the last bit)."""
    from drake_aic.aic.fast import compiled

    if scenario.aic.blocks == "fast" and compiled.AVAILABLE:
        from drake_aic.aic.fast.unbiased import FastUnbiasedController, FastUnbiasedEstimator

        return FastUnbiasedEstimator, FastUnbiasedController
    from drake_aic.aic.unbiased_controller import UnbiasedController
    from drake_aic.aic.unbiased_estimator import UnbiasedEstimator

    return UnbiasedEstimator, UnbiasedController


def add_unbiased_aic(builder, scenario, observation, desired_state):
    """Adds the u-AIC's ``estimator``, ``controller`` and the constant ``sensory_precision``,
    and wires all but the estimator's ``sensory_precision`` input, which the caller connects
    (to the constant, or to a fault monitor's gated copy of it). Returns (estimator,
    controller, the constant precision port)."""
    s, n = scenario, scenario.num_joints
    p = s.uaic.resolved()
    Estimator, Controller = uaic_block_classes(s)

    def per_joint(name):
        return np.broadcast_to(np.asarray(getattr(p, name), float), (n,)).copy()

    q0, v0 = initial_position(s), s.per_joint("robot.initial_velocity")
    estimator = builder.AddNamedSystem("estimator", Estimator(
        num_joints=n, time_step=s.run.time_step, initial_belief=np.concatenate([q0, v0]), kappa_mu=per_joint("kappa_mu"),
        sigma_mu_inv=per_joint("sigma_mu_inv"), sigma_mu_prime_inv=per_joint("sigma_mu_prime_inv")))
    controller = builder.AddNamedSystem("controller", Controller(
        num_joints=n, time_step=s.run.time_step, initial_integral=per_joint("initial_integral"), kp=per_joint("kp"),
        kd=per_joint("kd"), ki=per_joint("ki"), integral_limit=per_joint("integral_limit")))
    source = builder.AddNamedSystem("sensory_precision", ConstantVectorSource(
        np.concatenate([per_joint("sigma_o_inv"), per_joint("sigma_o_prime_inv")])))
    builder.Connect(observation, estimator.GetInputPort("observation"))
    # the published loop updates the belief, then acts on the updated one
    builder.Connect(estimator.GetOutputPort("updated_belief"), controller.GetInputPort("belief"))
    builder.Connect(desired_state, controller.GetInputPort("desired_state"))
    return estimator, controller, source.get_output_port()


def add_mrac(builder, scenario, observation, desired_state):
    """Adds the MRAC as ``controller`` (the TemplateSystem, for float runs too)."""
    from drake_aic.mrac.controller import ModelReferenceAdaptiveController

    s = scenario
    controller = builder.AddNamedSystem("controller", ModelReferenceAdaptiveController(
        num_joints=s.num_joints, time_step=s.run.time_step, params=s.mrac.resolved(),
        initial_position=initial_position(s)))
    builder.Connect(observation, controller.GetInputPort("estimated_state"))
    builder.Connect(desired_state, controller.GetInputPort("desired_state"))
    return controller
