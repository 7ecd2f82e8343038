"""Fault detection from the free energy's sensory prediction errors and from the AIC's
own kinematic model.

**F's residuals.** Per channel c of [o; o'], the precision-weighted squared prediction
error P_c ε_c² (the term ½ P_c ε_c² of eq. (6), doubled), averaged over an exponential
window of time constant W::

    r_c ← r_c + (h/W) (P_c ε_c² − r_c)

This is the residual-and-threshold scheme of Baioumy, Pezzato, Ferrari, Hernández
Corbato and Hawes, "Fault-tolerant control of robot manipulators with sensory faults
using unbiased active inference" (ECC 2021), who threshold the sensory prediction errors
of F, with the sensor's precision as its health as in Baioumy et al., "Towards
stochastic fault-tolerant control using precision learning and active inference"
(2021). If ε_c were N(0, 1/P_c), W r_c / h would be close to χ²(W/h) with mean W/h, so
r_c ≈ 1; the AIC's precisions are tuning gains, not the sensors' noise, so the
thresholds are set from fault-free runs (the fault study, docs/faults.md, counts the
false alarms they give).

**The kinematic residual.** F's residuals cannot see a fault that the belief follows: a
reading that sticks or drifts slowly pulls μ with it and every prediction error stays
small. The AIC's generative model says more than that: the position is the integral of
the velocity (μ' is the derivative of μ). The plants step as q_{k+1} = q_k + h v_{k+1}
(Drake's discrete MultibodyPlant), so over a window of N = W_k/h steps a healthy sensor
gives, per joint j, ::

    d_j = o_k − o_{k−N} − h Σ_{i=k−N+1..k} o'_i  =  w_k − w_{k−N} − h Σ w'_i

(w, w' the sensor noise: standard deviation √(2σ² + N h² σ'²), 1.4e-4 at the shipped
σ = σ' = 1e-4 and N = 100). A joint is flagged when |d_j| exceeds ``kinematic_threshold``
(:func:`kinematic_threshold`: 14 of those standard deviations for the scenario's sensor
noise, at least 0.002).
A stuck position reading makes |d| grow as ∫v (caught once the joint moves by the
threshold within a window), a drift by its rate times W_k, a velocity bias by the bias
times W_k. The residual says that o and o' disagree, not which one lies: a kinematic
alarm flags **both** channels of the joint.

A channel is flagged when r_c exceeds its threshold or its joint's |d| exceeds the
kinematic threshold (both from ``arm_time`` on: the initial belief may be wrong on
purpose, as in the paper's msd, and d needs N samples), or when its sample was rejected
(non-finite, held by :class:`~drake_aic.faults.sensor_faults.SensorFaults`); it is
cleared when r_c falls below ``CLEAR_FRACTION`` of its threshold, |d| below that share
of its threshold, and the sample is valid.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

CLEAR_FRACTION = 0.25  # hysteresis: a flagged channel is cleared below this share of its threshold
KINEMATIC_WINDOW = 0.1  # s, W_k: the kinematic residual's window
KINEMATIC_THRESHOLD = 0.002  # m or rad on |d|: 14 σ of d at the shipped sensor noise (1e-4), and its floor
KINEMATIC_SIGMAS = 14.0  # the threshold in standard deviations of a healthy sensor's d
EXCLUDED_PRECISION = 1e-9  # what `exclude` leaves of a flagged channel's precision (−ln P stays finite)


def kinematic_threshold(noise_std, time_step: float, window: float = KINEMATIC_WINDOW) -> float:
    """The threshold on |d| for sensors of standard deviation ``noise_std`` (the largest
    entry, the same on o and o'): ``KINEMATIC_SIGMAS`` × √(2σ² + N h² σ²), N = W_k/h, never
    below ``KINEMATIC_THRESHOLD`` (what the shipped noise 1e-4 gives). A fixed 0.002 would
    be 1.4 σ at a noise of 1e-3, where every healthy step flags."""
    sigma = float(np.max(noise_std)) if np.size(noise_std) else 0.0
    h = float(time_step)
    steps = max(1, int(round(float(window) / h)))
    return max(KINEMATIC_THRESHOLD, KINEMATIC_SIGMAS * sigma * np.sqrt(2.0 + steps * h * h))


class FaultMonitor(LeafSystem):
    """Per-channel residuals, health and events from the estimator's prediction errors and
    the kinematic residual of the observation.

    .. pydrake_system::

        name: fault_monitor
        input_ports:
        - prediction_errors
        - sensory_precision
        - sample_rejected
        - observation
        output_ports:
        - residuals
        - kinematic_residuals
        - kinematic_alarm
        - channel_health
        - sensor_health
        - detections
        - stop_requested
        - sensory_precision

    Ports (n joints): ``prediction_errors`` = the estimator's [ε_o; ε_o'; ε_μ;
    ε_μ'] (4n; only the first 2n are read), ``sensory_precision`` = the learner's
    [diag Σ_o⁻¹; diag Σ_o'⁻¹] (2n), ``sample_rejected`` = SensorFaults' mask (2n),
    ``observation`` = [o; o'] as the blocks receive it (2n).
    Outputs (all state but the last): ``residuals`` r (2n); ``kinematic_residuals`` d
    (n); ``kinematic_alarm`` (n) = 1 where |d| flagged the joint; ``channel_health``
    (2n) = each channel's own evidence (F's residual, a rejected sample), without the
    kinematic alarm; ``sensor_health`` (2n) = 1 healthy, 0 flagged (by either); ``detections`` (2n) = per channel, how many times it
    has been flagged (the fault events); ``stop_requested`` (1) = 1 once any channel is
    flagged when ``response`` is ``safe_stop`` (latched); ``sensory_precision`` (2n) =
    the input precision with flagged channels set to ``EXCLUDED_PRECISION`` (what
    ``response: exclude`` feeds the estimator and the controller, so neither the belief
    nor the action law acts on that channel).

    Updated every ``time_step`` seconds: flags decided at step k are seen from step
    k + 1. float only.

    Args:
        num_joints: n.
        time_step: h (s).
        window: W (s), the time constant of F's residuals.
        threshold: [position, velocity] thresholds on r.
        response: ``none``, ``exclude`` or ``safe_stop``.
        arm_time: residuals flag a channel only from this time (s) on.
        kinematic_window: W_k (s), the kinematic residual's window (a whole number of steps).
        kinematic_threshold: on |d| (m or rad); ``inf`` turns the kinematic check off.
    """

    def __init__(self, num_joints, time_step, window, threshold, response="none", arm_time=0.0,
                 kinematic_window=KINEMATIC_WINDOW, kinematic_threshold=np.inf):
        super().__init__()
        n = int(num_joints)
        self._n, self._h, self._rate = n, float(time_step), float(time_step) / float(window)
        self._threshold = np.repeat(np.asarray(threshold, float), n)
        self._safe_stop = response == "safe_stop"
        self._arm_time = float(arm_time)
        self._steps = max(1, int(round(float(kinematic_window) / self._h)))
        self._kin_threshold = float(kinematic_threshold)
        self._errors = self.DeclareVectorInputPort("prediction_errors", 4 * n)
        self._precision = self.DeclareVectorInputPort("sensory_precision", 2 * n)
        self._rejected = self.DeclareVectorInputPort("sample_rejected", 2 * n)
        self._observation = self.DeclareVectorInputPort("observation", 2 * n)
        self._residuals = self.DeclareDiscreteState(2 * n)
        self._kinematic = self.DeclareDiscreteState(n)
        self._alarm = self.DeclareDiscreteState(n)
        self._health_f = self.DeclareDiscreteState(BasicVector(np.ones(2 * n)))
        self._health = self.DeclareDiscreteState(BasicVector(np.ones(2 * n)))
        self._detections = self.DeclareDiscreteState(2 * n)
        self._stop = self.DeclareDiscreteState(1)
        # The last N positions o and velocity increments h o' (ring buffers) and the sample count.
        self._positions = self.DeclareDiscreteState(self._steps * n)
        self._increments = self.DeclareDiscreteState(self._steps * n)
        self._count = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("residuals", self._residuals)
        self.DeclareStateOutputPort("kinematic_residuals", self._kinematic)
        self.DeclareStateOutputPort("kinematic_alarm", self._alarm)
        self.DeclareStateOutputPort("channel_health", self._health_f)
        self.DeclareStateOutputPort("sensor_health", self._health)
        self.DeclareStateOutputPort("detections", self._detections)
        self.DeclareStateOutputPort("stop_requested", self._stop)
        self.DeclareVectorOutputPort(
            "sensory_precision",
            2 * n,
            self._calc_gated,
            prerequisites_of_calc={self._precision.ticket(), self.discrete_state_ticket(self._health)},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._update)

    def _calc_gated(self, context, output):
        health = context.get_discrete_state(self._health).value()
        output.SetFromVector(np.where(health > 0.5, self._precision.Eval(context), EXCLUDED_PRECISION))

    def _kinematic_update(self, context, discrete_state):
        """d_k = o_k − o_{k−N} − h Σ o'_{k−N+1..k}; updates the ring buffers. Returns (d, full)."""
        n, N = self._n, self._steps
        y = self._observation.Eval(context)
        count = int(context.get_discrete_state(self._count).value()[0])
        slot = count % N
        positions = context.get_discrete_state(self._positions).CopyToVector().reshape(N, n)
        increments = context.get_discrete_state(self._increments).CopyToVector().reshape(N, n)
        full = count >= N
        d = np.zeros(n)
        if full:
            d = y[:n] - positions[slot] - (increments.sum(axis=0) - increments[slot] + self._h * y[n:])
        positions[slot], increments[slot] = y[:n], self._h * y[n:]
        discrete_state.get_mutable_vector(self._positions).SetFromVector(positions.ravel())
        discrete_state.get_mutable_vector(self._increments).SetFromVector(increments.ravel())
        discrete_state.get_mutable_vector(self._count).SetFromVector([count + 1])
        return d, full

    def _update(self, context, discrete_state):
        n = self._n
        eps = self._errors.Eval(context)[: 2 * n]
        p = self._precision.Eval(context)
        rejected = self._rejected.Eval(context) > 0.5
        r = context.get_discrete_state(self._residuals).value()
        # A rejected sample carries no information: its residual is not updated.
        r_new = np.where(rejected, r, r + self._rate * (p * eps * eps - r))
        armed = context.get_time() >= self._arm_time - 1e-9
        health_f = context.get_discrete_state(self._health_f).value()
        flagged = rejected | (armed & ~(r_new <= self._threshold))  # a NaN residual counts as flagged
        cleared = ~rejected & (r_new < CLEAR_FRACTION * self._threshold)
        new_health_f = np.where(flagged, 0.0, np.where(cleared, 1.0, health_f))
        # The kinematic residual, per joint; a joint's alarm flags both of its channels.
        d, full = self._kinematic_update(context, discrete_state)
        alarm = context.get_discrete_state(self._alarm).value() > 0.5
        size = np.abs(d)
        raised = armed & full & ~(size <= self._kin_threshold)
        lowered = size < CLEAR_FRACTION * self._kin_threshold
        new_alarm = np.where(raised, True, np.where(lowered, False, alarm))
        new_health = np.where(np.tile(new_alarm, 2), 0.0, new_health_f)
        health = context.get_discrete_state(self._health).value()
        discrete_state.get_mutable_vector(self._residuals).SetFromVector(r_new)
        discrete_state.get_mutable_vector(self._kinematic).SetFromVector(d)
        discrete_state.get_mutable_vector(self._alarm).SetFromVector(new_alarm.astype(float))
        discrete_state.get_mutable_vector(self._health_f).SetFromVector(new_health_f)
        discrete_state.get_mutable_vector(self._health).SetFromVector(new_health)
        onsets = (health > 0.5) & (new_health < 0.5)
        if onsets.any():
            counts = context.get_discrete_state(self._detections).value()
            discrete_state.get_mutable_vector(self._detections).SetFromVector(counts + onsets)
            if self._safe_stop:
                discrete_state.get_mutable_vector(self._stop).SetFromVector([1.0])

    def get_stop_requested(self, context) -> bool:
        """Whether a safe stop has been requested (``context``: this block's own)."""
        return bool(context.get_discrete_state(self._stop).value()[0] > 0.5)


def _windows(mask: np.ndarray):
    """(start, stop) index pairs of the runs of True in a 1-D mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(int)) != 0)
    return list(zip(edges[::2], edges[1::2]))


def fault_summary(t, fault_active, sensor_health, *, late=0.0, kinematic_alarm=None) -> dict:
    """Detections, detection delays, late flags and false alarms from the logged masks
    (2n × N samples; ``kinematic_alarm`` n × N).

    A fault window (a run of samples where a channel's fault is active) is *detected* if
    its channel is flagged (health 0) at a sample of the window or at the one sample
    after it: the monitor's health is its state, so the flag decided at a step is logged
    one sample later (the *grace*, ``detection_grace`` in the result, is exactly that
    one logged sample, no more). Its *delay* runs from the window's first sample to the
    first such flag (0 if the channel was already flagged). A window not detected is
    *missed*, even if its channel is flagged later: a flag that starts within ``late``
    seconds after the window's grace (a reading that jumps back when a bias, drift or
    stuck fault ends) is a *late flag*, neither a detection nor a false alarm. Any
    other flag onset is a *false alarm*, unless a fault is active (or just ended, as
    above) on the other channel of the same joint: the kinematic residual flags both
    channels of a joint.
    """
    health = np.asarray(sensor_health) > 0.5
    active = np.asarray(fault_active) > 0.5
    channels, samples = health.shape
    n = channels // 2
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    late_samples = int(round(late / dt)) if dt > 0 else 0
    onsets = np.zeros_like(health)
    onsets[:, 0] = ~health[:, 0]
    onsets[:, 1:] = health[:, :-1] & ~health[:, 1:]
    explained = np.zeros_like(health)  # samples where a flag onset has a fault behind it
    delays, windows, missed, late_flags = [], 0, 0, 0
    by_channel = {"position": {"windows": 0, "detected": 0}, "velocity": {"windows": 0, "detected": 0}}
    for c in range(channels):
        name = "position" if c < n else "velocity"
        for start, stop in _windows(active[c]):
            windows += 1
            by_channel[name]["windows"] += 1
            graced = min(samples, stop + 1)
            after = min(samples, graced + late_samples)
            for channel in (c, (c + n) % channels):
                explained[channel, start:after] = True
            flagged = np.flatnonzero(~health[c, start:graced])
            if len(flagged):
                by_channel[name]["detected"] += 1
                delays.append(float(t[start + flagged[0]] - t[start]))
            else:
                missed += 1
                late_flags += int(np.count_nonzero(onsets[c, graced:after]))
    false_alarms = int(np.count_nonzero(onsets & ~explained))
    summary = {
        "fault_windows": windows,
        "detected": len(delays),
        "missed": missed,
        "late_flags": late_flags,
        "detection_delay_max": max(delays) if delays else None,
        "detection_delay_mean": float(np.mean(delays)) if delays else None,
        "detection_grace": dt,
        "false_alarms": false_alarms,
        "detection_events": int(np.count_nonzero(onsets)),
        "by_channel": by_channel,
    }
    if kinematic_alarm is not None:
        alarm = np.asarray(kinematic_alarm) > 0.5
        summary["kinematic_alarms"] = int(np.count_nonzero(alarm[:, :1]) + np.count_nonzero(alarm[:, 1:] & ~alarm[:, :-1]))
    return summary


def late_flag_window(scenario) -> float:
    """The ``late`` of :func:`fault_summary` for a scenario: twice the longer of its two
    residual windows (F's time constant W and the kinematic window W_k), the time a
    reading that jumps back when its fault ends keeps either residual up."""
    return 2.0 * max(scenario.faults.window, KINEMATIC_WINDOW)
