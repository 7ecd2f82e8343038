"""``drake-aic bench``: measure every item, evaluate the targets, write bench.json and the report."""

import os
import shlex
import sys
import time
from dataclasses import asdict

from drake_aic.bench.blocks import measure_blocks
from drake_aic.bench.closed_loop import measure_closed_loop
from drake_aic.bench.cold_start import measure_cold_start
from drake_aic.bench.geometry import measure_geometry
from drake_aic.bench.lcm_latency import measure_lcm_latency
from drake_aic.bench.memory import measure_memory
from drake_aic.bench.profiling import measure_profile
from drake_aic.bench.runner import measure_runner
from drake_aic.bench.sweep import measure_sweep
from drake_aic.bench.targets import evaluate_targets
from drake_aic.bench.timing import FULL, QUICK, Settings, machine
from drake_aic.bench.uaic import measure_uaic

DEFAULT_OUT = os.path.join("out", "bench")


def measure_stability(settings: Settings) -> dict:
    """One linearization of the Panda loop and a 20 × 20 map of it on 2 cores (4 × 4 quick)."""
    from drake_aic.bench.stability import bench_stability

    return bench_stability(workers=2, size=4 if settings is QUICK else 20)


#: The items, in the order they are measured: bench.json key, phase name, function of the settings.
ITEMS = (
    ("diagram_cost", "closed_loop", measure_closed_loop),
    ("block_cost", "blocks", measure_blocks),
    ("uaic_block_cost", "uaic_blocks", measure_uaic),
    ("memory", "memory", measure_memory),
    ("sweep", "sweep", measure_sweep),
    ("runner", "runner", measure_runner),
    ("profile", "profile", measure_profile),
    ("cold_start", "cold_start", measure_cold_start),
    ("stability", "stability", measure_stability),
    ("geometry", "geometry", measure_geometry),
    ("lcm_latency", "lcm_latency", measure_lcm_latency),
)
#: What ``--redo`` can measure again into a saved bench.json (closed_loop and blocks also
#: give the growth plot, so they are measured with the rest only).
REDO = tuple(name for _, name, _ in ITEMS if name not in ("closed_loop", "blocks")) + ("soak",)


def _phase(r, settings, name, measure_item):
    print(f"bench: {name} ...", file=sys.stderr, flush=True)
    start = time.perf_counter()
    result = measure_item(settings)
    r["phase_wall_s"][name] = time.perf_counter() - start
    return result


def _soak(settings, out_dir) -> dict:
    from drake_aic.runs.soak import soak

    return soak(out_dir, minutes=0.25 if settings is QUICK else 10.0)


def measure(settings: Settings, quick: bool) -> dict:
    r = {"quick": quick, "settings": asdict(settings), "machine": machine(), "phase_wall_s": {}}
    for key, name, measure_item in ITEMS:
        result = _phase(r, settings, name, measure_item)
        if name == "closed_loop":
            r[key], by_duration, closed = result
        elif name == "blocks":
            r[key], by_joints = result
            r["growth"] = {"duration": by_duration, "joints": by_joints, "closed_loop": closed}
        else:
            r[key] = result
    r["targets"] = evaluate_targets(r)
    return r


def redo(out_dir: str, items, report=None) -> str:
    """Measures ``items`` (names of :data:`REDO`) again into ``out_dir/bench.json`` (with the
    settings it was made with), re-evaluates the targets and re-renders the report; the report
    lists what was measured again, when and at which load. Returns the report's path."""
    import json

    from drake_aic.bench.report import write_report
    from drake_aic.runs.outputs import write_json

    unknown = [i for i in items if i not in REDO]
    if unknown or not items:
        raise ValueError(f"bench --redo: {', '.join(unknown) or 'nothing'} is not an item to measure again; "
                         f"allowed: {', '.join(REDO)} (comma-separated)")
    path = os.path.join(out_dir, "bench.json")
    if not os.path.isfile(path):
        raise ValueError(f"bench --redo: no {path}; allowed: the --out of an earlier drake-aic bench")
    with open(path, encoding="utf-8") as f:
        r = json.load(f)
    settings = QUICK if r.get("quick") else FULL
    by_name = {name: (key, fn) for key, name, fn in ITEMS}
    by_name["soak"] = ("soak", lambda s: _soak(s, out_dir))
    for name in items:
        key, fn = by_name[name]
        r[key] = _phase(r, settings, name, fn)
    r["targets"] = evaluate_targets(r)
    r.setdefault("redone", []).append({"items": list(items), "machine": machine(),
                                       "command": shlex.join(["drake-aic", "bench", "--out", out_dir, "--redo",
                                                              ",".join(items)])})
    write_json(path, r)
    report = report or os.path.join(out_dir, "benchmarks.md")
    write_report(r, out_dir, report)
    return report


def main(out_dir=None, report=None, quick=False, check=False) -> int:
    """Measures, writes ``out_dir/bench.json`` and ``out_dir/growth.png`` and the report; prints the targets."""
    from drake_aic.bench.report import targets_table, write_report

    typed = ["--quick"] * quick + ["--out", out_dir] * bool(out_dir) + ["--report", report] * bool(report)
    command = shlex.join(["drake-aic", "bench", *typed] + ["--check"] * check)
    out_dir = out_dir or DEFAULT_OUT
    report = report or os.path.join(out_dir, "benchmarks.md")
    start = time.perf_counter()
    settings = QUICK if quick else FULL
    r = {"command": command, **measure(settings, quick)}
    r["soak"] = _phase(r, settings, "soak", lambda s: _soak(s, out_dir))
    r["bench_wall_s"] = time.perf_counter() - start
    os.makedirs(out_dir, exist_ok=True)
    from drake_aic.runs.outputs import write_json

    write_json(os.path.join(out_dir, "bench.json"), r)  # strict JSON, written atomically
    figure = write_report(r, out_dir, report)
    print(targets_table(r["targets"]))
    if quick:
        print("(quick run: the figures are indicative only)")
    print(f"wrote {os.path.join(out_dir, 'bench.json')}, {report}, {figure} in {r['bench_wall_s']:.0f} s")
    return 1 if check and not all(t["met"] for t in r["targets"].values()) else 0
