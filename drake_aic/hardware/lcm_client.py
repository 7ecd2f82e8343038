"""``drake-aic drive``: the scenario's controller as a torque client of a Panda LCM driver.

::

    LcmInterfaceSystem (free_running only)
    PANDA_STATUS ─▶ status_subscriber (C++) ─▶ PandaStatusReceiver ─▶ measured [q; q̇] ─┐
                 └▶ status_record (Python) ──────────────────────────────▶ status_check ◀┘
    status_check.estimated_state ─▶ controller ─▶ command_limiter ─▶ PandaCommandSender(kTorque)
                                      ▲ desired_state [μ_d; 0]            ─▶ command_publisher ─▶ PANDA_COMMAND

The same status arrives on two subscribers of one channel: Drake's C++ one feeds
``PandaStatusReceiver`` (what the controller reads), a Python one gives ``status_check`` the
fields the receiver does not output (``utime``, ``robot_mode``, ``num_joints``), in the same
event. ``status_check`` passes [q; q̇] on, or raises :class:`StatusFault` (the run ends
``fault_stopped``, no command is computed from that status, and nothing more is sent, so the
driver falls back to its hold within its expiry) when the status is older than
``stale_after`` (or the client's clock that far behind it), has another joint count, a robot
mode that does not execute torques, a non-finite value, or a position outside the joint
limits. ``command_limiter`` is Franka's
effort limits and 1000 N·m/s rate limit on the torque sent (the
:class:`~drake_aic.plants.torque_limiter.TorqueLimiter`), its limited steps counted.
Torques exclude gravity: the robot adds it.

Loop modes (:data:`LOOPS`):

* ``status_driven`` (the default, as TRI's robot-plan-runner): the client's time follows the
  driver's. The loop waits for a status, then advances the diagram to that status's
  ``utime`` rounded to the 1 ms grid (:func:`grid_tick`): one control step per status, the
  command stamped with the status's time. No status for ``stale_after`` of wall time stops
  the run, and so does falling more than ``stale_after`` behind the newest status.
* ``free_running``: the diagram runs on its own 1 ms clock paced at real time, started at the
  wall clock, so ``PandaCommandSender`` stamps ``utime`` with the wall time; an
  ``LcmInterfaceSystem`` polls the bus between steps and each step uses the newest status.

Either way a real driver accepts the commands (``|now − utime|`` within ``--expire_sec``), and
the command computed from the status of tick k reaches the joints at tick k + 1.
"""

import dataclasses
import functools
import math
import signal
import struct
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.manipulation import PandaCommandSender, PandaControlMode, PandaStatusReceiver
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer

from drake_aic.hardware.protocol import (
    COMMAND_CHANNEL, STATUS_CHANNEL, FrozenStatus, decode_status, make_status, lcmt_panda_command, lcmt_panda_status, status_problem,
)

__all__ = ["LOOPS", "ClientConfig", "CommandProbe", "LcmClient", "StartRefused", "StatusCheck", "StatusFault",
           "StatusTap", "WallBus", "add_lcm_client", "drive", "grid_tick", "warm_up"]

LOOPS = ("status_driven", "free_running")


class StatusFault(RuntimeError):
    """A status the client must not compute a command from (message: what and when)."""


class StartRefused(ValueError):
    """``drive`` will not start: no status, or one that a torque client cannot use (one line)."""


@dataclass
class ClientConfig:
    """The client's options.

    Attributes:
        loop: one of :data:`LOOPS`.
        start_timeout: s of wall time to wait for the first status before refusing to start.
        stale_after: a status older than this (s) stops the run (``fault_stopped``).
        status_channel, command_channel: the LCM channels.
    """

    loop: str = "status_driven"
    start_timeout: float = 5.0
    stale_after: float = 0.02
    status_channel: str = STATUS_CHANNEL
    command_channel: str = COMMAND_CHANNEL

    def __post_init__(self):
        if self.loop not in LOOPS:
            raise ValueError(f"loop: '{self.loop}' is unknown; allowed: {list(LOOPS)}")
        for name in ("start_timeout", "stale_after"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: {value!r} is out of range; allowed: 0 < value < inf s")


class StatusCheck(LeafSystem):
    """[q; q̇] from the driver's status, or :class:`StatusFault`.

    .. pydrake_system::

        name: status_check
        input_ports:
        - lcmt_panda_status
        - measured_state
        output_ports:
        - estimated_state

    ``lcmt_panda_status`` is the Python message (for ``utime``, ``robot_mode`` and
    ``num_joints``, checked before ``measured_state`` is read, because Drake's
    ``PandaStatusReceiver`` throws on a wrong joint count); ``measured_state`` is the
    receiver's [q; q̇]. Raises when no status has arrived, when it has another joint count
    or a robot mode other than move, when ``|time − utime| > stale_after`` (too old, or the
    client's clock behind the driver's: its commands would expire), when a value is
    non-finite, or when q is outside [lower, upper].

    Args:
        num_joints: n.
        lower, upper: the joint position limits (n).
        stale_after: s.
    """

    def __init__(self, *, num_joints: int, lower, upper, stale_after: float):
        super().__init__()
        n = self._n = int(num_joints)
        self._lower, self._upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self._stale = float(stale_after)
        self._status = self.DeclareAbstractInputPort("lcmt_panda_status", AbstractValue.Make(FrozenStatus()))
        self._measured = self.DeclareVectorInputPort("measured_state", 2 * n)
        self.DeclareVectorOutputPort("estimated_state", 2 * n, self._calc, prerequisites_of_calc={
            self._status.ticket(), self._measured.ticket(), self.time_ticket()})

    def _calc(self, context, output):
        t, status = context.get_time(), self._status.Eval(context)
        if status.num_joints == 0:
            raise StatusFault(f"no status received at t = {t:.6f} s")
        problem = status_problem(status, self._n)
        if problem is not None:
            raise StatusFault(f"status of utime {status.utime}: {problem}")
        age = t - status.utime * 1e-6
        if age > self._stale:
            raise StatusFault(f"stale status: the newest (utime {status.utime}) is {age * 1e3:.1f} ms old, "
                              f"above stale_after = {self._stale * 1e3:g} ms")
        if age < -self._stale:  # the client's clock lags the driver's: its commands would expire
            raise StatusFault(f"the client is {-age * 1e3:.1f} ms behind the driver's clock (status utime "
                              f"{status.utime}), above stale_after = {self._stale * 1e3:g} ms: it computes slower "
                              "than the driver ticks")
        x = self._measured.Eval(context)
        q = x[: self._n]
        outside = np.flatnonzero((q < self._lower) | (q > self._upper))
        if outside.size:
            j = int(outside[0])
            raise StatusFault(f"joint {j + 1} position {q[j]:.4f} rad is outside its limits "
                              f"[{self._lower[j]:.4f}, {self._upper[j]:.4f}] (status utime {status.utime})")
        output.SetFromVector(x)


class CommandProbe(LeafSystem):
    """Records, at each command publish, the wall time and the status it was computed from.

    .. pydrake_system::

        name: command_probe
        input_ports:
        - lcmt_panda_status

    Added right after ``command_publisher`` with the same period, so its publish event runs
    just after the command went out (a Diagram dispatches simultaneous publishes in the
    order its systems were added). Arrays of the first ``capacity`` publishes:
    ``status_utime`` (µs, of the status on its input, the one the command was computed
    from) and ``sent`` (wall clock, s); ``count`` of them filled.
    """

    def __init__(self, *, time_step: float, capacity: int):
        super().__init__()
        self._status = self.DeclareAbstractInputPort("lcmt_panda_status", AbstractValue.Make(FrozenStatus()))
        self.status_utime = np.zeros(capacity, dtype=np.int64)
        self.sent = np.zeros(capacity)
        self.count = 0
        self.DeclarePeriodicPublishEvent(time_step, 0.0, self._record)

    def _record(self, context):
        if self.count < self.sent.size:
            self.sent[self.count] = time.time()
            self.status_utime[self.count] = self._status.Eval(context).utime
            self.count += 1


@dataclass
class LcmClient:
    """The client's diagram and what :func:`drive` reads from it."""

    diagram: object
    scenario: object
    channels: object = None  # every logged signal through one log (drake_aic.runs.channels.ChannelLog)
    probe: CommandProbe = None
    stop_checks: list = field(default_factory=list)

    def system(self, name):
        return self.diagram.GetSubsystemByName(name)


def _add_controller(builder, scenario, estimated_state, mu_d):
    """The scenario's controller on ``estimated_state`` [q; q̇] and the target ``mu_d``, as
    :func:`drake_aic.runs.diagram.build_diagram` adds it (``aic``, with its learning; Drake's
    ``pid``, ``pd``, ``inverse_dynamics``; ``none``: zero torque); returns (actuation port,
    signals to log)."""
    from types import SimpleNamespace

    from drake_aic.runs import diagram as d

    s = scenario
    if s.controller == "aic":
        controller, _ = d.add_aic_controller(builder, s, estimated_state, mu_d)
        signals = {name: controller.GetOutputPort(name)
                   for name in ("belief", "clipped_steps", "sensory_precision", "tau_inverse")}
        return controller.get_output_port_actuation(), signals
    if s.controller == "none":
        return d._add_zero_action(builder, s), {}
    if s.controller == "inverse_dynamics":  # its own model of the Panda (the plant is the robot)
        controller = d.add_inverse_dynamics_controller(builder, s, SimpleNamespace(plant=None), estimated_state, mu_d)
        return controller.get_output_port_control(), {}
    return d.add_drake_pid(builder, s, estimated_state, mu_d).get_output_port_control(), {}


@functools.lru_cache(maxsize=None)
def joint_limits(time_step: float):
    """(lower, upper) position limits of the Panda model (rad): parsing it takes a second,
    so :func:`drive` does it before it waits for the driver."""
    from drake_aic.plants.panda import make_panda_plant

    plant = make_panda_plant(time_step=time_step, geometry="none")
    return plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()


def warm_up(scenario, config: ClientConfig) -> None:
    """Builds and steps the client once on a private ``memq://`` bus, on a status at the
    scenario's initial state: the first build parses the Panda model (its joint limits) and
    the first step loads the controller's compiled kernels (together 2–4 s here), which must
    not happen while a driver's statuses arrive."""
    from pydrake.lcm import DrakeLcm

    lcm, n = DrakeLcm("memq://"), scenario.num_joints
    builder = DiagramBuilder()
    add_lcm_client(builder, scenario, lcm, dataclasses.replace(config, loop="status_driven"), capacity=4)
    simulator = Simulator(builder.Build())
    lcm.Publish(config.status_channel, make_status(0, scenario.per_joint("robot.initial_position"), np.zeros(n)).encode())
    lcm.HandleSubscriptions(0)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.run.time_step)


def add_lcm_client(builder, scenario, lcm, config: ClientConfig = ClientConfig(), *, start_time: float = 0.0,
                   capacity: int | None = None) -> LcmClient:
    """Adds the client to ``builder`` (see the module docstring); the caller builds it."""
    from drake_aic.plants.panda import PANDA_EFFORT_LIMITS
    from drake_aic.plants.torque_limiter import PANDA_TORQUE_RATE_LIMIT, TorqueLimiter
    from drake_aic.runs.targets import add_target_source

    s, n, h = scenario, scenario.num_joints, scenario.run.time_step
    if config.loop == "free_running":
        builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    cpp = builder.AddNamedSystem("status_subscriber", LcmSubscriberSystem.Make(
        config.status_channel, lcmt_panda_status, lcm, use_cpp_serializer=True))
    record = builder.AddNamedSystem("status_record", LcmSubscriberSystem.Make(config.status_channel, FrozenStatus, lcm))
    receiver = builder.AddNamedSystem("status_receiver", PandaStatusReceiver(n))
    builder.Connect(cpp.get_output_port(), receiver.get_input_port())
    measured = builder.AddNamedSystem("measured_state", Multiplexer([n, n]))
    builder.Connect(receiver.GetOutputPort("position_measured"), measured.get_input_port(0))
    builder.Connect(receiver.GetOutputPort("velocity_measured"), measured.get_input_port(1))
    lower, upper = joint_limits(h)
    check = builder.AddNamedSystem("status_check", StatusCheck(
        num_joints=n, lower=lower, upper=upper, stale_after=config.stale_after))
    builder.Connect(record.get_output_port(), check.GetInputPort("lcmt_panda_status"))
    builder.Connect(measured.get_output_port(), check.GetInputPort("measured_state"))
    estimated = check.GetOutputPort("estimated_state")
    target = add_target_source(builder, s, start_time=start_time)
    actuation, signals = _add_controller(builder, s, estimated, target)
    limiter = builder.AddNamedSystem("command_limiter", TorqueLimiter(
        effort_limits=PANDA_EFFORT_LIMITS[:n], rate_limit=PANDA_TORQUE_RATE_LIMIT, time_step=h))
    builder.Connect(actuation, limiter.get_torque_request_input_port())
    sender = builder.AddNamedSystem("command_sender", PandaCommandSender(n, PandaControlMode.kTorque))
    builder.Connect(limiter.get_torque_output_port(), sender.get_torque_input_port())
    publisher = builder.AddNamedSystem("command_publisher", LcmPublisherSystem.Make(
        config.command_channel, lcmt_panda_command, lcm, publish_period=h, use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    capacity = capacity or s.num_steps + 2
    probe = builder.AddNamedSystem("command_probe", CommandProbe(time_step=h, capacity=capacity))
    builder.Connect(record.get_output_port(), probe.get_input_port())
    signals.update(state=estimated, target=target, actuation=actuation,
                   torque_command=limiter.get_torque_output_port(),
                   torque_limit_counts=limiter.get_limit_counts_output_port())
    from drake_aic.runs.channels import ChannelLog

    channels = ChannelLog(builder, signals, publish_period=h * s.log_every, num_joints=n)
    return LcmClient(diagram=None, scenario=s, channels=channels, probe=probe)


class StatusTap:
    """The statuses on ``channel``, off the bus (a Python subscription on ``lcm``, which
    lives as long as ``lcm``): their count, the newest (bytes), and the ``utime`` of each of
    the first ``capacity`` (read from the encoding: the int64 after the 8-byte fingerprint)."""

    def __init__(self, lcm, channel: str, capacity: int = 0):
        self.count, self.latest = 0, None
        self.utimes = np.zeros(capacity, dtype=np.int64)
        lcm.Subscribe(channel, self._handle)

    def _handle(self, data: bytes) -> None:
        self.latest_utime = struct.unpack_from(">q", data, 8)[0]
        if self.count < self.utimes.size:
            self.utimes[self.count] = self.latest_utime
        self.count += 1
        self.latest = data

    def status(self) -> lcmt_panda_status:
        return decode_status(self.latest)


class WallBus:
    """The bus of a real driver: waits in wall time, reads the wall clock.

    ``wait(timeout)`` polls the LCM until a status newer than the last one seen arrives
    (True) or ``timeout`` s pass (False); ``tick()`` does nothing (the free-running loop's
    ``LcmInterfaceSystem`` polls the bus); ``clock()`` is ``time.time()``.
    (:class:`drake_aic.hardware.loopback.LockstepBus` steps a simulated driver instead.)
    """

    def __init__(self, lcm, tap: StatusTap):
        self.lcm, self.tap = lcm, tap

    def wait(self, timeout: float) -> bool:
        seen, deadline = self.tap.count, time.monotonic() + timeout
        while self.tap.count == seen:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.lcm.HandleSubscriptions(max(1, int(math.ceil(left * 1000))))
        return True

    def tick(self) -> None:
        pass

    def clock(self) -> float:
        return time.time()


def check_first_status(tap: StatusTap, config: ClientConfig, num_joints: int, url: str) -> lcmt_panda_status:
    """The status a client may start on; :class:`StartRefused` (one line) otherwise."""
    if tap.latest is None:
        raise StartRefused(f"no {config.status_channel} status within {config.start_timeout:g} s on {url}; is the "
                           "driver running (drake-aic sim-driver, or drake-franka-driver --control_mode=torque)?")
    status = tap.status()
    problem = status_problem(status, num_joints)
    if problem is not None:
        raise StartRefused(f"{config.status_channel}: {problem}; nothing was sent")
    return status


def grid_tick(utime: int, time_step: float) -> int:
    """``utime`` (µs) rounded to the control grid: the n of the tick n·h nearest to it. Times
    are always formed as n·h, the product Drake forms for its periodic events (start + k·h
    can differ from it in the last bit, and then a step would be missed at wall-clock times)."""
    step_us = int(round(time_step * 1e6))
    return (int(utime) + step_us // 2) // step_us


def drive(scenario, lcm, config: ClientConfig = ClientConfig(), *, bus=None):
    """Runs the scenario's controller against the driver on ``lcm`` for ``duration`` s.

    Refuses to start (:class:`StartRefused`) without a usable status within
    ``start_timeout``. Returns a :class:`~drake_aic.runs.simulate.Run` whose status is
    ``complete``, ``fault_stopped`` (a :class:`StatusFault`, or no status for
    ``stale_after`` in the status-driven loop) or ``interrupted`` (SIGINT/SIGTERM; see
    :func:`drake_aic.runs.signals.stop_on_signals`); in each case nothing is sent afterwards.
    ``bus`` (default :class:`WallBus`) is how the loop waits and reads the clock.
    """
    from drake_aic.runs.signals import received, stop_requested
    from drake_aic.runs.simulate import Run, collect, summarize

    s, h = scenario, scenario.run.time_step
    if s.robot.plant != "panda":
        raise ValueError(f"plant: drive needs plant: panda (the Panda protocol), got '{s.robot.plant}'")
    warm_up(s, config)  # numba loads its kernels on their first call: not while statuses arrive
    tap = StatusTap(lcm, config.status_channel, capacity=2 * s.num_steps + 1000)
    bus = bus or WallBus(lcm, tap)
    bus.tap = tap
    bus.wait(config.start_timeout)
    first = check_first_status(tap, config, s.num_joints, lcm.get_lcm_url())
    free = config.loop == "free_running"
    # The client starts on the control grid: at the status's time (status-driven) or now.
    n0 = grid_tick(first.utime if not free else int(bus.clock() * 1e6), h)
    builder = DiagramBuilder()
    client = add_lcm_client(builder, s, lcm, config, start_time=n0 * h)
    client.diagram = builder.Build()
    if not bus.wait(config.stale_after):  # the subscribers just made need a status of their own
        raise StartRefused(f"{config.status_channel}: the statuses stopped after the first one; nothing was sent")
    n0 = grid_tick(tap.status().utime if not free else int(bus.clock() * 1e6), h)
    start = n0 * h
    context = client.diagram.CreateDefaultContext()
    context.SetTime(start)
    simulator = Simulator(client.diagram, context)
    if free and isinstance(bus, WallBus):
        simulator.set_target_realtime_rate(1.0)
    stop, k = None, 0
    try:
        simulator.Initialize()
        while k < s.num_steps:
            if stop_requested():
                stop = ("interrupted", f"{signal.Signals(received()).name} received at "
                        f"t = {k * h:.6g} s")
                break
            if free:
                bus.tick()
                k += 1
            elif not bus.wait(config.stale_after):
                stop = ("fault_stopped", f"no status for {config.stale_after * 1e3:g} ms after t = {k * h:.6g} s")
                break
            else:
                newest = grid_tick(tap.latest_utime, h) - n0
                if (newest - k) * h > config.stale_after:
                    stop = ("fault_stopped", f"the client fell {(newest - k) * h * 1e3:.0f} ms behind the statuses at "
                            f"t = {k * h:.6g} s (above stale_after = {config.stale_after * 1e3:g} ms): it computes "
                            "slower than the driver ticks")
                    break
                k = max(k, min(s.num_steps, newest))
            simulator.AdvanceTo((n0 + k) * h)
    except StatusFault as e:
        stop = ("fault_stopped", str(e))
    data = collect(client, context)
    data["t"] = data["t"] - start
    summary = summarize(s, data, *(stop or ("complete", "")))
    summary["lcm"] = lcm_summary(client, tap, lcm, config, start, start + k * h)
    return Run(scenario=s, data=data, summary=summary)


def lcm_summary(client: LcmClient, tap: StatusTap, lcm, config: ClientConfig, start: float, end: float) -> dict:
    """The run's ``lcm`` entry of ``summary.json``: the bus, the loop, the commands sent and
    the status-to-command latency over the statuses received while it ran."""
    from drake_aic.hardware.latency import latency_stats

    probe = client.probe
    utimes = tap.utimes[: min(tap.count, tap.utimes.size)] * 1e-6
    received = int(np.count_nonzero((utimes >= start - 1e-4) & (utimes <= end + 1e-4)))
    return {"url": lcm.get_lcm_url(), "loop": config.loop, "status_channel": config.status_channel,
            "command_channel": config.command_channel, "start_time": start, "commands_sent": int(probe.count),
            "statuses_received": received,
            "latency": latency_stats(probe.status_utime[: probe.count], probe.sent[: probe.count], statuses=received)}
