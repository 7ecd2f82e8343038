"""Item 2 (and item 4's growth in n): the per-tick cost of the estimator, controller and
learner, alone and wired together (``all``: the public
:class:`~drake_aic.aic.aic_controller.AicController`, as every scenario runs them),
with fixed inputs (``ConstantVectorSource``). Every output that the loop would consume goes
into a C++ ``ZeroOrderHold``, so it is evaluated once per tick; an empty diagram
(``none``) is the framework floor, and ``net`` = raw − floor of the same repeat. The
:class:`FusedReference` (one block doing all three roles) measures what the three-block
shape costs."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold

from drake_aic.aic import free_energy as fe
from drake_aic.aic._systems import at_least, clip
from drake_aic.bench.timing import H, Settings, fit, interleaved, stats, timed

BLOCKS = ("none", "estimator", "controller", "learner", "all", "all_reference", "fused")
JOINTS = (1, 7, 21, 63)
# The block that produces each signal a block reads, as wired in AicController.
PRODUCER = {"belief": "estimator", "prior_precision": "estimator", "sensory_precision": "learner",
            "tau_inverse": "learner", "actuation": "controller"}


def _fixed_value(name: str, n: int) -> np.ndarray:
    values = {"observation": np.r_[np.full(n, 0.1), np.full(n, 0.01)], "target": np.full(n, 0.5),
              "belief": np.r_[np.full(n, 0.2), np.full(n, 0.1), np.zeros(n)], "tau_inverse": np.ones(n),
              "sensory_precision": np.ones(2 * n), "prior_precision": np.ones(2 * n)}
    return values[name]


def _make_block(name: str, n: int, reference: bool = False):
    """The library's block (the fast one when numba loads) or, with ``reference``, the TemplateSystem."""
    from drake_aic.aic.aic_controller import block_classes

    FreeEnergyEstimator, ActiveInferenceController, HyperparameterLearner = block_classes(
        "reference" if reference else "fast")

    if name == "estimator":
        return FreeEnergyEstimator(num_joints=n, time_step=H, kappa_mu=11.67)
    if name == "controller":
        return ActiveInferenceController(num_joints=n, time_step=H, kappa_a=200.0)
    return HyperparameterLearner(num_joints=n, time_step=H, learn=("tau", "sensory_precision"),
                                 kappa_sigma=1.0, kappa_tau=0.01)


class FusedReference(LeafSystem):
    """Not part of the library: estimator, controller and learner fused into one float-only
    block with constant parameters, to measure what the three-block shape costs. Same math
    (drake_aic.aic.free_energy), same timing: every update reads the step-k values; the
    actuation output is the action after the step-k update."""

    def __init__(self, n: int, *, kappa_mu=11.67, kappa_a=200.0, kappa_sigma=1.0, kappa_tau=0.01,
                 sigma_mu_inv=1.0, sigma_mu_prime_inv=1.0, precision_min=0.01, precision_max=np.inf,
                 tau_inv_min=0.5):
        super().__init__()
        self._n, self._k = n, dict(mu=kappa_mu, a=kappa_a, sigma=kappa_sigma, tau=kappa_tau)
        self._p_mu, self._p_mu_prime = np.full(n, sigma_mu_inv), np.full(n, sigma_mu_prime_inv)
        self._bounds = (np.full(2 * n, precision_min), np.full(2 * n, precision_max), np.full(n, tau_inv_min))
        self._limit = np.full(n, np.inf)  # the controller's default action_limit
        self._obs = self.DeclareVectorInputPort("observation", 2 * n)
        self._target = self.DeclareVectorInputPort("target", n)
        # One state group: [μ; μ'; μ''; a; Σ_o⁻¹; Σ_o'⁻¹; τ⁻¹] (7n), the initial values of block_diagram's blocks.
        self.DeclareDiscreteState(np.concatenate([np.zeros(4 * n), np.ones(3 * n)]))
        self.DeclareVectorOutputPort("actuation", n, self._calc_actuation, prerequisites_of_calc={
            self.xd_ticket(), self._obs.ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(H, 0.0, self._update)

    def _split(self, context):
        n = self._n
        x = context.get_discrete_state(0).CopyToVector()
        belief = fe.Belief.from_vector(x, n)
        return x, belief, x[3 * n : 4 * n], fe.Precisions(x[4 * n : 5 * n], x[5 * n : 6 * n], self._p_mu,
                                                          self._p_mu_prime), x[6 * n :]

    def _action(self, a, errors, precisions):
        return clip(a + H * fe.action_rate(errors, precisions, self._k["a"]), -self._limit, self._limit)

    def _calc_actuation(self, context, output):
        n = self._n
        _, belief, a, precisions, _ = self._split(context)
        obs = self._obs.Eval(context)
        output.SetFromVector(self._action(a, fe.sensory_prediction_errors(obs[:n], obs[n:], belief), precisions))

    def _update(self, context, discrete_state):
        n, k = self._n, self._k
        x, belief, a, precisions, tau_inv = self._split(context)
        obs, mu_d = self._obs.Eval(context), self._target.Eval(context)
        errors = fe.prediction_errors(obs[:n], obs[n:], belief, mu_d, tau_inv)
        new_belief = x[: 3 * n] + H * np.concatenate(fe.belief_rate(errors, precisions, belief, tau_inv, k["mu"]))
        lo, hi, tau_lo = self._bounds
        new_p = clip(x[4 * n : 6 * n] + H * np.concatenate(fe.sensory_precision_rate(errors, precisions, k["sigma"])),
                     lo, hi)
        new_tau = at_least(tau_inv + H * fe.tau_inv_rate(errors, precisions, belief, mu_d, k["tau"]), tau_lo)
        discrete_state.get_mutable_vector(0).SetFromVector(
            np.concatenate([new_belief, self._action(a, errors, precisions), new_p, new_tau]))


def block_diagram(n: int, which: str):
    """The block(s) ``which`` with fixed inputs; each output the loop would consume ends in a ZOH."""
    builder = DiagramBuilder()

    def hold(port):
        builder.Connect(port, builder.AddSystem(ZeroOrderHold(H, port.size())).get_input_port())

    def fixed(name):
        return builder.AddSystem(ConstantVectorSource(_fixed_value(name, n))).get_output_port()

    if which == "fused":
        block = builder.AddSystem(FusedReference(n))
        for name in ("observation", "target"):
            builder.Connect(fixed(name), block.GetInputPort(name))
        hold(block.GetOutputPort("actuation"))
        return builder.Build()
    if which in ("all", "all_reference"):
        from drake_aic.aic.aic_controller import AicController
        from drake_aic.aic.params import AicParams, LearningParams

        block = builder.AddSystem(AicController(
            num_joints=n, time_step=H,
            aic=AicParams(kappa_mu=[11.67], kappa_a=[200.0], blocks="reference" if which == "all_reference" else "fast"),
            learning=LearningParams(learn=["tau", "sensory_precision"], kappa_sigma=[1.0], kappa_tau=[0.01],
                                    precision_max=[np.inf])))
        builder.Connect(fixed("observation"), block.get_input_port_estimated_state())
        desired = ConstantVectorSource(np.r_[_fixed_value("target", n), np.zeros(n)])
        builder.Connect(builder.AddSystem(desired).get_output_port(), block.get_input_port_desired_state())
        hold(block.get_output_port_actuation())
        return builder.Build()
    names = {"none": ()}.get(which, (which,))
    blocks = {name: builder.AddSystem(_make_block(name, n, which == "all_reference")) for name in names}
    for block in blocks.values():
        for port in (block.get_input_port(i) for i in range(block.num_input_ports())):
            producer = blocks.get(PRODUCER.get(port.get_name()))
            builder.Connect(producer.GetOutputPort(port.get_name()) if producer else fixed(port.get_name()), port)
    for signal, producer in PRODUCER.items():
        if producer in blocks and not any(b.HasInputPort(signal) for b in blocks.values()):
            hold(blocks[producer].GetOutputPort(signal))
    if not blocks:
        hold(fixed("observation"))
    return builder.Build()


def _block_trial(n: int, which: str, settings: Settings):
    def trial():
        simulator = Simulator(block_diagram(n, which))
        simulator.Initialize()
        simulator.AdvanceTo(settings.warmup_ticks * H)
        seconds = timed(simulator.AdvanceTo, (settings.warmup_ticks + settings.block_ticks) * H)
        return 1e6 * seconds / settings.block_ticks

    return trial


def measure_blocks(settings: Settings) -> tuple:
    """Item 2, and item 4's growth in n: µs per 1 ms tick, raw and net of the empty-diagram floor."""
    cases = [(n, w) for n in (1, 7) for w in BLOCKS]
    cases += [(n, w) for n in JOINTS if n not in (1, 7) for w in ("none", "all")]
    us = interleaved({case: _block_trial(*case, settings) for case in cases}, settings.repeats)
    tick_us = H * 1e6
    cost = {"ticks": settings.block_ticks, "warmup_ticks": settings.warmup_ticks, "repeats": settings.repeats,
            "tick_us": tick_us}
    for n, which in cases:
        raw, net = stats(us[(n, which)]), stats(np.subtract(us[(n, which)], us[(n, "none")]))
        cost.setdefault(f"n{n}", {})[which] = {"raw_us_per_tick": raw, "net_us_per_tick": net,
                                               "raw_tick_fraction": raw["median"] / tick_us,
                                               "net_tick_fraction": net["median"] / tick_us}
    # The price of the shape: three blocks over the fused reference, per repeat.
    cost["three_blocks_over_fused_ratio"] = {f"n{n}": stats(np.divide(us[(n, "all")], us[(n, "fused")]))
                                             for n in (1, 7)}
    cost["reference_over_fast_ratio"] = {f"n{n}": stats(np.divide(us[(n, "all_reference")], us[(n, "all")]))
                                         for n in (1, 7)}
    wired = [cost[f"n{n}"]["all"]["raw_us_per_tick"] for n in JOINTS]
    slope, intercept, _ = fit(JOINTS, [w["median"] for w in wired])
    return cost, {"n": list(JOINTS), "us_per_tick": wired, "slope_us_per_joint": slope, "intercept_us": intercept}

