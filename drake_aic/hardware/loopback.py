"""A simulated driver and ``drive`` in one process over one ``memq://`` bus, in lock-step.

Deterministic (no wall clock anywhere: the driver's clock is its simulated time) and faster
than real time: :class:`LockstepBus` advances the driver by one tick whenever the client
waits for a status (status-driven loop) or takes a step (free-running loop), so the client
always answers a status before the driver's next tick, as a client that meets its 1 ms
deadline does. Tests and ``drake-aic bench`` use it; a real driver runs in its own process.
"""

from dataclasses import dataclass

from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem

from drake_aic.hardware.lcm_client import ClientConfig, drive
from drake_aic.hardware.sim_driver import DriverConfig, add_sim_driver

__all__ = ["LockstepBus", "SimulatedDriver", "make_simulated_driver", "run_loopback"]


@dataclass
class SimulatedDriver:
    """A simulated driver's Simulator (not yet initialized), its diagram and logs."""

    simulator: Simulator
    driver: object
    start_time: float

    def log(self, name: str):
        t, rows = self.driver.channels.read(name, self.simulator.get_context())
        return t - self.start_time, rows


def make_simulated_driver(scenario, lcm, config: DriverConfig = None, *, start_time: float = 0.0) -> SimulatedDriver:
    """The simulated driver of ``scenario`` on ``lcm`` with the ``simulated`` clock,
    starting at ``start_time`` (s: the "wall clock" its statuses carry; rounded to the tick)."""
    from drake_aic.runs.diagram import AicDiagram

    config = config or DriverConfig(clock="simulated")
    start_time = round(start_time / scenario.run.time_step) * scenario.run.time_step
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    driver = add_sim_driver(builder, scenario, lcm, config, start_time=start_time)
    diagram = builder.Build()
    context = AicDiagram(diagram=diagram, scenario=driver.scenario, plant_ports=driver.plant_ports).create_context()
    context.SetTime(start_time)
    return SimulatedDriver(simulator=Simulator(diagram, context), driver=driver, start_time=start_time)


class LockstepBus:
    """The bus for :func:`drake_aic.hardware.lcm_client.drive` in lock-step with a simulated
    driver: ``wait`` and ``tick`` advance the driver one tick (the first initializes it)
    and deliver what it published; ``clock`` is the driver's time. After
    ``driver_stops_at`` (s after its start) the driver publishes nothing more."""

    def __init__(self, lcm, driver: SimulatedDriver, *, driver_stops_at: float = float("inf")):
        self.lcm, self.driver, self.stops_at = lcm, driver, driver_stops_at
        self.h = driver.driver.scenario.run.time_step
        self.tap, self.started, self.ticks = None, False, 0
        self.n0 = int(round(driver.start_time / self.h))

    def _step(self) -> None:
        sim = self.driver.simulator
        if not self.started:
            sim.Initialize()
            self.started = True
        elif (self.ticks + 1) * self.h <= self.stops_at + 1e-9:
            self.ticks += 1
            sim.AdvanceTo((self.n0 + self.ticks) * self.h)  # n·h, as Drake forms its event times
        self.lcm.HandleSubscriptions(0)

    def wait(self, timeout: float) -> bool:
        seen = self.tap.count
        self.lcm.HandleSubscriptions(0)
        for _ in range(max(1, int(round(timeout / self.h)))):
            if self.tap.count != seen:
                break
            self._step()
        return self.tap.count != seen

    def tick(self) -> None:
        self._step()

    def clock(self) -> float:
        return self.driver.simulator.get_context().get_time()


def run_loopback(scenario, client_config: ClientConfig = None, driver_config: DriverConfig = None, *,
                 start_time: float = 0.0, driver_stops_at: float = float("inf")):
    """(the client's Run, the SimulatedDriver) of ``scenario`` over one memq bus, in lock-step."""
    lcm = DrakeLcm("memq://")
    driver = make_simulated_driver(scenario, lcm, driver_config, start_time=start_time)
    bus = LockstepBus(lcm, driver, driver_stops_at=driver_stops_at)
    run = drive(scenario, lcm, client_config or ClientConfig(), bus=bus)
    return run, driver
