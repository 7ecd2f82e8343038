"""The paper's protocol, tested: the time base of Tables I–III, controls that tell learning
from a clock, seeds with 95 % intervals, held-out learning rates, and the robot's
reflected rotor inertia and the baseline's per-joint gains.

``drake-aic reproduce protocol --out docs/protocol`` runs the shipped plan
``drake_aic/experiments/plans/protocol.yaml`` through the resumable sweep runner
(:func:`drake_aic.runs.sweep.run_sweep`: every run is ``--out/sweep/runs/<id>.json`` as soon
as it finishes, so a stopped study started again runs only what is missing):

* **The time base.** The baseline's five goals, each held ``task.segment_length`` seconds
  (6, 10, 15, 20, 30), from home or from Center (``task.start``), for the Table I/II cases
  without and with the paper's updates (the rates ``reproduce panda`` chose). Each reading
  is scored against the paper's cells; the best-matching one is then run like the
  baseline's schedule.
* **On the baseline's schedule and the best-matching reading**: Tables I–III without and
  with updates on every robot of the plan (the ideal Panda, the Panda with Franka's
  reflected rotor inertia, ``franka_like``, the baseline's per-joint gains), over seeds;
  the controls (a) the gains fixed at the learned run's final values, (b) the time ramp
  (``learning.precision_update: time_ramp``), (c) learning and the ramp at each sensor
  noise level.
* **Held-out rates.** Every (κ_σ, κ_τ) of the plan's grid on every case; each split
  chooses on some tables and scores on the others.
* **Stability.** The loop linearized at every goal (:mod:`drake_aic.analysis.stability`)
  for the plan's precisions on each robot, and the mass-matrix diagonal with and without
  the reflected inertia.

It writes ``results.parquet`` / ``results.csv`` (one row a run and label), ``run.json``
and ``protocol.json`` (the facts the report states) into ``--out``, and the report from
``templates/protocol.md``; ``--report-only`` re-renders the last two and the report from
the saved table.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from drake_aic.experiments import fidelity
from drake_aic.experiments import panda as panda_experiments
from drake_aic.experiments.plans import load_plan

PLAN = load_plan("protocol")
CHOSEN = fidelity.CHOSEN
RESULTS = "results"
RUN_JSON = "run.json"
FACTS_JSON = "protocol.json"
LABELS = ("part", "robot", "start", "segment_length", "table", "case", "value", "updates", "kappa_sigma",
          "kappa_tau", "noise", "seed")
METRICS = ("mae_q", "mae_mu", "sigma_o_inv_end", "sigma_o_prime_inv_end", "tau_inv_end", "error_share_o",
           "error_share_o_prime")


def profile(name: str | None) -> dict:
    """The plan's axes, with the profile ``name`` (``core``, ``reduced``, ``quick``) over them
    (``None``: the full plan). ``best`` holds the overrides for the best-matching reading."""
    tb = PLAN["time_base"]
    full = {
        "readings": [[float(L), start] for L in tb["segment_length"] for start in tb["start"]],
        "tables": ["I", "II", "III"], "robots": list(PLAN["robots"]), "seeds": PLAN["seeds"],
        "seed_tables": ["I", "II", "III"], "noise": PLAN["noise"], "rates_kappa_sigma": PLAN["rates"]["kappa_sigma"],
        "rates_kappa_tau": PLAN["rates"]["kappa_tau"], "stability_robots": PLAN["stability"]["robots"],
        "stability_precisions": PLAN["stability"]["precisions"], "best": {}, "fixed_on_best": True,
    }
    return {**full, **(PLAN["profiles"][name] if name else {})}


def reading_changes(segment_length: float, start: str) -> dict:
    """The pick-and-place with each goal held ``segment_length`` s from ``start``, all five goals."""
    from drake_aic.runs.targets import PICK_AND_PLACE_GOALS

    return {"task.segment_length": float(segment_length), "task.start": start,
            "run.duration": float(segment_length) * len(PICK_AND_PLACE_GOALS)}


def _measure(run) -> dict:
    """Worker side: MAE on q and on μ (7 joints), where the learned hyperparameters ended
    (per joint), and the error shares ⟨P ε²⟩ that tell learning from a clock (the precision
    law is Ṗ = κ_σ/(2P)·(1 − P ε²): a share ≪ 1 is a clock)."""
    from drake_aic.runs.metrics import mae

    d, n = run.data, run.scenario.num_joints
    out = {"mae_q": mae(d["q"], d["target"]), "mae_mu": mae(d["belief"][:n], d["target"])}
    p, e = d["sensory_precision"], d["prediction_errors"]
    out["sigma_o_inv_end"] = p[:n, -1].tolist()
    out["sigma_o_prime_inv_end"] = p[n:, -1].tolist()
    out["tau_inv_end"] = d["tau_inverse"][:, -1].tolist()
    out["error_share_o"] = float(np.mean(p[:n] * e[:n] ** 2))
    out["error_share_o_prime"] = float(np.mean(p[n:] * e[n : 2 * n] ** 2))
    return out


# ============================================================================ the runs
def _spec(base, case, *, part, robot="ideal", reading, updates="none", noise=None, seed=0, rates=CHOSEN,
          changes=None):
    from drake_aic.config import apply

    L, start = reading
    learn = panda_experiments.updates(*rates) if updates in ("learned", "ramp", "grid") else {}
    if updates == "ramp":
        learn = {**learn, "learning.precision_update": "time_ramp"}
    robot_changes = {**PLAN["robots"], **PLAN["stability"]["extra_robots"]}[robot]
    all_changes = {"run.log_period": PLAN["log_period"], **reading_changes(L, start), **robot_changes,
                   **case.changes, **learn, "run.seed": int(seed), **(changes or {})}
    if noise is not None:
        all_changes["sensor.noise_std"] = float(noise)
    return {"part": part, "robot": robot, "start": start, "segment_length": float(L), "table": case.table,
            "case": case.label, "value": case.value, "updates": updates,
            "kappa_sigma": rates[0] if learn else math.nan, "kappa_tau": rates[1] if learn else math.nan,
            "noise": float(noise if noise is not None else base.sensor.noise_std[0]), "seed": int(seed),
            "scenario": apply(base, all_changes)}


def _cases(tables):
    return [c for c in fidelity.cases() if c.table in tables]


def time_base_specs(base, p) -> list[dict]:
    """Table I/II cases × without / with updates × every reading of the time base."""
    tables = [t for t in PLAN["time_base"]["tables"] if t in p["tables"]]
    return [_spec(base, c, part="time_base", reading=(float(L), start), updates=u)
            for L, start in p["readings"] for c in _cases(tables) for u in ("none", "learned")]


def reading_specs(base, p, reading) -> list[dict]:
    """On one reading: Tables I–III on every robot (seed 0), the seeds, the ramp and the noise levels."""
    controls = [t for t in ("I", "II") if t in p["tables"]]
    # The controls first: on a loaded machine the runs finish in about this order.
    specs = [_spec(base, c, part="noise", reading=reading, updates=u, noise=sigma)
             for sigma in p["noise"] for c in _cases(controls) for u in ("none", "learned", "ramp")]
    specs += [_spec(base, c, part="robots", robot=r, reading=reading, updates=u)
              for r in p["robots"] for c in _cases(p["tables"]) for u in ("none", "learned")]
    specs += [_spec(base, c, part="seeds", reading=reading, updates=u, seed=s)
              for s in range(p["seeds"]) for c in _cases(p["seed_tables"]) for u in ("none", "learned")]
    return specs


def rate_specs(base, p, reading) -> list[dict]:
    """Every (κ_σ, κ_τ) of the grid on every Table I–III case."""
    return [_spec(base, c, part="rates", reading=reading, updates="grid", rates=(float(ks), float(kt)))
            for ks in p["rates_kappa_sigma"] for kt in p["rates_kappa_tau"] for c in _cases(p["tables"])]


def fixed_specs(base, p, table, reading) -> list[dict]:
    """Control (a): each Table I/II case with Σ_o⁻¹, Σ_o'⁻¹, τ⁻¹ fixed at its learned run's final values."""
    L, start = reading
    specs = []
    for c in _cases([t for t in ("I", "II") if t in p["tables"]]):
        row = _row(table[table.part.isin(["time_base", "robots"])], robot="ideal", start=start,
                   segment_length=L, case=c.label, updates="learned", seed=0)
        if row is None or row["status"] != "complete":
            continue
        final = {k: _list(row[f"{k}_end"]) for k in ("sigma_o_inv", "sigma_o_prime_inv", "tau_inv")}
        specs.append(_spec(base, c, part="fixed", reading=reading, updates="fixed",
                           changes={"aic.sigma_o_inv": final["sigma_o_inv"],
                                    "aic.sigma_o_prime_inv": final["sigma_o_prime_inv"],
                                    "aic.tau_inv": final["tau_inv"]}))
    return specs


def _list(cell):
    import json

    return json.loads(cell) if isinstance(cell, str) else list(cell)


def _row(table, **labels):
    t = table
    for k, v in labels.items():
        t = t[t[k] == v]
    return None if t.empty else t.iloc[0]


def _rows(specs, records):
    """One table row a spec: its labels and its run's record (``status: not_run`` where none)."""
    import pandas as pd

    from drake_aic.runs.sweep import run_id

    rows = []
    for spec in specs:
        rid = run_id(spec["scenario"])
        r = records.get(rid) or {"status": "not_run", "message": "", "wall_time": math.nan, "metrics": {}}
        row = {k: spec[k] for k in LABELS}
        row.update(run_id=rid, status=r["status"], message=r["message"], wall_time=r["wall_time"],
                   duration=spec["scenario"].run.duration)
        row.update({k: _cell(r["metrics"].get(k, math.nan)) for k in METRICS})
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(value):
    import json

    return json.dumps(value) if isinstance(value, list) else value


def _records(specs, out_dir) -> dict:
    """The run records already on disk under ``out_dir/runs`` for ``specs`` (run id → record)."""
    from drake_aic.runs.sweep import _done, run_id

    return {rid: r for rid in {run_id(s["scenario"]) for s in specs} if (r := _done(out_dir, rid, False)) is not None}


def run_specs(runner, specs, out_dir, *, progress: str, counts: dict | None = None):
    """Runs ``specs`` through the resumable sweep runner (records in ``out_dir/runs``); one row a spec.
    ``counts["ran"]`` grows by the runs simulated now (the others were on disk)."""
    from drake_aic.runs.sweep import Point, run_id, run_sweep

    unique = {run_id(s["scenario"]): s["scenario"] for s in specs}
    result = run_sweep([Point(s) for s in unique.values()], out_dir, runner=runner, measure=_measure, progress=progress)
    signum, stopped = result.attrs.get("signal"), result.attrs.get("stopped")
    if signum is not None or stopped:
        # A stopped stage ends the study: the next stage depends on this one's rows.
        import signal

        what = signal.Signals(signum).name if signum is not None else stopped
        print(f"drake-aic: {progress}: stopped ({what}) with {len(result)} of {result.attrs.get('planned')} runs; they "
              f"are kept in {out_dir}/runs: the same command resumes, --collect renders what is there", file=sys.stderr)
        raise SystemExit(128 + signum if signum is not None else 1)
    if counts is not None:
        counts["ran"] = counts.get("ran", 0) + int(result.attrs.get("ran", 0))
    return _rows(specs, _records(specs, out_dir))


def _stages(base, p, baseline, evaluate):
    """Stage 1 (the time base, the baseline's schedule, the rates), the best reading, then
    stage 2 (the fixed-gain controls, the best reading's runs); ``evaluate(specs, label)``
    gives their rows."""
    import pandas as pd

    first = time_base_specs(base, p) + reading_specs(base, p, baseline) + rate_specs(base, p, baseline)
    table = evaluate(first, "protocol, stage 1 of 2")
    best = best_reading(table) or baseline
    second = fixed_specs(base, p, table, baseline)
    if best != baseline:
        p_best = {**p, **p["best"]}
        second += reading_specs(base, p_best, best) + (fixed_specs(base, p, table, best) if p["fixed_on_best"] else [])
    table = pd.concat([table, evaluate(second, "protocol, stage 2 of 2")], ignore_index=True)
    return table.drop_duplicates(subset=[*LABELS, "run_id"], ignore_index=True), best


def _baseline(p, quick):
    baseline = (float(PLAN["baseline_reading"]["segment_length"]), PLAN["baseline_reading"]["start"])
    return (float(p["readings"][0][0]), baseline[1]) if quick else baseline


def run_all(out_dir: str, *, workers=None, scheduler=None, profile_name=None, quick=False, collect=False):
    """Every run of the study as one table, and what the run chose. ``collect``: run nothing,
    take the runs already on disk (the rest are rows with ``status: not_run``)."""
    from drake_aic.config import load_scenario
    from drake_aic.runs.sweep import Runner

    p = profile("quick" if quick else profile_name)
    base = load_scenario("panda")
    baseline = _baseline(p, quick)
    counts = {"ran": 0}
    if collect:
        table, best = _stages(base, p, baseline, lambda specs, label: _rows(specs, _records(specs, out_dir)))
        workers_used = 0
    else:
        with Runner(scheduler, workers) as runner:
            table, best = _stages(base, p, baseline,
                                  lambda specs, label: run_specs(runner, specs, out_dir, progress=label, counts=counts))
            workers_used = len(runner.client.scheduler_info().get("workers", {}))
    stability = _cached_stability(base, p, out_dir)
    return table, {"baseline": list(baseline), "best": list(best), "profile": "quick" if quick else (profile_name or "full"),
                   "workers": workers_used, "axes": p, "stability": stability, "collected": bool(collect),
                   "ran": counts["ran"]}


# ============================================================================ the time base
def reading_scores(table, metric=None) -> list[dict]:
    """Per reading of the time base: each Table I/II cell against the paper's, the score
    (mean |ln(ours / paper)|) and whether every cell is within the plan's factor."""
    metric = metric or PLAN["match"]["metric"]
    factor = PLAN["match"]["factor"]
    t = table[table.part.isin(["time_base", "robots"]) & (table.robot == "ideal") & (table.seed == 0)
              & table.updates.isin(["none", "learned"]) & table.table.isin(PLAN["time_base"]["tables"])]
    out = []
    present = set(t.case)
    for (L, start), g in t.groupby(["segment_length", "start"], sort=True):
        cells = []
        for c in [c for c in _cases(PLAN["time_base"]["tables"]) if c.label in present]:
            for k, u in enumerate(("none", "learned")):
                s = g[(g.case == c.label) & (g.updates == u)]
                ours = float(s[metric].iloc[0]) if len(s) and s.status.iloc[0] == "complete" else math.nan
                cells.append({"case": c.label, "updates": u, "ours": ours, "paper": c.paper[k],
                              "ratio": ours / c.paper[k]})
        logs = [abs(math.log(x["ratio"])) if x["ratio"] > 0 and math.isfinite(x["ratio"]) else math.inf
                for x in cells]
        out.append({"segment_length": float(L), "start": start, "cells": cells, "score": float(np.mean(logs)),
                    "worst_ratio": float(max(max(x["ratio"], 1 / x["ratio"]) if x["ratio"] > 0 else math.inf
                                             for x in cells)),
                    "consistent": bool(all(1 / factor <= x["ratio"] <= factor for x in cells))})
    return out


def best_reading(table) -> tuple | None:
    """The reading with the lowest score (None when no reading has all its cells)."""
    scores = [s for s in reading_scores(table) if math.isfinite(s["score"])]
    if not scores:
        return None
    best = min(scores, key=lambda s: (s["score"], s["segment_length"], s["start"]))
    return best["segment_length"], best["start"]


# ============================================================================ statistics
def t_quantile(p: float, dof: int) -> float:
    """The p-quantile of Student's t with ``dof`` degrees of freedom (bisection on its CDF,
    the density integrated by Simpson's rule; |error| < 1e-9 for p ≤ 0.999)."""
    c = math.exp(math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2)) / math.sqrt(dof * math.pi)

    def cdf(x):
        grid = np.linspace(0.0, x, 4001)
        f = c * (1 + grid ** 2 / dof) ** (-(dof + 1) / 2)
        h = grid[1] - grid[0]
        return 0.5 + h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())

    lo, hi = 0.0, 1000.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < p else (lo, mid)
    return 0.5 * (lo + hi)


def interval(values) -> dict:
    """Mean and the 95 % interval of the mean (Student's t) of ``values`` (NaN ones dropped)."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "mean": math.nan, "lo": math.nan, "hi": math.nan}
    if v.size == 1:
        return {"n": 1, "mean": float(v[0]), "lo": math.nan, "hi": math.nan}
    half = t_quantile(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)
    return {"n": int(v.size), "mean": float(v.mean()), "lo": float(v.mean() - half), "hi": float(v.mean() + half)}


# ============================================================================ stability
def _cached_stability(base, p, out_dir) -> dict:
    """:func:`stability_facts`, kept in ``out_dir/stability.json`` for the same robots and
    precisions (linearizing is minutes on a loaded machine; it depends on nothing run)."""
    import json

    from drake_aic.runs.outputs import write_json

    key = {"robots": p["stability_robots"], "precisions": p["stability_precisions"],
           "changes": {r: {**PLAN["robots"], **PLAN["stability"]["extra_robots"]}[r] for r in p["stability_robots"]}}
    path = os.path.join(out_dir, "stability.json")
    if os.path.exists(path):
        with open(path) as saved:
            cached = json.load(saved)
        if cached.get("key") == json.loads(json.dumps(key)):
            return cached["facts"]
    facts = stability_facts(base, p)
    os.makedirs(out_dir, exist_ok=True)
    write_json(path, {"key": key, "facts": facts})
    return facts


def stability_facts(base, p) -> dict:
    """The loop linearized at every goal for the plan's precisions on each robot (the tuned
    Σ_μ⁻¹, learner frozen), and the mass-matrix diagonal at home with and without the
    reflected inertia."""
    from drake_aic.analysis.stability import evaluate
    from drake_aic.plants.franka_effects import FrankaEffects, apply_reflected_inertia
    from drake_aic.plants.panda import make_panda_plant
    from drake_aic.config import apply

    robots = {**PLAN["robots"], **PLAN["stability"]["extra_robots"]}
    rows = []
    for robot in p["stability_robots"]:
        for p_o, p_op in p["stability_precisions"]:
            s = apply(base, {**robots[robot], "aic.sigma_o_inv": float(p_o), "aic.sigma_o_prime_inv": float(p_op)})
            row, _ = evaluate({"robot": robot, "sigma_o_inv": float(p_o), "sigma_o_prime_inv": float(p_op)}, s)
            rows.append({k: row[k] for k in ("robot", "sigma_o_inv", "sigma_o_prime_inv", "spectral_radius",
                                             "stable", "worst_goal", "least_damped_ratio",
                                             "least_damped_frequency_hz", "least_damped_dominant_joint",
                                             "slowest_frequency_hz", "slowest_dominant_joint")})
    diagonals = {}
    for name in ("none", "fr3"):
        plant = make_panda_plant()
        apply_reflected_inertia(plant, FrankaEffects(reflected_inertia=name))
        diagonals[name] = np.diag(plant.CalcMassMatrix(plant.CreateDefaultContext())).tolist()
    return {"rows": rows, "mass_diagonal": diagonals}


# ============================================================================ entry points
def reproduce(out_dir: str, markdown_path: str, *, workers: int | None = None, scheduler: str | None = None,
              quick: bool = False, profile_name: str | None = None, collect: bool = False) -> None:
    """Runs the study (resumable: ``out_dir/runs``), writes its table and ``run.json``, then the report."""
    from drake_aic.experiments.protocol_report import write_report
    from drake_aic.runs.outputs import write_json, write_table

    start = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    table, meta = run_all(os.path.join(out_dir, "sweep"), workers=workers, scheduler=scheduler,
                          profile_name=profile_name, quick=quick, collect=collect)
    wall = time.perf_counter() - start
    if collect:  # the span over which the collected runs finished (their record files' times)
        times = [os.path.getmtime(os.path.join(out_dir, "sweep", "runs", f"{rid}.json"))
                 for rid in set(table[table.status != "not_run"].run_id)]
        wall = (max(times) - min(times) + float(table.wall_time.max())) if times else 0.0
    write_table(table, out_dir, RESULTS)
    write_json(os.path.join(out_dir, RUN_JSON), {**meta, "wall": wall, "nice": None if collect else os.nice(0)})
    write_report(out_dir, markdown_path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/protocol", help="folder for the table, the facts and the runs")
    parser.add_argument("--markdown", help="report path (default: protocol.md beside --out)")
    parser.add_argument("--workers", type=int, default=None, help="embedded cluster's worker processes")
    parser.add_argument("--scheduler", default=None, help="an existing Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--quick", action="store_true", help="shortened runs to check the pipeline (not the results)")
    parser.add_argument("--profile", choices=[k for k in PLAN["profiles"] if k != "quick"], default=None,
                        help="a smaller run of the plan (its report lists what it cut); default: the full plan")
    parser.add_argument("--collect", action="store_true",
                        help="run nothing: the report from the runs already under --out/sweep (the rest: not run)")
    parser.add_argument("--report-only", action="store_true",
                        help="re-render the facts and the report from the table already in --out (no runs)")
    args = parser.parse_args(argv)
    markdown = args.markdown or os.path.join(os.path.dirname(os.path.abspath(args.out)), "protocol.md")
    if args.report_only:
        from drake_aic.experiments.protocol_report import write_report

        write_report(args.out, markdown)
    else:
        reproduce(args.out, markdown, workers=args.workers, scheduler=args.scheduler, quick=args.quick,
                  profile_name=args.profile, collect=args.collect)
    return 0


if __name__ == "__main__":
    sys.exit(main())
