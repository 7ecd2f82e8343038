"""The safe stop of ``fault_response: safe_stop``: hold the arm with joint damping."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_aic.faults.finite_guard import observation_labels
from drake_aic.runs.status import StopRequest

SAFE_STOP_HOLD = 1.0  # s the arm is held after a safe stop before simulate() ends the run


class SafeHold(LeafSystem):
    """Passes the controller's torque until a stop is requested, then holds the arm.

    .. pydrake_system::

        name: safe_stop
        input_ports:
        - command
        - observation
        - stop_requested
        - sensor_health
        output_ports:
        - actuation

    Ports (n joints): ``command`` = the controller's torque (n), ``observation`` =
    [o; o'] as the blocks receive it (2n), ``stop_requested`` (1) and
    ``sensor_health`` (2n) from the FaultMonitor (its ``channel_health``: a channel's own
    evidence, F's residual or a rejected sample, not the kinematic alarm, which flags both
    channels of a joint without knowing which one lies). ``actuation`` = ``command`` while
    ``stop_requested`` is 0, else joint damping τ = −D o' on the joints whose
    velocity channel is healthy and 0 on the others (a flagged velocity reading is
    not trusted). On the Panda the gravity compensation is added after this block
    (``torque_sum``), so the held arm gets gravity compensation plus damping; the
    mass-spring-damper has no gravity along its joint. No state; float only.

    Args:
        num_joints: n.
        damping: D (n or scalar), Ns/m or Nms/rad.
    """

    def __init__(self, num_joints, damping):
        super().__init__()
        n = int(num_joints)
        self._n = n
        self._damping = np.broadcast_to(np.asarray(damping, float), (n,)).copy()
        self._command = self.DeclareVectorInputPort("command", n)
        self._observation = self.DeclareVectorInputPort("observation", 2 * n)
        self._stop = self.DeclareVectorInputPort("stop_requested", 1)
        self._health = self.DeclareVectorInputPort("sensor_health", 2 * n)
        self.DeclareVectorOutputPort("actuation", n, self._calc)

    def _calc(self, context, output):
        if self._stop.Eval(context)[0] < 0.5:
            output.SetFromVector(self._command.Eval(context))
            return
        n = self._n
        velocity = self._observation.Eval(context)[n:]
        healthy = self._health.Eval(context)[n:] > 0.5
        output.SetFromVector(np.where(healthy, -self._damping * velocity, 0.0))


def safe_stop_check(monitor, hold: float = SAFE_STOP_HOLD):
    """A stop check for ``AicDiagram.stop_checks``: status ``fault_stopped`` ``hold`` seconds
    after ``monitor`` (the FaultMonitor) first requested the safe stop."""
    stopped_at = []

    def check(root_context):
        t = root_context.get_time()
        if not stopped_at and monitor.get_stop_requested(monitor.GetMyContextFromRoot(root_context)):
            stopped_at.append(t)
        if stopped_at and t >= stopped_at[0] + hold - 1e-9:
            return StopRequest(
                "fault_stopped",
                f"sensor fault detected; arm held (joint damping, plus gravity compensation on the Panda) "
                f"from t = {stopped_at[0]:.3f} s, run ended {hold:g} s later",
            )
        return None

    return check


def belief_limit_check(belief, num_joints: int, lower, upper):
    """A stop check for ``AicDiagram.stop_checks`` (``faults.belief_limit_stop``): status
    ``fault_stopped`` at the first step where the belief μ (the first n entries of the
    output port ``belief``) of a joint is outside [``lower``, ``upper``], the plant's joint
    limits. A belief that leaves the robot's range is no state of the robot: whatever
    dragged it there (a faulty reading the monitor did not flag), the run stops."""
    n = int(num_joints)
    lower, upper = np.asarray(lower, float)[:n], np.asarray(upper, float)[:n]
    system = belief.get_system()

    def check(root_context):
        mu = belief.Eval(system.GetMyContextFromRoot(root_context))[:n]
        outside = np.flatnonzero(~((mu >= lower) & (mu <= upper)))
        if len(outside) == 0:
            return None
        j = int(outside[0])
        return StopRequest(
            "fault_stopped",
            f"belief left the joint limits at t = {root_context.get_time():.3f} s: joint {j + 1} μ = {mu[j]:.4g} outside "
            f"[{lower[j]:.4g}, {upper[j]:.4g}] (faults.belief_limit_stop)",
        )

    return check


def sensor_loss_check(sample_rejected, num_joints: int, duration: float, time_step: float):
    """A stop check for ``AicDiagram.stop_checks`` (``faults.sensor_loss_stop``): status
    ``fault_stopped`` once a channel of [o; o'] (the output port ``sample_rejected`` of
    :class:`~drake_aic.faults.sensor_faults.SensorFaults`, 1 where the sample was rejected
    and the last valid one held) has been rejected at every step for ``duration`` seconds.
    A channel that gives nothing for that long is a lost sensor: its joint is driven blind."""
    n = int(num_joints)
    labels = observation_labels(n)
    system = sample_rejected.get_system()
    since = np.full(2 * n, np.nan)  # time of the first rejected sample of the current run of rejections
    tolerance = 0.5 * float(time_step)

    def check(root_context):
        t = root_context.get_time()
        rejected = sample_rejected.Eval(system.GetMyContextFromRoot(root_context)) > 0.5
        since[~rejected] = np.nan
        since[rejected & np.isnan(since)] = t
        lost = np.flatnonzero(rejected & (t - since >= duration - tolerance))
        if len(lost) == 0:
            return None
        c = int(lost[0])
        return StopRequest(
            "fault_stopped",
            f"sensor lost: {labels[c]} gave no valid sample from t = {since[c]:.3f} s to t = {t:.3f} s "
            f"(faults.sensor_loss_stop: {duration:g} s)",
        )

    return check
