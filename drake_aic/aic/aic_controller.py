r"""The active inference controller as one Drake system: :class:`AicController`.

A user with their own ``MultibodyPlant`` adds it with one line and wires it by its
ports, as Drake's ``PidController`` or ``InverseDynamicsController``::

    controller = builder.AddNamedSystem("aic", AicController(
        num_joints=7, time_step=1e-3, aic=AicParams(...), learning=LearningParams()))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(controller.get_output_port_actuation(), plant.get_actuation_input_port())

Every scenario of the project is built the same way (:func:`drake_aic.runs.diagram.build_diagram`
adds this system under the name ``aic``). The math is :mod:`drake_aic.aic.free_energy`;
the three blocks inside are the ones documented in :mod:`~drake_aic.aic.estimator`,
:mod:`~drake_aic.aic.controller` and :mod:`~drake_aic.aic.learner` (or their fast and
linear versions, :mod:`drake_aic.aic.fast`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, Demultiplexer

from drake_aic.aic.params import ACTION_BELIEFS, BLOCKS, PRECISION_UPDATES, AicParams, LearningParams, per_joint

__all__ = ["AicController", "block_classes"]


def block_classes(blocks: str):
    """(estimator, controller, learner) classes for ``blocks``: ``fast`` (the default) gives
    the numba blocks of :mod:`drake_aic.aic.fast.blocks` (the reference blocks when numba
    cannot load), ``reference`` the TemplateSystems (float, AutoDiffXd, Expression; the
    same numbers as fast), ``linear`` the C++ linear systems of :mod:`drake_aic.aic.fast.linear`."""
    from drake_aic.aic.fast import compiled

    if blocks == "linear":
        from drake_aic.aic.fast.linear import ConstantLearner, LinearController, LinearEstimator

        return LinearEstimator, LinearController, ConstantLearner
    if blocks == "fast" and compiled.AVAILABLE:
        from drake_aic.aic.fast.blocks import FastController, FastEstimator, FastLearner

        return FastEstimator, FastController, FastLearner
    from drake_aic.aic.controller import ActiveInferenceController
    from drake_aic.aic.estimator import FreeEnergyEstimator
    from drake_aic.aic.learner import HyperparameterLearner

    return FreeEnergyEstimator, ActiveInferenceController, HyperparameterLearner


class AicController(Diagram):
    r"""The active inference controller (Baioumy et al., ICRA 2021) of ``n`` joints.

    .. pydrake_system::

        name: AicController
        input_ports:
        - estimated_state
        - desired_state
        - <span style="color:gray">applied_precision</span>
        output_ports:
        - actuation
        - belief
        - prediction_errors
        - free_energy
        - sensory_precision
        - tau_inverse
        - equivalent_pid_gains
        - clipped_steps

    One quantity, the variational free energy (paper eq. (5); P = Σ⁻¹, β = τ⁻¹)::

        F = ½ Σ_i (P_i ε_i² − ln P_i),  i ∈ {o, o', μ, μ'}
        ε_o = o − μ,  ε_o' = o' − μ',  ε_μ = μ' − β(μ_d − μ),  ε_μ' = μ'' + β μ'

    is descended by three blocks, each a forward-Euler step of period h = ``time_step``:

    * ``estimator``, the belief μ̃ = (μ, μ', μ''): μ̃ ← μ̃ + h (Dμ̃ − κ_μ ∂F/∂μ̃) (eq. (6)–(7));
    * ``controller``, the torque a: a ← clip(a − h κ_a (P_o ε_o + P_o' ε_o'), ±action_limit)
      (eq. (8)–(9)), sent at once ("read o_k, update, send a_{k+1}");
    * ``learner``, the hyperparameters: P_o ← P_o − h κ_σ ∂F/∂P_o and β ← β − h κ_τ ∂F/∂β
      (eq. (11)–(12)), projected onto their bounds, only for what ``learning.learn`` lists
      (``learning.precision_update: time_ramp``: eq. (11) with ε² = 0, the control that
      ignores the errors, P(t) ≈ √(P₀² + κ_σ t)).

    Inside (the names are those of :meth:`GetSubsystemByName`)::

        estimated_state [o; o'] ──┬──────────────► estimator ─ belief ─┬─► controller ─► (+ gravity) ─► actuation
                                  ├──────────────► learner ◄───────────┘        ▲
                                  └──────────────────────────────────────────────┘
        desired_state [q_d; v_d] ─► desired_position (Demultiplexer) ─ q_d = μ_d ─► estimator, learner
        learner.sensory_precision ─► estimator, controller  (or the applied_precision input)
        learner.tau_inverse ─► estimator;  estimator.prior_precision ─► learner

    Ports (n joints): ``estimated_state`` = [q; v] (2n), the observation [o; o'];
    ``desired_state`` = [q_d; v_d] (2n, Drake's controller convention): the AIC uses q_d
    as its goal μ_d and ignores v_d (its prior drives μ' to 0 at the goal).
    ``actuation`` (n) = a, plus the gravity compensation τ_g(q) of ``gravity_plant`` at
    the estimated state when one is given (``gravity_compensation``, Drake's
    ``InverseDynamics`` in ``kGravityCompensation`` mode, and ``actuation_sum``).
    ``belief`` = [μ; μ'; μ''] (3n), ``prediction_errors`` = [ε_o; ε_o'; ε_μ; ε_μ'] (4n),
    ``free_energy`` = F (1), ``sensory_precision`` = [P_o; P_o'] (2n, the learner's),
    ``tau_inverse`` = β (n), ``equivalent_pid_gains`` = [κ_a P_o'; κ_a P_o] (2n, the PI
    gains of the β → ∞ limit), ``clipped_steps`` (n, how many updates hit
    ``action_limit``). With ``aic.blocks = "linear"`` there is no ``free_energy``
    port (F is quadratic in the errors; log it with the fast or reference blocks).

    The optional ``applied_precision`` input (2n; ``applied_precision_input=True``)
    replaces the learner's precision in the estimator and the controller, e.g. a fault
    monitor's gated precision (scenario ``faults.response: exclude``); the learner
    still learns its own, on the ``sensory_precision`` output. Not with the linear blocks
    (their precision is baked in).

    Initial belief: :meth:`SetInitialBelief` sets it in a context, as a plant's
    ``SetPositions`` does. By default μ = ``aic.initial_mu`` (else the default positions
    of ``plant``, else 0), μ' = ``aic.initial_mu_prime`` (else 0), μ'' = ``aic.initial_mu_pp``.

    Scalar types: with ``aic.blocks = "reference"`` every block is a TemplateSystem and
    ``ToAutoDiffXd()`` / ``ToSymbolic()`` give a ``Diagram`` of the same ports and
    subsystem names. The fast and linear blocks are float-only: converting raises
    ``RuntimeError`` naming the fix, ``AicParams(blocks="reference")``.

    Args:
        num_joints: n (or give ``plant``).
        plant: a ``MultibodyPlant`` of n positions and n velocities whose default
            positions are the default belief; only read here.
        time_step: h (s), the period of every block.
        aic: the gains, precisions and initial values (:class:`AicParams`).
        learning: what is learned and how fast (:class:`LearningParams`).
        gravity_plant: a ``MultibodyPlant`` whose gravity torques are added to the
            action (None: the actuation is the action alone, e.g. when the robot
            compensates gravity itself, as the project's Panda does).
        applied_precision_input: declare the ``applied_precision`` input.
    """

    def __init__(self, *, num_joints: int | None = None, plant=None, time_step: float,
                 aic: AicParams | None = None, learning: LearningParams | None = None,
                 gravity_plant=None, applied_precision_input: bool = False):
        Diagram.__init__(self)
        aic = AicParams() if aic is None else aic
        learning = LearningParams() if learning is None else learning
        n = _num_joints(num_joints, plant if plant is not None else gravity_plant)
        if gravity_plant is not None:
            _num_joints(n, gravity_plant, "gravity_plant")
        _check_choices(aic, learning, applied_precision_input)
        self._n, self._h = n, float(time_step)
        Estimator, Controller, Learner = block_classes(aic.blocks)
        from drake_aic.aic.estimator import FreeEnergyEstimator

        self._convertible = Estimator is FreeEnergyEstimator  # the TemplateSystems
        self._blocks = aic.blocks

        def a(name):
            return per_joint(aic, name, n)

        def lr(name):
            return per_joint(learning, name, n)

        mu = a("initial_mu") if len(aic.initial_mu) else (
            np.asarray(plant.GetDefaultPositions(), float) if plant is not None else np.zeros(n))
        mu_prime = a("initial_mu_prime") if len(aic.initial_mu_prime) else np.zeros(n)
        initial_belief = np.concatenate([mu, mu_prime, a("initial_mu_pp")])
        tau_inv = a("tau_inv")
        after = aic.action_belief == "after_update"
        builder = DiagramBuilder()
        precision_args = dict(sigma_o_inv=a("sigma_o_inv"), sigma_o_prime_inv=a("sigma_o_prime_inv"), tau_inv=tau_inv)
        estimator_args = dict(num_joints=n, time_step=self._h, initial_belief=initial_belief, kappa_mu=a("kappa_mu"),
                              sigma_mu_inv=a("sigma_mu_inv"), sigma_mu_prime_inv=a("sigma_mu_prime_inv"),
                              pid_joints=np.isinf(tau_inv), updated_belief_output=after)
        controller_args = dict(num_joints=n, time_step=self._h, initial_action=a("initial_action"),
                               kappa_a=a("kappa_a"), action_limit=a("action_limit"))
        learner_args = dict(num_joints=n, time_step=self._h, **precision_args, precision_min=lr("precision_min"),
                            precision_max=lr("precision_max"), tau_inv_min=lr("tau_inv_min"),
                            log_det=aic.log_det_terms)
        if aic.blocks == "linear":
            fixed = np.concatenate([precision_args["sigma_o_inv"], precision_args["sigma_o_prime_inv"]])
            estimator_args.update(sensory_precision=fixed, tau_inv=tau_inv)
            controller_args.update(sensory_precision=fixed)
        else:
            estimator_args.update(log_det=aic.log_det_terms)
            learner_args.update(learn=tuple(learning.learn), kappa_sigma=lr("kappa_sigma"), kappa_tau=lr("kappa_tau"),
                                precision_update=learning.precision_update)
        estimator = builder.AddNamedSystem("estimator", Estimator(**estimator_args))
        controller = builder.AddNamedSystem("controller", Controller(**controller_args))
        learner = builder.AddNamedSystem("learner", Learner(**learner_args))
        desired = builder.AddNamedSystem("desired_position", Demultiplexer([n, n]))
        self._estimator = estimator

        # Inputs: one exported port feeds every block that reads it.
        def feed(name, port_name, blocks):
            ports = [b.GetInputPort(port_name) for b in blocks if b.HasInputPort(port_name)]
            builder.ExportInput(ports[0], name)
            for port in ports[1:]:
                builder.ConnectInput(name, port)

        feed("estimated_state", "observation", (estimator, controller, learner))
        builder.ExportInput(desired.get_input_port(), "desired_state")
        if applied_precision_input:
            feed("applied_precision", "sensory_precision", (estimator, controller))
        connect = builder.Connect
        for block in (estimator, learner):
            if block.HasInputPort("target"):
                connect(desired.get_output_port(0), block.GetInputPort("target"))
        if not applied_precision_input and estimator.HasInputPort("sensory_precision"):
            for block in (estimator, controller):
                connect(learner.GetOutputPort("sensory_precision"), block.GetInputPort("sensory_precision"))
        if estimator.HasInputPort("tau_inverse"):
            connect(learner.GetOutputPort("tau_inverse"), estimator.GetInputPort("tau_inverse"))
        # The action reads μ̃_k (before_update, the default) or μ̃_{k+1} (after_update, Pezzato's loop).
        connect(estimator.GetOutputPort("updated_belief" if after else "belief"), controller.GetInputPort("belief"))
        for name in ("belief", "prior_precision"):
            if learner.HasInputPort(name):
                connect(estimator.GetOutputPort(name), learner.GetInputPort(name))

        actuation = controller.GetOutputPort("actuation")
        if gravity_plant is not None:
            gravity = builder.AddNamedSystem("gravity_compensation", InverseDynamics(
                gravity_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
            total = builder.AddNamedSystem("actuation_sum", Adder(2, n))
            builder.ConnectInput("estimated_state", gravity.get_input_port_estimated_state())
            connect(actuation, total.get_input_port(0))
            connect(gravity.get_output_port_generalized_force(), total.get_input_port(1))
            actuation = total.get_output_port()
        builder.ExportOutput(actuation, "actuation")
        for name in ("belief", "prediction_errors", "free_energy"):
            if estimator.HasOutputPort(name):
                builder.ExportOutput(estimator.GetOutputPort(name), name)
        for name in ("sensory_precision", "tau_inverse"):
            builder.ExportOutput(learner.GetOutputPort(name), name)
        for name in ("equivalent_pid_gains", "clipped_steps"):
            builder.ExportOutput(controller.GetOutputPort(name), name)
        builder.BuildInto(self)

    # --- Drake's controller getters ------------------------------------------------
    def get_input_port_estimated_state(self):
        """[q; v] (2n): the observation [o; o']."""
        return self.GetInputPort("estimated_state")

    def get_input_port_desired_state(self):
        """[q_d; v_d] (2n): q_d is the goal μ_d; v_d is not read."""
        return self.GetInputPort("desired_state")

    def get_output_port_actuation(self):
        """The joint torques (n)."""
        return self.GetOutputPort("actuation")

    def get_output_port_control(self):
        """The same port as :meth:`get_output_port_actuation` (``PidController``'s name for it)."""
        return self.GetOutputPort("actuation")

    def num_joints(self) -> int:
        return self._n

    # --- state -------------------------------------------------------------------
    def SetInitialBelief(self, context, q, v=None, acceleration=None) -> None:
        """Sets the belief μ̃ = (μ, μ', μ'') = (q, v, acceleration) in ``context`` (this
        system's context; ``v`` and ``acceleration`` default to 0)."""
        n = self._n
        parts = {"q": q, "v": np.zeros(n) if v is None else v,
                 "acceleration": np.zeros(n) if acceleration is None else acceleration}
        x = np.concatenate([_sized(value, n, name) for name, value in parts.items()])
        self.GetMutableSubsystemContext(self._estimator, context).SetDiscreteState(0, x)

    def GetBelief(self, context) -> np.ndarray:
        """The belief [μ; μ'; μ''] (3n) in ``context`` (this system's context)."""
        return self.GetOutputPort("belief").Eval(context)

    # --- scalar conversion -----------------------------------------------------------
    def _check_convertible(self, to: str) -> None:
        if not self._convertible:
            raise RuntimeError(
                f"AicController: blocks '{self._blocks}' are float-only, so it cannot convert to {to}; "
                "use the reference blocks: AicParams(blocks='reference') (scenario: aic.blocks: reference)")

    def ToAutoDiffXd(self):
        self._check_convertible("AutoDiffXd")
        return Diagram.ToAutoDiffXd(self)

    def ToSymbolic(self):
        self._check_convertible("symbolic Expression")
        return Diagram.ToSymbolic(self)


def _sized(value, n: int, name: str) -> np.ndarray:
    x = np.asarray(value, dtype=float).ravel()
    if x.size != n:
        raise ValueError(f"SetInitialBelief: {name} has {x.size} values; expected {n} (one per joint)")
    return x


def _check_choices(aic: AicParams, learning: LearningParams, applied_precision_input: bool) -> None:
    """One line naming the field for a choice the blocks cannot make."""
    if aic.blocks not in BLOCKS:
        raise ValueError(f"aic.blocks: '{aic.blocks}' is unknown; allowed: {list(BLOCKS)}")
    if aic.action_belief not in ACTION_BELIEFS:
        raise ValueError(f"aic.action_belief: '{aic.action_belief}' is unknown; allowed: {list(ACTION_BELIEFS)}")
    if learning.precision_update not in PRECISION_UPDATES:
        raise ValueError(f"learning.precision_update: '{learning.precision_update}' is unknown; "
                         f"allowed: {list(PRECISION_UPDATES)}")
    if aic.blocks == "linear" and learning.learn:
        raise ValueError(f"aic.blocks: 'linear' is the AIC without learning; needs learning.learn: [], "
                         f"got {list(learning.learn)}")
    if aic.blocks == "linear" and applied_precision_input:
        raise ValueError("applied_precision_input: the linear blocks bake the precision in; "
                         "allowed with aic.blocks 'fast' or 'reference'")


def _num_joints(num_joints, plant, what: str = "plant") -> int:
    """n from ``num_joints`` or ``plant`` (which must then have n positions and velocities)."""
    if plant is None:
        if num_joints is None:
            raise ValueError("AicController: give num_joints or plant")
        n = int(num_joints)
    else:
        n = plant.num_positions() if num_joints is None else int(num_joints)
        if not plant.num_positions() == plant.num_velocities() == n:
            raise ValueError(f"{what}: expected {n} positions and {n} velocities (one per joint, no floating "
                             f"base), got {plant.num_positions()} and {plant.num_velocities()}")
    if n < 1:
        raise ValueError(f"num_joints: expected ≥ 1, got {n}")
    return n
