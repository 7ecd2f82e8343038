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
from pydrake.systems.framework import EventStatus

from drake_aic import metrics
from drake_aic.config import Scenario
from drake_aic.diagram import build_diagram
from drake_aic.fault_monitor import fault_summary
from drake_aic.safe_stop import SAFE_STOP_HOLD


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
    if "sensor_health" in data:
        summary["faults"] = fault_summary(
            data["t"], data["fault_active"], data["sensor_health"], grace=scenario.fault_window
        )
    if "stop_requested" in data and np.any(data["stop_requested"][0] > 0.5):
        t_stop = float(data["t"][np.argmax(data["stop_requested"][0] > 0.5)])
        summary["status"] = "fault_stopped"
        summary["message"] = (
            f"sensor fault detected; arm held (joint damping, plus gravity compensation on the Panda) "
            f"from t = {t_stop:.3f} s, run ended {SAFE_STOP_HOLD} s later"
        )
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
    if scenario.fault_response == "safe_stop":
        simulator.set_monitor(_safe_stop_monitor(aic))
    simulator.Initialize()
    simulator.AdvanceTo(scenario.num_steps * scenario.time_step)
    data = collect(aic, context)
    return Run(scenario=scenario, data=data, summary=summarize(scenario, data))


def _safe_stop_monitor(aic):
    """A Simulator monitor that ends the run SAFE_STOP_HOLD seconds after a safe stop."""
    monitor = aic.system("fault_monitor")
    stopped_at = []

    def check(root_context):
        if not stopped_at and monitor.get_stop_requested(monitor.GetMyContextFromRoot(root_context)):
            stopped_at.append(root_context.get_time())
        if stopped_at and root_context.get_time() >= stopped_at[0] + SAFE_STOP_HOLD - 1e-9:
            return EventStatus.ReachedTermination(monitor, "safe stop after a sensor fault")
        return EventStatus.Succeeded()

    return check


def _simulate_keeping(scenario: Scenario, keep) -> Run:
    run = simulate(scenario)
    if keep is not None:
        run.data = {name: run.data[name] for name in keep if name in run.data}
    return run


def simulate_many(scenarios, max_workers: int | None = None, *, keep=None) -> list[Run]:
    """simulate() over many scenarios on ``max_workers`` lanes (default: one per core).

    This process is one lane (a thread that simulates here) and every other lane is a
    worker process ('spawn' start, one Drake per process), so the first runs start at
    once instead of waiting for workers to import Drake. Each lane takes the next
    scenario as soon as it finishes one; results come back in the order given.
    ``keep`` names the arrays each Run brings back (default: all of them; names a run
    did not log are skipped); a sweep that
    needs only some of them saves moving every log between processes. Summaries are
    always complete.
    """
    from functools import partial

    scenarios = list(scenarios)
    run_one = partial(_simulate_keeping, keep=None if keep is None else tuple(keep))
    lanes = min(max_workers or os.cpu_count() or 1, len(scenarios))
    if lanes <= 1:
        return [run_one(s) for s in scenarios]
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait

    results = [None] * len(scenarios)
    todo = iter(enumerate(scenarios))
    running = {}  # future -> (index, the executor it ran on)
    spawn = multiprocessing.get_context("spawn")
    with ThreadPoolExecutor(1) as here, ProcessPoolExecutor(lanes - 1, mp_context=spawn) as workers:

        def start(executor):
            job = next(todo, None)
            if job is not None:
                running[executor.submit(run_one, job[1])] = (job[0], executor)

        for executor in [here] + [workers] * (lanes - 1):
            start(executor)
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                index, executor = running.pop(future)
                results[index] = future.result()
                start(executor)
    return results
