"""Soak benchmark: minutes of the Panda with sensor noise and a random fault schedule.

:func:`soak` runs the pick-and-place (the arm holds the last goal after 24 s) with
``fault_response: exclude``, decimated logging, and one random sensor fault every
``FAULT_EVERY`` seconds on average (kind, channel, joint, length and magnitude drawn
from a seeded generator). It advances in slices and records the process's resident
memory after each, then checks what a long unattended run must keep: flat memory, no
NaN anywhere in the logs, every torque the plant receives within Franka's effort
limits. It is a benchmark (``drake-aic bench`` runs it), not a test.
"""

import dataclasses
import os
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_aic.config import FAULT_KINDS, SensorFault, load_scenario
from drake_aic.runs.diagram import build_diagram
from drake_aic.plants.panda import PANDA_EFFORT_LIMITS
from drake_aic.runs.simulate import collect, summarize

FAULT_EVERY = 20.0  # s, mean spacing of the random faults
LENGTH = (0.2, 3.0)  # s, range of a fault's length
# magnitude range (low, high) by kind and channel; nan and stuck take none
MAGNITUDE = {
    "dropout": {"position": (0.2, 1.0), "velocity": (0.2, 1.0)},
    "outlier": {"position": (0.1, 0.5), "velocity": (0.5, 2.0)},
    "bias": {"position": (0.05, 0.3), "velocity": (0.1, 0.5)},
    "drift": {"position": (0.02, 0.2), "velocity": (0.05, 0.5)},
    "noise_burst": {"position": (0.02, 0.2), "velocity": (0.05, 0.5)},
}


def fault_schedule(duration: float, seed: int, time_step: float = 1e-3) -> list:
    """Random faults (as SensorFault dicts) over [5 s, duration), deterministic given the seed."""
    rng = np.random.default_rng(seed)
    faults, t = [], 5.0
    while True:
        t += rng.exponential(FAULT_EVERY)
        length = rng.uniform(*LENGTH)
        if t + length >= duration:
            return faults
        kind = str(rng.choice(FAULT_KINDS))
        channel = str(rng.choice(["position", "velocity"]))
        magnitude = float(rng.uniform(*MAGNITUDE[kind][channel]) * rng.choice([-1, 1])) if kind in MAGNITUDE else 0.0
        if kind in ("dropout", "noise_burst"):
            magnitude = abs(magnitude)
        start, steps = round(t / time_step) * time_step, max(1, round(length / time_step))
        fault = SensorFault(kind, channel, [int(rng.integers(1, 8))], start, steps * time_step, magnitude)
        # Faults on one channel of one joint may not overlap (the scenario refuses them): such a draw is dropped.
        if not any(f["channel"] == channel and set(f["joints"]) & set(fault.joints)
                   and f["start"] + f["duration"] > start + 1e-9 for f in faults):
            faults.append(dataclasses.asdict(fault))


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(out_dir: str, *, minutes: float = 10.0, seed: int = 0, noise_std: float = 1e-3, log_period: float = 0.01) -> dict:
    """Runs the soak, writes ``out_dir/soak.png`` and returns its numbers."""
    duration = 60.0 * minutes
    scenario = load_scenario("panda", changes={"run.duration": duration, "sensor.noise_std": [noise_std], "run.seed": seed, "run.log_period": log_period, "faults.response": "exclude", "faults.injected": fault_schedule(duration, seed)})
    aic = build_diagram(scenario)
    context = aic.create_context()
    aic.channels.reserve(context, scenario.num_steps // scenario.log_every + 2)
    simulator = Simulator(aic.diagram, context)
    simulator.Initialize()
    slices = np.linspace(0.0, duration, 21)[1:]
    rss, start = [_rss_mib()], time.perf_counter()
    for t in slices:
        simulator.AdvanceTo(t)
        rss.append(_rss_mib())
    wall = time.perf_counter() - start
    data = collect(aic, context)
    summary = summarize(scenario, data)
    torque = data["torque_command"]
    log_mib = sum(v.size for v in data.values()) * 8 / 2**20
    finite = {name: bool(np.all(np.isfinite(v))) for name, v in data.items() if name != "free_energy"}
    rss = np.array(rss)
    result = {
        "simulated_s": duration,
        "wall_s": wall,
        "real_time_factor": duration / wall,
        "faults_injected": len(scenario.faults.injected),
        "fault_summary": summary["faults"],
        "rss_mib_start": float(rss[1]),
        "rss_mib_end": float(rss[-1]),
        # After the first slice. The logs are reserved up front, but their pages become
        # resident only as they fill, so the logs' own size is the expected growth.
        "rss_growth_mib": float(rss[-1] - rss[1]),
        "log_mib": log_mib,
        "rss_growth_beyond_logs_mib": float(rss[-1] - rss[1]) - log_mib * (1 - 1 / len(slices)),
        "no_nan": all(finite.values()),
        "non_finite_logs": [name for name, ok in finite.items() if not ok],
        "free_energy_finite": bool(np.all(np.isfinite(data["free_energy"]))),
        "torque_within_limits": bool(np.all(np.abs(torque) <= PANDA_EFFORT_LIMITS[:, None] + 1e-9)),
        "max_torque_fraction": float(np.max(np.abs(torque) / PANDA_EFFORT_LIMITS[:, None])),
        "mae_rad": summary["mae"],
        "log_period_s": log_period,
        "noise_std": noise_std,
        "figure": os.path.join(out_dir, "soak.png"),
    }
    _plot(data, scenario, np.concatenate([[0.0], slices]), rss, result["figure"])
    return result


def _plot(data, scenario, slice_times, rss, path):
    from drake_aic.experiments.figures import plt, save

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    t = data["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(slice_times, rss, "o-")
    axes[0].set_ylabel("resident memory (MiB)")
    axes[1].plot(t, np.max(np.abs(data["torque_command"]) / PANDA_EFFORT_LIMITS[:, None], axis=0), lw=0.6)
    axes[1].axhline(1.0, color="r", ls="--", lw=1)
    axes[1].set_ylabel("max |τ| / effort limit")
    active = data["fault_active"].any(axis=0)
    flagged = (data["sensor_health"] < 0.5).any(axis=0)
    axes[2].fill_between(t, 0, active, step="post", alpha=0.4, label="a fault injected")
    axes[2].plot(t, 1.2 * flagged, lw=0.8, color="tab:red", label="a channel flagged (excluded)")
    axes[2].plot(t, np.max(np.abs(data["q"] - data["target"]), axis=0), lw=0.6, color="k", label="max |q − μ_d| (rad)")
    axes[2].set_ylabel("faults / error")
    axes[2].set_xlabel("simulated time (s)")
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"Soak: {t[-1] / 60:.0f} min of the Panda, noise {scenario.sensor.noise_std[0]:g}, {len(scenario.faults.injected)} random faults")
    save(fig, path)
