"""A simulated Panda that speaks drake-franka-driver's protocol in torque mode.

``drake-aic sim-driver panda --lcm URL`` runs the scenario's plant (any ``robot:`` preset,
``franka_like`` included) at 1 kHz of real time and behaves on the bus as
RobotLocomotion/drake-franka-driver does with ``--control_mode=torque`` (see
:mod:`drake_aic.hardware.protocol`)::

    PANDA_COMMAND ─▶ command_subscriber ─▶ command_gate ─▶ plant (+ its gravity compensation)
                                              ▲    │                 │
                                   sensed state    └─▶ status_message ◀┘ ─▶ status_publisher ─▶ PANDA_STATUS

Every tick ``status_message`` publishes the sensed state with ``utime`` from the driver's
clock, and ``command_gate`` applies the newest command if it is a valid torque command no
older than ``expire_sec``; otherwise (none yet, expired, or refused: wrong mode, wrong size,
non-finite) it holds as the driver does, gravity compensation plus damping −kd·q̇
(:data:`~drake_aic.hardware.protocol.HOLD_DAMPING`), and counts the tick. The torque goes
into the plant's actuation input, which adds the robot's own gravity compensation: commands
exclude gravity.

One difference from the real driver, deliberate: drake-franka-driver throws on a
wrong-mode command (``DRAKE_THROW_UNLESS``), runs libfranka's automatic error recovery and
leaves its control loop; the simulated one holds and counts, so a test can see it.

Timing. Over LCM the command computed from the status of tick k reaches the joints at tick
k + 1: that is the one control step of delay of the ``franka_like`` robot
(``command_delay_steps: 1``), so the simulated driver's plant has ``command_delay_steps``
one lower than the scenario's (never below 0; :func:`driver_scenario`). The LCM loop over
this driver with scenario S is the direct loop of S with ``command_delay_steps`` at least 1.
"""

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem

from drake_aic.hardware.protocol import (
    COMMAND_CHANNEL, HOLD_DAMPING, STATUS_CHANNEL, FrozenCommand, command_problem, make_status, lcmt_panda_status, wall_time,
)

__all__ = ["CLOCKS", "DriverConfig", "SimDriver", "StatusMessage", "TorqueCommandGate", "add_sim_driver", "driver_scenario"]

#: Where the driver reads "now" for ``utime`` and the expiry: ``wall`` (the host's clock, as
#: the real driver) or ``simulated`` (the Simulator's time: deterministic, for tests).
CLOCKS = ("wall", "simulated")


@dataclass
class DriverConfig:
    """The simulated driver's options (drake-franka-driver's flags of the same names).

    Attributes:
        expire_sec: a command older (or newer) than this, by the driver's clock, is dropped.
        status_channel, command_channel: the LCM channels.
        clock: one of :data:`CLOCKS`.
    """

    expire_sec: float = 0.05
    status_channel: str = STATUS_CHANNEL
    command_channel: str = COMMAND_CHANNEL
    clock: str = "wall"

    def __post_init__(self):
        if not (math.isfinite(self.expire_sec) and self.expire_sec >= 0):
            raise ValueError(f"expire_sec: {self.expire_sec!r} is out of range; allowed: 0 <= value < inf s")
        if self.clock not in CLOCKS:
            raise ValueError(f"clock: '{self.clock}' is unknown; allowed: {list(CLOCKS)}")


def _now(clock: str, context) -> float:
    return wall_time() if clock == "wall" else context.get_time()


class TorqueCommandGate(LeafSystem):
    """The driver's decision each tick: the newest command's torque, or the hold.

    .. pydrake_system::

        name: command_gate
        input_ports:
        - lcmt_panda_command
        - state
        output_ports:
        - torque
        - command_counts

    ``torque`` = the command's 7 torques when the command is valid (see
    :func:`~drake_aic.hardware.protocol.command_problem`) and ``|now − utime| ≤
    expire_sec`` (checked first, as the driver does); else −kd·q̇ with q̇ from ``state`` =
    [q; q̇]. ``command_counts`` = ticks [applied, expired, refused, waiting] (waiting: no
    command received yet), updated every ``time_step``.

    Args:
        num_joints, time_step: n and the tick (s).
        expire_sec: the expiry (s).
        hold_damping: kd (n).
        clock: ``wall`` or ``simulated`` (see :data:`CLOCKS`).
    """

    APPLIED, EXPIRED, REFUSED, WAITING = range(4)

    def __init__(self, *, num_joints: int, time_step: float, expire_sec: float, hold_damping, clock: str = "wall"):
        super().__init__()
        n = self._n = int(num_joints)
        self._kd = np.asarray(hold_damping, dtype=float).reshape(n)
        self._expire_us = int(expire_sec * 1e6)  # the driver's uint32 expire_usec
        self._clock = clock
        self._command = self.DeclareAbstractInputPort("lcmt_panda_command", AbstractValue.Make(FrozenCommand()))
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._counts = self.DeclareDiscreteState(4)
        # One decision per tick (the wall clock must not move between the plant's read and the count).
        self._decision = self.DeclareCacheEntry(
            "decision", ValueProducer(allocate=lambda: AbstractValue.Make((0, np.zeros(n))), calc=self._decide),
            prerequisites_of_calc={self._command.ticket(), self._state.ticket(), self.time_ticket()},
        )
        self.DeclareVectorOutputPort("torque", n, lambda c, out: out.SetFromVector(self._decision.Eval(c)[1]),
                                     prerequisites_of_calc={self._decision.ticket()})
        self.DeclareStateOutputPort("command_counts", self._counts)
        self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._count)

    def _decide(self, context, value):
        command = self._command.Eval(context)
        v = self._state.Eval(context)[self._n:]
        hold = -self._kd * v
        if command.control_mode_expected == 0 and command.utime == 0 and command.num_joint_torque == 0:
            value.set_value((self.WAITING, hold))
            return
        now_us = int(round(_now(self._clock, context) * 1e6))
        if abs(now_us - command.utime) > self._expire_us:
            value.set_value((self.EXPIRED, hold))
        elif command_problem(command, self._n) is not None:
            value.set_value((self.REFUSED, hold))
        else:
            value.set_value((self.APPLIED, np.asarray(command.joint_torque, dtype=float)))

    def _count(self, context, discrete_state):
        counts = context.get_discrete_state(self._counts).get_value().copy()
        counts[self._decision.Eval(context)[0]] += 1
        discrete_state.get_mutable_vector(self._counts).SetFromVector(counts)


class StatusMessage(LeafSystem):
    """The ``lcmt_panda_status`` the driver publishes each tick.

    .. pydrake_system::

        name: status_message
        input_ports:
        - state
        - torque_commanded
        - torque_measured
        output_ports:
        - lcmt_panda_status

    ``utime`` = now by the driver's clock (µs), ``robot_utime`` = µs since ``start_time``,
    ``robot_mode`` = move, positions and velocities from ``state`` (the sensed [q; q̇], also
    as the "desired" ones), ``joint_torque_desired`` = the torque commanded (without
    gravity), ``joint_torque`` = the total joint torque (with the gravity compensation),
    ``joint_torque_external`` = 0, ``control_mode`` left 0 as the real driver leaves it.
    """

    def __init__(self, *, num_joints: int, start_time: float, clock: str = "wall"):
        super().__init__()
        n = self._n = int(num_joints)
        self._start, self._clock = float(start_time), clock
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._commanded = self.DeclareVectorInputPort("torque_commanded", n)
        self._measured = self.DeclareVectorInputPort("torque_measured", n)
        self.DeclareAbstractOutputPort("lcmt_panda_status", lambda: AbstractValue.Make(lcmt_panda_status()), self._calc)

    def _calc(self, context, output):
        n, x = self._n, self._state.Eval(context)
        output.set_value(make_status(
            int(round(_now(self._clock, context) * 1e6)), x[:n], x[n:], torque_commanded=self._commanded.Eval(context),
            torque_measured=self._measured.Eval(context), robot_utime=int(round((context.get_time() - self._start) * 1e6))))


def driver_scenario(scenario):
    """The scenario of the driver's plant: ``command_delay_steps`` one lower (not below 0),
    because the protocol itself delays the command by one tick, and no controller (the
    client brings it)."""
    effects = scenario.franka_effects
    return scenario.replace({"robot.command_delay_steps": max(0, effects.command_delay_steps - 1), "controller": "none",
                             "gains.kp": [], "gains.ki": [], "gains.kd": [], "learning.learn": []})


@dataclass
class SimDriver:
    """A simulated driver added to a builder: its plant's ports and its log (every signal by name)."""

    scenario: object
    plant_ports: object
    channels: object = None  # drake_aic.runs.channels.ChannelLog (None: built without loggers)


def add_sim_driver(builder, scenario, lcm, config: DriverConfig = DriverConfig(), *, start_time: float = 0.0,
                   drawn: bool = False, loggers: bool = True) -> SimDriver:
    """Adds the simulated driver (plant, sensor, command gate, status sender, LCM systems) to
    ``builder``, on ``lcm`` (a DrakeLcm; the caller adds the LcmInterfaceSystem). Logs
    ``state`` (the true [q; q̇]), ``torque`` (what the gate applied, without gravity),
    ``command_counts`` and, from the plant, ``torque_command`` and ``torque_limit_counts``."""
    from drake_aic.runs.diagram import add_plant, add_sensor

    s = driver_scenario(scenario)
    n, h = s.num_joints, s.run.time_step
    plant_ports = add_plant(builder, s, drawn=drawn)
    sensed = add_sensor(builder, plant_ports.state, s)
    subscriber = builder.AddNamedSystem(
        "command_subscriber", LcmSubscriberSystem.Make(config.command_channel, FrozenCommand, lcm))
    gate = builder.AddNamedSystem("command_gate", TorqueCommandGate(
        num_joints=n, time_step=h, expire_sec=config.expire_sec, hold_damping=HOLD_DAMPING[:n], clock=config.clock))
    builder.Connect(subscriber.get_output_port(), gate.GetInputPort("lcmt_panda_command"))
    builder.Connect(sensed, gate.GetInputPort("state"))
    builder.Connect(gate.GetOutputPort("torque"), plant_ports.actuation)
    status = builder.AddNamedSystem("status_message", StatusMessage(num_joints=n, start_time=start_time, clock=config.clock))
    builder.Connect(sensed, status.GetInputPort("state"))
    builder.Connect(gate.GetOutputPort("torque"), status.GetInputPort("torque_commanded"))
    builder.Connect(plant_ports.reports["torque_command"], status.GetInputPort("torque_measured"))
    publisher = builder.AddNamedSystem(
        "status_publisher", LcmPublisherSystem.Make(config.status_channel, lcmt_panda_status, lcm, publish_period=h))
    builder.Connect(status.get_output_port(), publisher.get_input_port())
    signals = {"state": plant_ports.state, "torque": gate.GetOutputPort("torque"),
               "command_counts": gate.GetOutputPort("command_counts"), **plant_ports.reports}
    from drake_aic.runs.channels import ChannelLog

    channels = ChannelLog(builder, signals, publish_period=h * s.log_every, num_joints=s.num_joints) if loggers else None
    return SimDriver(scenario=s, plant_ports=plant_ports, channels=channels)


def run_sim_driver(scenario, lcm, config: DriverConfig = DriverConfig(), *, meshcat=None, progress: bool = False):
    """Runs the simulated driver on ``lcm`` at real time for the scenario's ``duration`` (or
    until SIGINT/SIGTERM: status ``interrupted``), its clock the wall clock; returns a
    :class:`~drake_aic.runs.simulate.Run` (``trajectory.npz``: t from 0, q, v, the torque
    applied, the command counts; ``summary.json``: the counts and the real-time factor).
    ``meshcat``: draw the arm into it."""
    import time

    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem

    from drake_aic.runs.diagram import AicDiagram
    from drake_aic.runs.signals import received, stop_requested
    from drake_aic.runs.simulate import Run, collect, progress_bar

    if scenario.robot.plant != "panda":
        raise ValueError(f"plant: the simulated driver is a Panda's; allowed: panda, got '{scenario.robot.plant}'")
    h = scenario.run.time_step
    n0 = int(round(time.time() / h))  # start on the grid: times are n·h, as Drake forms its event times
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    driver = add_sim_driver(builder, scenario, lcm, config, start_time=n0 * h, drawn=meshcat is not None)
    if meshcat is not None:
        from drake_aic.viewer.scene import ViewerConfig, add_visualization

        add_visualization(builder, driver.plant_ports, meshcat, config=ViewerConfig())
    aic = AicDiagram(diagram=builder.Build(), scenario=driver.scenario, plant_ports=driver.plant_ports,
                     channels=driver.channels)
    context = aic.create_context()
    context.SetTime(n0 * h)
    simulator = Simulator(aic.diagram, context)
    simulator.set_target_realtime_rate(1.0)
    steps, chunk, k, status, message = scenario.num_steps, max(1, int(round(0.1 / h))), 0, "complete", ""
    wall = time.perf_counter()
    with progress_bar(steps * h, desc="sim-driver", enabled=progress) as bar:
        simulator.Initialize()
        while k < steps:
            if stop_requested():
                import signal

                status = "interrupted"
                message = f"{signal.Signals(received()).name} received at t = {k * h:.6g} s"
                break
            k = min(steps, k + chunk)
            simulator.AdvanceTo((n0 + k) * h)
            bar.update_to(k * h)
    wall = time.perf_counter() - wall
    data = collect(aic, context)
    data["t"] = data["t"] - n0 * h
    counts = data["command_counts"][:, -1].astype(int) if data["t"].size else [0, 0, 0, 0]
    summary = {
        "status": status, "message": message or f"drove the simulated Panda for {k * h:g} s",
        "simulated_time": float(data["t"][-1]) if data["t"].size else 0.0,
        "realtime_factor": k * h / wall if wall > 0 else float("nan"),
        "lcm": {"url": lcm.get_lcm_url(), "status_channel": config.status_channel,
                "command_channel": config.command_channel, "expire_sec": config.expire_sec, "start_time": n0 * h},
        "ticks": dict(zip(("applied", "expired", "refused", "waiting"), (int(c) for c in counts))),
        "torque_finite": bool(np.all(np.isfinite(data["torque"]))),
        "config": scenario.resolved(),
    }
    return Run(scenario=scenario, data=data, summary=summary)
