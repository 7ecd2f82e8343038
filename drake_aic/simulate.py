"""Run a scenario through Drake's Simulator and collect what every port logged.

Column k of every logged signal is its value at t_k = k·h (k·log_period when the
log is decimated with ``log_period``): for a block's
input, the value the block saw at step k; for a block's state, the value
before the step-k update (loggers publish at t_k, before the discrete updates
scheduled at t_k are applied). ``actuation`` column k is the command sent at
step k (the controller's action after its step-k update).
"""

import json
import os
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_aic import metrics
from drake_aic.config import Scenario
from drake_aic.diagram import build_diagram


@dataclass
class Run:
    """A finished simulation: arrays keyed as in trajectory.npz, and its summary."""

    scenario: Scenario
    data: dict
    summary: dict

    def save(self, out_dir: str) -> None:
        """Writes ``trajectory.npz`` and ``summary.json`` into ``out_dir``."""
        os.makedirs(out_dir, exist_ok=True)
        np.savez_compressed(os.path.join(out_dir, "trajectory.npz"), **self.data)
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(self.summary, f, indent=2)
            f.write("\n")


def collect(aic, context) -> dict:
    """Logged arrays of a simulated diagram, keyed as in trajectory.npz."""
    n = aic.scenario.num_joints
    data = {}
    for name, logger in aic.loggers.items():
        log = logger.FindLog(context)
        data.setdefault("t", log.sample_times().copy())
        values = log.data().copy()
        if name == "state":
            data["q"], data["v"] = values[:n], values[n:]
        elif name == "free_energy":
            data["free_energy"] = values[0]
        else:
            data[name] = values
    return data


def summarize(scenario: Scenario, data: dict) -> dict:
    summary = metrics.summarize(data["t"], data["q"], data["target"])
    clipped = data.get("clipped_steps")
    if clipped is None:
        summary["clipped_steps"] = 0
    elif scenario.log_every == 1:
        # Steps at which at least one joint's action hit its limit.
        summary["clipped_steps"] = int(np.count_nonzero(np.any(np.diff(clipped, axis=1) > 0, axis=0)))
    else:
        # Decimated log: the largest per-joint count, a lower bound of the exact number.
        summary["clipped_steps"] = int(clipped[:, -1].max())
    for name in ("torque_limit_counts",):
        if name in data:
            n = scenario.num_joints
            counts = data[name][:, -1]
            summary["effort_limited_steps"] = counts[:n].astype(int).tolist()
            summary["rate_limited_steps"] = counts[n:].astype(int).tolist()
    summary["torque_finite"] = bool(np.all(np.isfinite(data["actuation"])))
    summary["config"] = scenario.resolved()
    return summary


def simulate(scenario: Scenario) -> Run:
    """Builds the scenario's diagram, simulates ``duration`` seconds, returns the Run."""
    aic = build_diagram(scenario)
    context = aic.create_context()
    # Room for every sample up front: a growing log would reallocate (and briefly double).
    samples = scenario.num_steps // scenario.log_every + 2
    for logger in aic.loggers.values():
        logger.FindMutableLog(context).Reserve(samples)
    simulator = Simulator(aic.diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.num_steps * scenario.time_step)
    data = collect(aic, context)
    return Run(scenario=scenario, data=data, summary=summarize(scenario, data))
