"""The three roles for float runs: same names, same ports, one Python callback a tick each.

Each role is a small Diagram whose ports are exactly those of the reference
block (:class:`~drake_aic.aic.estimator.FreeEnergyEstimator`,
:class:`~drake_aic.aic.controller.ActiveInferenceController`,
:class:`~drake_aic.aic.learner.HyperparameterLearner`), and which is drawn as one box
in the exported diagram. Inside, C++ systems do the plumbing and one Python
system (the "core") does one thing a tick:

* a C++ ``Selector`` stacks the role's inputs and its numeric parameters (held by
  an inner ``ConstantVectorSource`` named ``parameters``, whose value is a Context
  parameter) into one vector, so the core reads all of them with one ``Eval``;
* the core calls one numba kernel of :mod:`drake_aic.aic.fast.compiled` (the compiled
  functions of :mod:`drake_aic.aic.free_energy`) and writes its state or its output;
* C++ systems hold what the reference keeps as extra state: the controller's
  action a and its clip counts are discrete ``LinearSystem``\\ s (x ← u and
  x ← x + u), and another ``Selector`` splits the core's output into ports.

Per tick: the estimator and the learner are one discrete-update callback each
(one input Eval, one state read, one parameter read, one state write); the
controller is one output callback (its core is stateless: a_{k+1} is computed
from the held a_k and sent at once, and the hold stores it in C++). The outputs
read only when logged (``prediction_errors``, ``free_energy``,
``equivalent_pid_gains``) are Python output ports, cached by Drake, each one kernel call.

The numeric parameters (gains, Σ_μ⁻¹, bounds, learning rates) stay Context
parameters (of the inner ``parameters`` source), addressed by name through the
role's ``set_parameter``/``get_parameter`` as on the reference blocks, so one
built diagram still serves a sweep.

These are float-only (no scalar conversion): for AutoDiffXd and Expression use
the reference blocks (``blocks: reference`` in the scenario).
"""

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LinearSystem, Selector, SelectorParams

from drake_aic.aic._systems import per_joint
from drake_aic.aic.fast import compiled as kernels


def selector(inputs, outputs) -> Selector:
    """A C++ Selector. ``inputs``: [(name, size)]; ``outputs``: [(name, [(input, first, count)])]."""
    params = SelectorParams()
    params.inputs = [SelectorParams.InputPortParams(name=name, size=size) for name, size in inputs]
    params.outputs = [
        SelectorParams.OutputPortParams(
            name=name,
            selections=[
                SelectorParams.OutputSelection(input_port_index=i, input_offset=first + k)
                for i, first, count in pieces
                for k in range(count)
            ],
        )
        for name, pieces in outputs
    ]
    return Selector(params)


def stacker(inputs, name="inputs") -> Selector:
    """A Selector with one output: every input, in order."""
    return selector(inputs, [(name, [(i, 0, size) for i, (_, size) in enumerate(inputs)])])


def splitter(size, outputs, name="u") -> Selector:
    """A Selector with one input of ``size`` split into consecutive ``outputs`` [(name, size)]."""
    pieces, first = [], 0
    for out_name, out_size in outputs:
        pieces.append((out_name, [(0, first, out_size)]))
        first += out_size
    assert first == size
    return selector([(name, size)], pieces)


def discrete_hold(n, h, initial=None) -> LinearSystem:
    """x_{k+1} = u_k, y = x (exact: 0·x + 1·u), starting at ``initial``."""
    hold = LinearSystem(np.zeros((n, n)), np.eye(n), np.eye(n), np.zeros((n, n)), h)
    hold.configure_default_state(np.zeros(n) if initial is None else np.asarray(initial, float))
    return hold


def discrete_counter(n, h) -> LinearSystem:
    """x_{k+1} = x_k + u_k, y = x, starting at 0 (exact for counts of 0/1 flags)."""
    return LinearSystem(np.eye(n), np.eye(n), np.eye(n), np.zeros((n, n)), h)


class _Role(Diagram):
    """A role Diagram whose numeric parameters (k rows of n) live in its inner
    ``parameters`` ConstantVectorSource, the last input of its ``inputs`` Selector."""

    def _add_parameters(self, builder, n: int, defaults: dict):
        self._param_n = n
        self._param_row = {name: i for i, name in enumerate(defaults)}
        stacked = np.concatenate([per_joint(v, n) for v in defaults.values()])
        self._source = builder.AddNamedSystem("parameters", ConstantVectorSource(stacked))
        return self._source.get_output_port()

    def parameter_names(self) -> list[str]:
        """Names of this block's numeric parameters, in declaration order."""
        return list(self._param_row)

    def _row(self, name: str) -> int:
        if name not in self._param_row:
            raise ValueError(f"{self.get_name()}: unknown parameter '{name}'; known: {self.parameter_names()}")
        return self._param_row[name]

    def get_parameter(self, context, name: str) -> np.ndarray:
        """The per-joint value of parameter ``name`` in ``context`` (this role's own context)."""
        row, n = self._row(name), self._param_n
        values = self._source.get_source_value(self.GetSubsystemContext(self._source, context)).get_value()
        return values[row * n : (row + 1) * n].copy()

    def set_parameter(self, context, name: str, value) -> None:
        """Sets parameter ``name`` (a scalar means the same value on every joint)."""
        row, n = self._row(name), self._param_n
        vector = self._source.get_mutable_source_value(self.GetMutableSubsystemContext(self._source, context))
        values = vector.get_value().copy()
        values[row * n : (row + 1) * n] = per_joint(value, n)
        vector.set_value(values)


# ----------------------------------------------------------------------------- estimator
class _EstimatorCore(LeafSystem):
    def __init__(self, n, h, initial_belief, pid, log_det, updated_belief_output=False):
        LeafSystem.__init__(self)
        self.set_name("estimator_core")
        self._n, self._h, self._pid, self._any_pid, self._log_det = n, h, pid, bool(pid.any()), log_det
        self._u = self.DeclareVectorInputPort("inputs", 9 * n)  # inputs (6n), parameters (3n)
        self._state = self.DeclareDiscreteState(initial_belief)
        deps = {self.discrete_state_ticket(self._state), self._u.ticket()}
        if self._any_pid:
            self.DeclareVectorOutputPort("belief", 3 * n, self._calc_belief, prerequisites_of_calc=deps)
        else:
            self.DeclareStateOutputPort("belief", self._state)
        self._errors_port = self.DeclareVectorOutputPort(
            "prediction_errors", 4 * n, self._calc_errors, prerequisites_of_calc=deps
        )
        self.DeclareVectorOutputPort("free_energy", 1, self._calc_free_energy, prerequisites_of_calc=deps)
        self._updated = None
        if updated_belief_output:
            # μ̃_{k+1}: the step's Euler update as an output (cached); the update then stores it.
            self._updated = self.DeclareVectorOutputPort(
                "updated_belief", 3 * n, self._calc_updated, prerequisites_of_calc=deps
            )
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)

    def _x(self, context):
        return context.get_discrete_state_vector().get_value()  # the core's only group

    def _calc_belief(self, context, output):
        output.set_value(kernels.estimator_belief(self._u.Eval(context), self._x(context), self._n, self._pid, True))

    def _calc_errors(self, context, output):
        output.set_value(kernels.estimator_errors(self._u.Eval(context), self._x(context), self._n, self._pid, self._any_pid))

    def _calc_free_energy(self, context, output):
        u, x = self._u.Eval(context), self._x(context)
        output.set_value([kernels.estimator_free_energy(u, x, self._n, self._pid, self._any_pid, self._log_det)])

    def _step(self, context):
        return kernels.estimator_step(self._u.Eval(context), self._x(context), self._h, self._n, self._pid, self._any_pid)

    def _calc_updated(self, context, output):
        output.set_value(self._step(context))

    def _update(self, context, discrete_state):
        new = self._step(context) if self._updated is None else self._updated.Eval(context)
        discrete_state.set_value(new)  # the core's only group


class FastEstimator(_Role):
    """The ``estimator`` for float runs: the reference block's ports and step, one callback a tick.

    Same law as :class:`~drake_aic.aic.estimator.FreeEnergyEstimator` (paper eq. (6)–(7),
    corrected), computed by the compiled functions of :mod:`drake_aic.aic.free_energy`.

    .. pydrake_system::

        name: estimator
        input_ports:
        - observation
        - target
        - sensory_precision
        - tau_inverse
        output_ports:
        - belief
        - prediction_errors
        - free_energy
        - prior_precision

    Inside: ``inputs`` (C++ Selector stacking the four inputs and ``parameters``:
    ``kappa_mu``, ``sigma_mu_inv``, ``sigma_mu_prime_inv``) → ``estimator_core``
    (the belief state). ``prior_precision`` comes from the Selector (C++). The
    optional ``updated_belief`` (3n, with ``updated_belief_output=True``) is
    μ̃_{k+1}, the value the state takes at this step's update (computed once and
    stored by the update), for an action that reads the updated belief.
    Arguments as for the reference block.
    """

    def __init__(
        self,
        num_joints=1,
        time_step=1e-3,
        initial_belief=None,
        kappa_mu=1.0,
        sigma_mu_inv=1.0,
        sigma_mu_prime_inv=1.0,
        pid_joints=None,
        log_det=True,
        updated_belief_output=False,
    ):
        Diagram.__init__(self)
        n = int(num_joints)
        pid = np.zeros(n, bool) if pid_joints is None else np.asarray(pid_joints, bool)
        x0 = np.zeros(3 * n) if initial_belief is None else np.asarray(initial_belief, float)
        parameters = {
            "kappa_mu": per_joint(kappa_mu, n),
            "sigma_mu_inv": per_joint(sigma_mu_inv, n),
            "sigma_mu_prime_inv": per_joint(sigma_mu_prime_inv, n),
        }
        b = DiagramBuilder()
        source = self._add_parameters(b, n, parameters)
        names = [("observation", 2 * n), ("target", n), ("sensory_precision", 2 * n), ("tau_inverse", n)]
        inputs = names + [("parameters", 3 * n)]
        everything = [(i, 0, size) for i, (_, size) in enumerate(inputs)]
        stack = b.AddNamedSystem("inputs", selector(inputs, [("inputs", everything), ("prior_precision", [(4, n, 2 * n)])]))
        core = b.AddSystem(_EstimatorCore(n, float(time_step), x0, pid, bool(log_det), bool(updated_belief_output)))
        b.Connect(source, stack.get_input_port(4))
        b.Connect(stack.get_output_port(0), core.get_input_port())
        for i, (name, _) in enumerate(names):
            b.ExportInput(stack.get_input_port(i), name)
        for name in ("belief", "prediction_errors", "free_energy"):
            b.ExportOutput(core.GetOutputPort(name), name)
        b.ExportOutput(stack.get_output_port(1), "prior_precision")
        if updated_belief_output:
            b.ExportOutput(core.GetOutputPort("updated_belief"), "updated_belief")
        b.BuildInto(self)


# ----------------------------------------------------------------------------- controller
class _ControllerCore(LeafSystem):
    def __init__(self, n, h):
        LeafSystem.__init__(self)
        self.set_name("controller_core")
        self._n, self._h = n, h
        self._u = self.DeclareVectorInputPort("inputs", 10 * n)  # inputs, held a (8n), parameters (2n)
        self.DeclareVectorOutputPort("step", 2 * n, self._calc_step, prerequisites_of_calc={self._u.ticket()})
        self.DeclareVectorOutputPort(
            "equivalent_pid_gains", 2 * n, self._calc_gains, prerequisites_of_calc={self._u.ticket()}
        )

    def _calc_step(self, context, output):
        u = self._u.Eval(context)
        y = kernels.controller_step(u, self._h, self._n)
        if y.size == 0:
            self._refuse(context, u)
        output.set_value(y)

    def _refuse(self, context, u):
        n = self._n
        parts = {"observation": u[: 2 * n], "belief": u[2 * n : 5 * n], "sensory_precision": u[5 * n : 7 * n]}
        bad = [name for name, value in parts.items() if not np.isfinite(value).all()]
        raise RuntimeError(
            f"controller: non-finite value on input port(s) {bad} at t = {context.get_time():.6g} s; "
            "refusing to compute a torque from it"
        )

    def _calc_gains(self, context, output):
        n = self._n
        u = self._u.Eval(context)
        kp, ki = kernels.equivalent_pid_gains(u[8 * n : 9 * n], u[5 * n : 6 * n], u[6 * n : 7 * n])
        output.set_value(np.concatenate([kp, ki]))


class FastController(_Role):
    """The ``controller`` for float runs: the reference block's ports and step, one callback a tick.

    Same law as :class:`~drake_aic.aic.controller.ActiveInferenceController` (paper
    eq. (8)–(9)): ``actuation`` is a after this step's Euler update and clip,
    sent at once; ``clipped_steps`` counts the clipped updates; a non-finite
    input raises RuntimeError naming the port.

    .. pydrake_system::

        name: controller
        input_ports:
        - observation
        - belief
        - sensory_precision
        output_ports:
        - actuation
        - equivalent_pid_gains
        - clipped_steps

    Inside: ``inputs`` (C++ Selector: the three inputs, the held action and
    ``parameters``: ``kappa_a``, ``action_limit``) → ``controller_core`` (stateless) →
    ``outputs`` (C++ Selector: [a_{k+1}; clip flags]) → ``action`` (C++ discrete
    hold, the state a) and ``clip_counter`` (C++, the counts).
    """

    def __init__(self, num_joints=1, time_step=1e-3, initial_action=None, kappa_a=1.0, action_limit=np.inf):
        Diagram.__init__(self)
        n, h = int(num_joints), float(time_step)
        parameters = {"kappa_a": per_joint(kappa_a, n), "action_limit": per_joint(action_limit, n)}
        b = DiagramBuilder()
        source = self._add_parameters(b, n, parameters)
        names = [("observation", 2 * n), ("belief", 3 * n), ("sensory_precision", 2 * n), ("action", n)]
        stack = b.AddNamedSystem("inputs", stacker(names + [("parameters", 2 * n)]))
        core = b.AddSystem(_ControllerCore(n, h))
        b.Connect(source, stack.get_input_port(4))
        split = b.AddNamedSystem("outputs", splitter(2 * n, [("actuation", n), ("clipped", n)]))
        hold = b.AddNamedSystem("action", discrete_hold(n, h, initial_action))
        counter = b.AddNamedSystem("clip_counter", discrete_counter(n, h))
        b.Connect(stack.get_output_port(), core.get_input_port())
        b.Connect(core.GetOutputPort("step"), split.get_input_port())
        b.Connect(split.get_output_port(0), hold.get_input_port())
        b.Connect(hold.get_output_port(), stack.get_input_port(3))
        b.Connect(split.get_output_port(1), counter.get_input_port())
        for i, (name, _) in enumerate(names[:3]):
            b.ExportInput(stack.get_input_port(i), name)
        b.ExportOutput(split.get_output_port(0), "actuation")
        b.ExportOutput(core.GetOutputPort("equivalent_pid_gains"), "equivalent_pid_gains")
        b.ExportOutput(counter.get_output_port(), "clipped_steps")
        b.BuildInto(self)


# ----------------------------------------------------------------------------- learner
class _LearnerCore(LeafSystem):
    def __init__(self, n, h, initial, pid, learn, log_det, ramp):
        LeafSystem.__init__(self)
        self.set_name("learner_core")
        self._n, self._h, self._pid, self._any_pid, self._log_det = n, h, pid, bool(pid.any()), log_det
        self._ramp = bool(ramp)
        self._learn_tau, self._learn_precision = "tau" in learn, "sensory_precision" in learn
        self._u = self.DeclareVectorInputPort("inputs", 13 * n)  # inputs (8n), parameters (5n)
        self._state = self.DeclareDiscreteState(initial)
        self.DeclareStateOutputPort("state", self._state)
        if self._learn_tau or self._learn_precision:
            self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)

    def _update(self, context, discrete_state):
        new = kernels.learner_step(
            self._u.Eval(context),
            context.get_discrete_state_vector().get_value(),
            self._h,
            self._n,
            self._pid,
            self._any_pid,
            self._learn_precision,
            self._learn_tau,
            self._log_det,
            self._ramp,
        )
        discrete_state.set_value(new)  # the core's only group


class FastLearner(_Role):
    """The ``learner`` for float runs: the reference block's ports and step, one callback a tick.

    Same laws as :class:`~drake_aic.aic.learner.HyperparameterLearner` (paper
    eq. (11)–(12), corrected, with the projections onto [precision_min,
    precision_max] and [tau_inv_min, ∞)); with nothing to learn it has no update.

    .. pydrake_system::

        name: learner
        input_ports:
        - observation
        - belief
        - target
        - prior_precision
        - <span style="color:gray">updated_belief</span>
        output_ports:
        - sensory_precision
        - tau_inverse

    Inside: ``inputs`` (C++ Selector: the four inputs and ``parameters``:
    ``kappa_sigma``, ``kappa_tau``, ``precision_min``, ``precision_max``,
    ``tau_inv_min``) → ``learner_core`` (state [Σ_o⁻¹; Σ_o'⁻¹; τ⁻¹]) → ``outputs``
    (C++ Selector splitting the state into the two ports).
    """

    def __init__(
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
    ):
        from drake_aic.aic.params import LEARNABLE, PRECISION_UPDATES

        Diagram.__init__(self)
        n = int(num_joints)
        unknown = set(learn) - set(LEARNABLE)
        if unknown:
            raise ValueError(f"learn: unknown entries {sorted(unknown)}; allowed: {list(LEARNABLE)}")
        tau = per_joint(tau_inv, n)
        initial = np.concatenate([per_joint(sigma_o_inv, n), per_joint(sigma_o_prime_inv, n), tau])
        values = (kappa_sigma, kappa_tau, precision_min, precision_max, tau_inv_min)
        names = ("kappa_sigma", "kappa_tau", "precision_min", "precision_max", "tau_inv_min")
        parameters = {k: per_joint(v, n) for k, v in zip(names, values)}
        b = DiagramBuilder()
        source = self._add_parameters(b, n, parameters)
        inputs = [("observation", 2 * n), ("belief", 3 * n), ("target", n), ("prior_precision", 2 * n)]
        stack = b.AddNamedSystem("inputs", stacker(inputs + [("parameters", 5 * n)]))
        if precision_update not in PRECISION_UPDATES:
            raise ValueError(f"precision_update: '{precision_update}' is unknown; allowed: {list(PRECISION_UPDATES)}")
        core = b.AddSystem(_LearnerCore(n, float(time_step), initial, np.isinf(tau), tuple(learn), bool(log_det),
                                        precision_update == "time_ramp"))
        b.Connect(source, stack.get_input_port(4))
        split = b.AddNamedSystem("outputs", splitter(3 * n, [("sensory_precision", 2 * n), ("tau_inverse", n)]))
        b.Connect(stack.get_output_port(), core.get_input_port())
        b.Connect(core.get_output_port(), split.get_input_port())
        for i, (name, _) in enumerate(inputs):
            b.ExportInput(stack.get_input_port(i), name)
        b.ExportOutput(split.get_output_port(0), "sensory_precision")
        b.ExportOutput(split.get_output_port(1), "tau_inverse")
        b.BuildInto(self)
