"""``drake-aic bench``: speed and memory of the two main runs against stated goals.

Goals (on the 2-core reference machine): the mass-spring-damper runs at least
3× faster than real time, the Panda pick-and-place of the demo (with learning) at least
2× faster than real time, and a whole Panda run with every port logged at
1 kHz stays under 1 GiB of peak resident memory. The numbers are measured
here, never typed in; ``--check`` turns a missed goal into exit code 1.
"""

import json
import resource
import sys
import time

from drake_aic.config import load_scenario
from drake_aic.simulate import simulate

GOALS = {
    "msd_realtime_factor_min": 3.0,
    "panda_realtime_factor_min": 2.0,
    "peak_rss_mib_max": 1024.0,
}


def _time_run(scenario):
    start = time.perf_counter()
    run = simulate(scenario)
    wall = time.perf_counter() - start
    return {
        "simulated_s": scenario.duration,
        "wall_s": round(wall, 3),
        "realtime_factor": round(scenario.duration / wall, 2),
        "steps_per_s": round(scenario.num_steps / wall, 1),
        "mae": run.summary["mae"],
    }


def measure() -> dict:
    msd = _time_run(load_scenario("msd"))
    from drake_aic.experiments.panda import demo_scenario

    panda = _time_run(demo_scenario())
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB
    results = {"msd": msd, "panda_pick_and_place": panda, "peak_rss_mib": round(peak_mib, 1), "goals": GOALS}
    results["met"] = {
        "msd_realtime_factor_min": msd["realtime_factor"] >= GOALS["msd_realtime_factor_min"],
        "panda_realtime_factor_min": panda["realtime_factor"] >= GOALS["panda_realtime_factor_min"],
        "peak_rss_mib_max": peak_mib <= GOALS["peak_rss_mib_max"],
    }
    return results


def main(out=None, check=False) -> int:
    results = measure()
    text = json.dumps(results, indent=2)
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")
    missed = [k for k, ok in results["met"].items() if not ok]
    if missed:
        print(f"goals missed: {missed}", file=sys.stderr)
    return 1 if (check and missed) else 0
