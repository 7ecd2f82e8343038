"""How close to the paper's robot must the simulation be? The Panda's Tables I–III under the
real robot's imperfections, one at a time and together, in both readings of the tables.

``drake-aic reproduce fidelity --out docs/fidelity`` runs the shipped plan
``drake_aic/experiments/plans/fidelity.yaml`` on the sweep runner (:mod:`drake_aic.runs.sweep`):

* **The ablation.** Every Table I–III case of ``plans/panda.yaml`` (Σ_μ⁻¹, τ⁻¹, payload),
  without updates and with the paper's updates at the rates ``reproduce panda`` chose, on
  the ideal robot, on each imperfection of :mod:`drake_aic.plants.franka_effects` alone
  (torque filter, command delay, residual and whole identified friction, gravity-model
  error) and on the ``franka_like`` preset.
* **Both readings** of the tables: the baseline's 30 s pick-and-place, and a single 6 s step
  from home to Center. MAE on the true q and on the belief μ, over all 7 joints and over
  the 6 the paper's figure shows.
* **The learning rate re-chosen** on the ``franka_like`` robot by the panda plan's rule, and
  run on every case.
* **Table III's tuned controllers** (tuned on the ideal robot) re-run on the ideal and the
  ``franka_like`` robot.

It writes ``results.parquet`` / ``results.csv`` (one row a run), ``run.json`` (what the
run chose), ``fidelity.json`` (the facts the report states) and a figure into ``--out``,
and the report from ``templates/fidelity.md``; ``python -m drake_aic.experiments.fidelity
--report-only`` re-renders the last three from the saved table.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from drake_aic.experiments import panda as panda_experiments
from drake_aic.experiments.plans import load_plan

PLAN = load_plan("fidelity")
PANDA = panda_experiments.PLAN
CHOSEN = (PANDA["chosen"]["kappa_sigma"], PANDA["chosen"]["kappa_tau"])
TABLES = {"I": "table_I", "II": "table_II", "III": "table_III"}
RESULTS = "results"  # results.parquet, results.csv
FACTS_JSON = "fidelity.json"  # the facts the report states
RUN_JSON = "run.json"  # what the run chose and how long it took (the report's other inputs)
FIGURE = "fidelity_ratios.png"
#: A case counts as made worse by the updates when its MAE with updates exceeds this
#: multiple of its MAE without (the report gives every ratio).
UNSTABLE = 2.0


@dataclass(frozen=True)
class Case:
    """One case of the paper's Tables I–III: its table, field, value and the paper's MAE."""

    table: str
    field: str
    value: float
    paper: tuple  # (no updates, with updates), rad

    @property
    def label(self) -> str:
        symbol = {"aic.sigma_mu_inv": "Σ_μ⁻¹", "aic.tau_inv": "τ⁻¹", "robot.payload_mass": "m"}[self.field]
        unit = " kg" if self.field == "robot.payload_mass" else " I"
        return f"{symbol} = {self.value:g}{unit}"

    @property
    def changes(self) -> dict:
        return {self.field: float(self.value)}


def cases() -> list[Case]:
    """Every case of Tables I–III (plans/panda.yaml), in the paper's order."""
    out = []
    for table, key in TABLES.items():
        t = PANDA[key]
        out += [Case(table, t["field"], float(v), tuple(p)) for v, p in zip(t["cases"], t["paper"])]
    return out


def _measure(run) -> dict:
    """Worker side: the MAEs of one run on q and on μ, over all joints and the shown ones,
    and where the learned hyperparameters ended (NaN where the run has none)."""
    from drake_aic.runs.metrics import mae

    d, n = run.data, run.scenario.num_joints
    shown = list(PLAN["shown_joints"])
    out = {"mae_q": mae(d["q"], d["target"]), "mae_q_shown": mae(d["q"][shown], d["target"][shown])}
    belief = d["belief"][:n] if "belief" in d else None
    out["mae_mu"] = mae(belief, d["target"]) if belief is not None else math.nan
    out["mae_mu_shown"] = mae(belief[shown], d["target"][shown]) if belief is not None else math.nan
    out["tau_inv_end"] = float(np.mean(d["tau_inverse"][:, -1])) if "tau_inverse" in d else math.nan
    out["sigma_o_inv_end"] = float(np.mean(d["sensory_precision"][:n, -1])) if "sensory_precision" in d else math.nan
    return out


# ============================================================================ the runs
def _spec(base, case: Case, *, robot, reading, updates="none", kappa_sigma=math.nan, controller="aic", changes=None):
    """One run: ``case`` on ``robot`` in ``reading`` (plus ``changes``), and the labels of its table row."""
    from drake_aic.config import apply

    scenario = apply(base, {**PLAN["readings"][reading], **PLAN["robots"][robot], **case.changes, **(changes or {})})
    return {"robot": robot, "reading": reading, "table": case.table, "case": case.label, "value": case.value,
            "updates": updates, "kappa_sigma": kappa_sigma, "controller": controller, "scenario": scenario}


def _learning(base, case, robot, reading, kappa_sigma, label):
    """``case`` with the paper's updates at κ_σ = ``kappa_sigma`` and the chosen κ_τ."""
    return _spec(base, case, robot=robot, reading=reading, updates=label, kappa_sigma=kappa_sigma,
                 changes=panda_experiments.updates(kappa_sigma, CHOSEN[1]))


def _shorten(spec, duration):
    from drake_aic.config import apply

    return {**spec, "scenario": apply(spec["scenario"], {"run.duration": duration})}


def ablation_specs(base, robots, readings) -> list[dict]:
    """Every case × robot × reading, without updates and with the chosen ones."""
    return [spec for robot in robots for reading in readings for case in cases()
            for spec in (_spec(base, case, robot=robot, reading=reading),
                         _learning(base, case, robot, reading, CHOSEN[0], "chosen"))]


def rechoose_specs(base, robot, grid, *, reading="pick_and_place") -> list[dict]:
    """The panda plan's learning-rate rule on ``robot``: κ_σ over ``grid`` at the chosen κ_τ, Table I/II cases."""
    return [_learning(base, c, robot, reading, ks, "grid") for ks in grid for c in cases() if c.table in ("I", "II")]


def rechosen_specs(base, robot, kappa_sigma, readings) -> list[dict]:
    """Every case on ``robot`` in every reading with updates at the re-chosen κ_σ."""
    return [_learning(base, c, robot, reading, kappa_sigma, "rechosen") for reading in readings for c in cases()]


def controller_specs(names, robots) -> list[dict]:
    """Table III's controllers at the panda plan's tuned scales, on each robot, every payload (0 kg too)."""
    payloads = (0.0,) + tuple(PANDA["table_III"]["cases"])
    return [_spec(panda_experiments.tuned_scenario(name), Case("III", "robot.payload_mass", float(m), ()), robot=robot,
                  reading="pick_and_place", controller=name) for robot in robots for name in names for m in payloads]


def _rows(runner, specs, desc) -> list[dict]:
    results = runner.map([s["scenario"] for s in specs], measure=_measure, progress=desc)
    rows = []
    for spec, r in zip(specs, results):
        row = {k: v for k, v in spec.items() if k != "scenario"}
        row.update(status=r["status"], message=r["message"], wall_time=r["wall_time"], duration=spec["scenario"].run.duration)
        for key in ("mae_q", "mae_q_shown", "mae_mu", "mae_mu_shown", "tau_inv_end", "sigma_o_inv_end", "overshoot_rad",
                    "effort_limited_steps", "rate_limited_steps", "clipped_steps"):
            row[key] = r["metrics"].get(key, math.nan)
        rows.append(row)
    return rows


def run_all(*, workers: int | None = None, scheduler: str | None = None, quick: bool = False):
    """Every run of the study as a table (pandas DataFrame, one row a run) and the re-chosen κ_σ."""
    import pandas as pd

    from drake_aic.config import load_scenario
    from drake_aic.runs.sweep import Runner

    q = PLAN["quick"] if quick else {}
    base = load_scenario("panda")
    robots = list(q.get("robots", PLAN["robots"]))
    readings = list(PLAN["readings"])
    grid = list(q.get("kappa_sigma_grid", PLAN["kappa_sigma_grid"]))
    names = list(q.get("controllers", PLAN["controllers"]))
    shorten = (lambda specs: [_shorten(s, q["duration"]) for s in specs]) if quick else (lambda specs: specs)

    with Runner(scheduler, workers) as runner:
        rows = _rows(runner, shorten(ablation_specs(base, robots, readings)
                                     + rechoose_specs(base, PLAN["rechoose_on"], [k for k in grid if k != CHOSEN[0]])
                                     + controller_specs(names, [r for r in PLAN["controllers_on"] if r in robots])),
                     "fidelity")
        table = pd.DataFrame(rows)
        means = rechoose_means(table)
        best = min(means, key=lambda k: (means[k], k))
        if best == CHOSEN[0]:  # the chosen runs on this robot are the re-chosen ones
            t = table[(table.robot == PLAN["rechoose_on"]) & (table.updates == "chosen")]
            rechosen = t.assign(updates="rechosen")
        else:
            rechosen = pd.DataFrame(_rows(runner, shorten(rechosen_specs(base, PLAN["rechoose_on"], best, readings)),
                                                "re-chosen κ_σ"))
        workers_used = len(runner.client.scheduler_info().get("workers", {}))
    table = pd.concat([table, rechosen], ignore_index=True)
    return table, {"rechosen_kappa_sigma": best, "rechoose_means": means, "workers": workers_used}


def rechoose_means(table) -> dict:
    """Mean pick-and-place MAE (q) over the Table I/II cases at each κ_σ on the re-choosing robot."""
    t = table[(table.robot == PLAN["rechoose_on"]) & (table.reading == "pick_and_place") & (table.controller == "aic")
              & table.table.isin(["I", "II"]) & table.updates.isin(["grid", "chosen"])]
    return {float(k): float(v) for k, v in t.groupby("kappa_sigma").mae_q.mean().items()}


# ============================================================================ the facts
def _mae(table, robot, reading, case: Case, updates, metric="mae_q"):
    t = table[(table.robot == robot) & (table.reading == reading) & (table.controller == "aic")
              & (table.table == case.table) & (table.value == case.value) & (table.updates == updates)]
    return float(t[metric].iloc[0]) if len(t) else math.nan


def trends(table, robot, reading, updates="chosen", metric="mae_q") -> dict:
    """The paper's trends on one robot and reading: the no-update rise over Σ_μ⁻¹, the
    with/without ratios at Σ_μ⁻¹ = 0.5 and τ⁻¹ = 3, the mean payload ratio; the paper's beside."""
    t1 = [c for c in cases() if c.table == "I"]
    t2_worst = max((c for c in cases() if c.table == "II"), key=lambda c: c.value)
    payloads = [c for c in cases() if c.table == "III"]

    def m(c, u):
        return _mae(table, robot, reading, c, u, metric)

    no = [m(c, "none") for c in t1]
    ratio = {c: m(c, updates) / m(c, "none") for c in cases()}
    paper_no = [c.paper[0] for c in t1]
    return {
        "robot": robot, "reading": reading, "tuned": no[0], "paper_tuned": paper_no[0],
        "rise": no[-1] / no[0], "paper_rise": paper_no[-1] / paper_no[0],
        "rise_mid": no[1] / no[0], "paper_rise_mid": paper_no[1] / paper_no[0],
        "rising": bool(all(b > a for a, b in zip(no, no[1:]))),
        "ratio_sigma": ratio[t1[-1]], "paper_ratio_sigma": t1[-1].paper[1] / t1[-1].paper[0],
        "ratio_tau": ratio[t2_worst], "paper_ratio_tau": t2_worst.paper[1] / t2_worst.paper[0],
        "ratio_payload": float(np.mean([ratio[c] for c in payloads])),
        "paper_ratio_payload": float(np.mean([c.paper[1] / c.paper[0] for c in payloads])),
        "with_updates_max": max(m(c, updates) for c in cases()),
        "worse": [c.label for c in cases() if ratio[c] > UNSTABLE],
        "payload_helps": bool(all(ratio[c] < 1 for c in payloads)),
        "milder": bool(ratio[t1[-1]] < 1 and ratio[t2_worst] < 1),
        "labels": {"sigma": t1[-1].label, "tau": t2_worst.label},
    }


def case_table(table, robot, reading, updates="chosen") -> list[dict]:
    """Tables I–III on one robot and reading: per case, the paper's and our four MAEs, without and with updates."""
    rows = []
    for c in cases():
        r = {"table": c.table, "label": c.label, "paper": c.paper, "paper_ratio": c.paper[1] / c.paper[0]}
        for metric in ("mae_q", "mae_q_shown", "mae_mu", "mae_mu_shown"):
            no, yes = (_mae(table, robot, reading, c, u, metric) for u in ("none", updates))
            r[metric] = (no, yes, yes / no)
        rows.append(r)
    return rows


def controllers_table(table) -> list[dict]:
    """Table III's controllers: MAE (q) per payload on each robot they were re-run on."""
    t = table[table.controller != "aic"]
    rows = []
    for name in dict.fromkeys(t.controller):
        row = {"name": name, "robots": {}}
        for robot in dict.fromkeys(t.robot):
            s = t[(t.controller == name) & (t.robot == robot)].sort_values("value")
            row["robots"][robot] = {"mae": s.mae_q.tolist(), "status": s.status.tolist(),
                                    "effort_limited": int(s.effort_limited_steps.sum()),
                                    "effort_limited_by_payload": [int(x) for x in s.effort_limited_steps],
                                    "rate_limited_by_payload": [int(x) for x in s.rate_limited_steps]}
        rows.append(row)
    return rows


def facts(table, meta) -> dict:
    """Everything the report states, computed from the table."""
    robots = list(dict.fromkeys(table.robot))
    readings = list(dict.fromkeys(table.reading))
    summary = {reading: [trends(table, r, reading) for r in robots] for reading in readings}
    rechoose = PLAN["rechoose_on"]
    summary_rechosen = {reading: trends(table, rechoose, reading, updates="rechosen") for reading in readings}
    appear = {reading: [t["robot"] for t in rows if t["rising"]] for reading, rows in summary.items()}
    milder = {reading: [t["robot"] for t in rows if t["milder"]] for reading, rows in summary.items()}
    worse = {reading: [t for t in rows if t["worse"]] for reading, rows in summary.items()}
    rise = {reading: [t["robot"] for t in rows if t["rise"] > UNSTABLE] for reading, rows in summary.items()}
    payload = {reading: [t["robot"] for t in rows if t["payload_helps"]] for reading, rows in summary.items()}
    by_robot = {reading: {t["robot"]: t for t in rows} for reading, rows in summary.items()}
    tuned = next(c for c in cases() if c.table == "I")
    sigma_end = {r: _mae(table, r, "pick_and_place", tuned, "chosen", "sigma_o_inv_end") for r in robots}
    return {
        "robots": robots, "readings": readings, "summary": summary, "by_robot": by_robot, "sigma_end": sigma_end, "summary_rechosen": summary_rechosen,
        "n_cases": len(cases()), "appear": appear, "milder": milder, "worse": worse, "rise": rise, "payload": payload, "factor": UNSTABLE,
        "cases": {reading: {r: case_table(table, r, reading) for r in ("ideal", rechoose) if r in robots}
                  for reading in readings},
        "cases_rechosen": {reading: case_table(table, rechoose, reading, updates="rechosen") for reading in readings},
        "controllers": controllers_table(table), **meta,
    }


def _modes(row) -> dict:
    keys = ("spectral_radius", "stable", "worst_goal", "least_damped_frequency_hz", "least_damped_ratio",
            "least_damped_dominant_joint")
    return {k: row[k] for k in keys}


def stability_facts(quick: bool = False) -> dict:
    """The loop linearized at every goal, learner frozen (:mod:`drake_aic.analysis.stability`):
    on each robot of the plan's ``stability`` the tuned AIC with Σ_o⁻¹ and Σ_o'⁻¹ over their
    grids, and Table III's baseline (its tuned scale, 0 kg); per point ρ and the least-damped
    oscillatory mode (frequency, damping ratio, dominant joint)."""
    from drake_aic.analysis.stability import evaluate
    from drake_aic.config import apply, load_scenario

    st = {**PLAN["stability"], **(PLAN["quick"]["stability"] if quick else {})}
    base = load_scenario("panda")
    grid = []
    for robot in st["robots"]:
        for p_o in st["sigma_o_inv"]:
            for p_op in st["sigma_o_prime_inv"]:
                changes = {**PLAN["robots"][robot], "aic.sigma_o_inv": float(p_o), "aic.sigma_o_prime_inv": float(p_op)}
                row, _ = evaluate({}, apply(base, changes))
                grid.append({"robot": robot, "sigma_o_inv": float(p_o), "sigma_o_prime_inv": float(p_op), **_modes(row)})
    baseline = panda_experiments.tuned_scenario("baseline")
    base_rows = {robot: _modes(evaluate({}, apply(baseline, PLAN["robots"][robot]))[0]) for robot in st["robots"]}
    first_unstable = {}
    for robot in st["robots"]:
        by_p_op = {}
        for r in grid:
            if r["robot"] == robot:
                by_p_op.setdefault(r["sigma_o_prime_inv"], []).append(r)
        stable_up_to = [v for v, rs in sorted(by_p_op.items()) if all(x["stable"] for x in rs)]
        unstable = [(v, rs) for v, rs in sorted(by_p_op.items()) if not any(x["stable"] for x in rs)]
        first = unstable[0] if unstable else None
        first_unstable[robot] = {
            "stable_up_to": max(stable_up_to) if stable_up_to else None,
            "unstable_from": first[0] if first else None,
            "mode": max(first[1], key=lambda x: x["spectral_radius"]) if first else None,
        }
    tuned = {robot: next(r for r in grid if r["robot"] == robot and r["sigma_o_inv"] == st["sigma_o_inv"][0]
                         and r["sigma_o_prime_inv"] == st["sigma_o_prime_inv"][0]) for robot in st["robots"]}
    return {"grid": grid, "baseline": base_rows, "first_unstable": first_unstable, "tuned": tuned}


# ============================================================================ outputs
def plot_ratios(f: dict, path: str) -> None:
    """Bars per robot of the three paper trends, one row per reading; the paper's value dashed."""
    from drake_aic.experiments.figures import plt, save

    keys = (("rise", "no updates: MAE(Σ_μ⁻¹ = 0.5) / MAE(0.1)"), ("ratio_sigma", "with / without updates, Σ_μ⁻¹ = 0.5"),
            ("ratio_tau", "with / without updates, τ⁻¹ = 3"))
    fig, axes = plt.subplots(len(f["readings"]), 3, figsize=(12, 3.2 * len(f["readings"])), squeeze=False)
    for row, reading in zip(axes, f["readings"]):
        rows = f["summary"][reading]
        for ax, (key, title) in zip(row, keys):
            values = [r[key] for r in rows]
            ax.bar(range(len(rows)), values, color=["C0" if np.isfinite(v) else "C3" for v in values])
            ax.axhline(rows[0][f"paper_{key}"], color="k", ls="--", lw=1, label="paper")
            ax.axhline(1.0, color="0.5", lw=0.8)
            ax.set_xticks(range(len(rows)), [r["robot"] for r in rows], rotation=35, ha="right", fontsize=8)
            ax.set_yscale("log")
            ax.set_title(f"{title}\n({reading.replace('_', '-')})", fontsize=9)
            ax.grid(alpha=0.3, axis="y")
            ax.legend(fontsize=7)
    save(fig, path)


def reproduce(out_dir: str, markdown_path: str, *, workers: int | None = None, scheduler: str | None = None,
              quick: bool = False) -> None:
    """Runs the study, writes the table and the run's facts into ``out_dir``, then the report."""
    from drake_aic.runs.outputs import write_json, write_table

    start = time.perf_counter()
    table, meta = run_all(workers=workers, scheduler=scheduler, quick=quick)
    os.makedirs(out_dir, exist_ok=True)
    write_table(table, out_dir, RESULTS)
    write_json(os.path.join(out_dir, RUN_JSON), {**meta, "quick": quick, "wall": time.perf_counter() - start})
    write_report(out_dir, markdown_path)


def write_report(out_dir: str, markdown_path: str) -> None:
    """The facts, the figure and the report from the table and the run facts saved in
    ``out_dir`` (``--report-only`` re-renders them without running anything)."""
    import importlib.metadata
    import json

    import pandas as pd

    from drake_aic.config import load_scenario
    from drake_aic.experiments.report import render
    from drake_aic.runs.outputs import write_atomic, write_json

    table = pd.read_parquet(os.path.join(out_dir, f"{RESULTS}.parquet"))
    with open(os.path.join(out_dir, RUN_JSON)) as saved:
        run = json.load(saved)
    meta = {k: run[k] for k in ("rechosen_kappa_sigma", "workers")}
    meta["rechoose_means"] = {float(k): v for k, v in run["rechoose_means"].items()}
    f = facts(table, meta)
    f["stability"] = stability_facts(quick=run["quick"])
    write_json(os.path.join(out_dir, FACTS_JSON), f)
    plot_ratios(f, os.path.join(out_dir, FIGURE))
    rel = os.path.relpath(os.path.abspath(out_dir), os.path.dirname(os.path.abspath(markdown_path)))
    text = render("fidelity.md", f=f, plan=PLAN, chosen=CHOSEN, quick=run["quick"], runs=len(table),
                  figure=f"{rel}/{FIGURE}", table_path=f"{rel}/{RESULTS}.csv", wall=run["wall"],
                  cpu=float(table.wall_time.sum()), drake=importlib.metadata.version("drake"),
                  robot_changes=PLAN["robots"], readings=PLAN["readings"], shown=[j + 1 for j in PLAN["shown_joints"]],
                  sigma_o0=float(np.mean(load_scenario("panda").per_joint("aic.sigma_o_inv"))),
                  sigma_op0=float(np.mean(load_scenario("panda").per_joint("aic.sigma_o_prime_inv"))))

    def write(path):
        with open(path, "w") as out:
            out.write(text)

    write_atomic(markdown_path, write)
    print(f"wrote {markdown_path} and {out_dir}/ ({len(table)} runs)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/fidelity", help="folder for the table, the facts and the figure")
    parser.add_argument("--markdown", help="report path (default: fidelity.md beside --out)")
    parser.add_argument("--workers", type=int, default=None, help="embedded cluster's worker processes")
    parser.add_argument("--scheduler", default=None, help="an existing Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--quick", action="store_true", help="shortened runs to check the pipeline (not the results)")
    parser.add_argument("--report-only", action="store_true",
                        help="re-render the facts, figure and report from the table already in --out (no runs)")
    args = parser.parse_args(argv)
    markdown = args.markdown or os.path.join(os.path.dirname(os.path.abspath(args.out)), "fidelity.md")
    if args.report_only:
        write_report(args.out, markdown)
    else:
        reproduce(args.out, markdown, workers=args.workers, scheduler=args.scheduler, quick=args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
