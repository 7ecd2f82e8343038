"""How the benchmark times things: its settings, the statistics of repeats, interleaved
repeats, fresh child processes, and the description of the machine."""

import datetime
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np

H = 1e-3  # s, the control period of every benchmark
MIB = 2.0**20


@dataclass(frozen=True)
class Settings:
    repeats: int
    duration_s: float  # item 1; also a point of the duration growth
    growth_durations_s: tuple
    msd_duration_s: float
    block_ticks: int
    warmup_ticks: int
    memory_durations_s: tuple  # decimated runs; the middle one is item 3's main figure
    sweep_duration_s: float
    sweep_runs: int
    sweep_repeats: int


# The sweep alone takes 1.5–2 min per repeat here (6 + 6 runs of 30 s); 3 of them keep the full
# run within 15 minutes, every other figure has 5.
FULL = Settings(5, 30.0, (10.0, 30.0, 100.0), 10.0, 3000, 100, (10.0, 30.0, 100.0), 30.0, 6, 3)
QUICK = Settings(2, 2.0, (1.0, 2.0, 4.0), 2.0, 1000, 100, (1.0, 2.0, 4.0), 1.0, 2, 2)


def stats(values) -> dict:
    """A timed figure: the median of the repeats with their min, max and every value."""
    v = np.asarray(values, float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "values": v.tolist()}


def interleaved(trials: dict, repeats: int) -> dict:
    """{name: [result of each round]}: every trial is called once per round, in the given
    order on even rounds and in reverse on odd ones (a slow drift of the machine's speed
    then biases no variant)."""
    results = {name: [] for name in trials}
    for round_ in range(repeats):
        names = list(trials) if round_ % 2 == 0 else list(reversed(trials))
        for name in names:
            results[name].append(trials[name]())
    return results


def timed(f, *args, **kwargs) -> float:
    """Wall seconds of one call of ``f``."""
    start = time.perf_counter()
    f(*args, **kwargs)
    return time.perf_counter() - start


def fit(x, y) -> tuple:
    """Slope, intercept and relative residuals of the least-squares line through (x, y)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    slope, intercept = np.polyfit(x, y, 1)
    return float(slope), float(intercept), (np.abs(y - (slope * x + intercept)) / y).tolist()


def children(code: str, count: int = 1, env=None) -> list:
    """Runs ``count`` fresh Python processes of ``code`` at once; the JSON each printed last."""
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(count)]
    outputs = []
    for child in procs:
        stdout, stderr = child.communicate()
        if child.returncode != 0:
            raise RuntimeError(f"bench child failed ({code}): {stderr.strip()}")
        outputs.append(json.loads(stdout.strip().splitlines()[-1]))
    return outputs


def machine() -> dict:
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        cpu = platform.processor()
    return {"nproc": os.cpu_count(), "platform": platform.platform(), "cpu_model": cpu,
            "python": platform.python_version(), "numpy": np.__version__,
            "drake": importlib.metadata.version("drake"), "load_average_at_start": list(os.getloadavg()),
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
