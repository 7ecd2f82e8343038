"""Sensor faults injected between the sensor and the blocks that read it.

Each fault of a scenario's ``faults:`` list acts on one channel (``position`` = o,
``velocity`` = o') of some joints over the steps k with k_0 <= k < k_0 + K
(k_0 = start/h, K = duration/h, t_k = k h). With u the sensor's sample and y what
the blocks receive, per affected entry:

==============  ==============================================================
kind            y_k
==============  ==============================================================
``nan``         NaN (then rejected, see below)
``dropout``     NaN with probability ``magnitude`` per sample (a lost sample)
``stuck``       u_{k_0}: the reading freezes at its value at the fault's start
``outlier``     u_k + m s_k with probability 0.05 per sample, s_k = ±1, else u_k
``bias``        u_k + m
``drift``       u_k + m (k − k_0) h
``noise_burst`` u_k + m w_k,  w_k ~ N(0, 1)
==============  ==============================================================

Several faults on one entry would apply in list order, so one could hide another (a
``stuck`` listed after a ``nan`` replaces the NaN): :func:`overlapping_faults` finds such a
pair, and the scenario's validation refuses it. Then **every** non-finite y_k,
injected or coming from the sensor itself, is rejected and replaced by the last
delivered sample y_{k−1} (a dropout: hold the last sample), so no NaN or inf
reaches an estimator, a controller or Drake's PidController. The random draws
(s_k, w_k, which samples are lost) are made once, at construction, from a numpy
generator seeded with the scenario's seed and the fault's index: a run is
deterministic given its seed and independent of the sensor noise stream.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

OUTLIER_RATE = 0.05  # probability of a spike per sample inside an outlier fault's window


@dataclass
class _Fault:
    kind: str
    entries: np.ndarray  # indices into [o; o']
    k0: int
    k1: int  # first step after the window
    magnitude: float
    draws: np.ndarray | None  # (steps, entries): lost mask, spike, or unit normal


def _compile(fault, index, n, h, num_steps, seed) -> _Fault:
    offset = 0 if fault.channel == "position" else n
    entries = np.array([offset + j - 1 for j in fault.joints], dtype=int)
    k0 = int(round(fault.start / h))
    k1 = num_steps + 1 if np.isinf(fault.duration) else k0 + int(round(fault.duration / h))
    steps, m = max(0, min(k1, num_steps + 1) - k0), float(fault.magnitude)
    rng = np.random.default_rng([seed, index])
    draws = None
    if fault.kind == "dropout":
        draws = rng.random((steps, len(entries))) < m
    elif fault.kind == "outlier":
        spike = rng.random((steps, len(entries))) < OUTLIER_RATE
        draws = np.where(spike, m * rng.choice([-1.0, 1.0], size=(steps, len(entries))), 0.0)
    elif fault.kind == "noise_burst":
        draws = m * rng.standard_normal((steps, len(entries)))
    return _Fault(fault.kind, entries, k0, k1, m, draws)


class SensorFaults(LeafSystem):
    """Injects the scenario's sensor faults into [o; o'] and rejects non-finite samples.

    .. pydrake_system::

        name: sensor_faults
        input_ports:
        - observation
        output_ports:
        - observation
        - fault_active
        - sample_rejected

    Ports (n joints): input ``observation`` = the sensor's [o; o'] (2n); output
    ``observation`` = y, the faulted sample with non-finite entries replaced by the
    last delivered one (2n); ``fault_active`` (2n) = 1 where an injected fault's
    window is open at this step (the ground truth, for scoring a monitor);
    ``sample_rejected`` (2n) = 1 where this step's sample was non-finite and the
    last one was held instead. The formulas are in the module docstring.

    State (discrete, updated every ``time_step``): the last delivered sample (2n)
    and the readings frozen by ``stuck`` faults (2n). float only (no AutoDiffXd or
    symbolic version: a fault is an event, not a model to differentiate).

    Args:
        faults: the scenario's SensorFault entries.
        num_joints: n.
        time_step: h (s); fault starts and durations are whole multiples of it.
        num_steps: steps of the run (bounds the pre-drawn random numbers of open-ended faults).
        initial_observation: the sample held if the very first one is rejected (2n).
        seed: seeds the random draws of dropout, outlier and noise_burst faults.
    """

    def __init__(self, faults, num_joints, time_step, num_steps, initial_observation, seed=0):
        super().__init__()
        n, h = int(num_joints), float(time_step)
        self._n, self._h = n, h
        self._faults = [_compile(f, i, n, h, int(num_steps), int(seed)) for i, f in enumerate(faults)]
        self._input = self.DeclareVectorInputPort("observation", 2 * n)
        self._hold = self.DeclareDiscreteState(BasicVector(np.asarray(initial_observation, float)))
        self._frozen = self.DeclareDiscreteState(2 * n)
        self._cache = self.DeclareCacheEntry(
            "faulted sample, active and rejected masks",
            ValueProducer(allocate=lambda: AbstractValue.Make(None), calc=lambda c, v: v.set_value(self._evaluate(c))),
            prerequisites_of_calc={self.all_sources_ticket()},
        )
        ticket = {self._cache.ticket()}
        self.DeclareVectorOutputPort("observation", 2 * n, lambda c, o: o.SetFromVector(self._cache.Eval(c)[0]), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("fault_active", 2 * n, lambda c, o: o.SetFromVector(self._cache.Eval(c)[1]), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("sample_rejected", 2 * n, lambda c, o: o.SetFromVector(self._cache.Eval(c)[2]), prerequisites_of_calc=ticket)
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)

    def _evaluate(self, context):
        """(y, fault_active, sample_rejected) at this step."""
        u = self._input.Eval(context)
        k = int(round(context.get_time() / self._h))
        frozen = context.get_discrete_state(self._frozen).value()
        y, active = u.copy(), np.zeros(2 * self._n)
        for f in self._faults:
            i = k - f.k0
            if i < 0 or k >= f.k1:
                continue
            e = f.entries
            active[e] = 1.0
            if f.kind == "nan":
                y[e] = np.nan
            elif f.kind == "dropout":
                y[e] = np.where(f.draws[i], np.nan, y[e])
            elif f.kind == "stuck":
                y[e] = u[e] if i == 0 else frozen[e]
            elif f.kind in ("outlier", "noise_burst"):
                y[e] += f.draws[i]
            elif f.kind == "bias":
                y[e] += f.magnitude
            elif f.kind == "drift":
                y[e] += f.magnitude * i * self._h
        rejected = ~np.isfinite(y)
        if rejected.any():
            y = np.where(rejected, context.get_discrete_state(self._hold).value(), y)
        return y, active, rejected.astype(float)

    def _update(self, context, discrete_state):
        y = self._cache.Eval(context)[0]
        discrete_state.get_mutable_vector(self._hold).SetFromVector(y)
        k = int(round(context.get_time() / self._h))
        onsets = [f for f in self._faults if f.kind == "stuck" and f.k0 == k]
        if onsets:
            u = self._input.Eval(context)
            frozen = context.get_discrete_state(self._frozen).CopyToVector()
            for f in onsets:
                frozen[f.entries] = u[f.entries]
            discrete_state.get_mutable_vector(self._frozen).SetFromVector(frozen)


def overlapping_faults(faults, time_step: float):
    """The first two faults (i, j, joint, channel, start, end) with i < j that act on the
    same channel of the same joint at a common step, or None: their composition in list
    order would hide one of them (a ``stuck`` listed after a ``nan`` replaces the NaN)."""
    for j, b in enumerate(faults):
        for i, a in enumerate(faults[:j]):
            if a.channel != b.channel:
                continue
            common = sorted(set(a.joints) & set(b.joints))
            if not common:
                continue
            start = max(a.start, b.start)
            end = min(a.start + a.duration, b.start + b.duration)
            if end - start > 0.5 * time_step:
                return i, j, common[0], a.channel, start, end
    return None
