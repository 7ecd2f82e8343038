"""``drake-aic reproduce controllers --out docs/controllers``: the AIC, the u-AIC, the MRAC,
Drake's PidController and InverseDynamicsController side by side on the Panda.

Every controller runs the same 30 s pick-and-place of docs/results.md (the same plant,
goals, sensor noise and effort limits) with no payload and Table III's heaviest (3 kg), and once more on the
``franka_like`` robot (libfranka's torque filter, a command delay, residual friction;
drake_aic/plants/franka_effects.py). The tuned controllers are Table III's (each one's free
scale matched to the AIC's no-payload MAE by ``gain_search``, the scales of the plan's
``tuned_scales``); the u-AIC and the MRAC run both with their published gains and, once
``reproduce panda`` has tuned them, at their Table III scale. Beside the
runs, each controller's loop linearized at rest on the goals (drake_aic/analysis/stability.py;
the MRAC with its adaptation frozen, the learner frozen). The numbers go into
``controllers.csv`` (one row a run) and the report ``controllers.md`` beside the figure
folder is the template ``templates/controllers.md`` filled from them.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from drake_aic.experiments.figures import plt, save

PAYLOADS = (0.0, 3.0)  # no payload and Table III's heaviest
ROBOT = "franka_like"  # the extra column: the real robot's imperfections
KEEP = ("t", "q", "target", "torque_command")
DECIMATE = 10  # the error traces kept for the figure: every 10th step


def lineup():
    """(name, label, scenario) of every controller compared, in the report's order."""
    from drake_aic.config import load_scenario
    from drake_aic.experiments import panda

    return [
        ("aic", "AIC, no updates (the paper's tuning)", load_scenario("panda")),
        ("aic_updates", "AIC with updates of τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹", panda.demo_scenario()),
        ("uaic", "u-AIC, published gains (franka_dev)", load_scenario("panda", changes={"controller": "uaic"})),
        ("mrac", "MRAC, published gains (franka)", load_scenario("panda", changes={"controller": "mrac"})),
        *[(f"{name}_tuned", f"{label}, tuned (Table III)", panda.tuned_scenario(name))
          for name, label in (("uaic", "u-AIC"), ("mrac", "MRAC")) if name in panda.PLAN["tuned_scales"]],
        ("pid", "Drake PidController, full PID, tuned (Table III)", panda.tuned_scenario("pid3")),
        ("idc", "Drake InverseDynamicsController, tuned (Table III)", panda.tuned_scenario("idc")),
    ]


def cases():
    """(controller name, column, scenario) of every run: each payload, then the franka_like robot."""
    out = []
    for name, _, scenario in lineup():
        for m in PAYLOADS:
            out.append((name, f"{m:g} kg", scenario.replace({"robot.payload_mass": m})))
        out.append((name, ROBOT, scenario.replace({"robot.effects": ROBOT})))
    return out


def _row(name, column, run) -> dict:
    s, summary, d = run.scenario, run.summary, run.data
    metrics = summary.get("metrics", summary)
    torque = np.abs(d["torque_command"])
    return {
        "controller": name, "column": column, "status": summary["status"], "mae": float(metrics["mae"]),
        "overshoot_rad": float(metrics["overshoot_rad"]), "settling_time": float(metrics["settling_time"]),
        "peak_torque": float(torque.max()), "effort_limited_steps": int(np.sum(metrics.get("effort_limited_steps", 0))),
        "payload_mass": s.robot.payload_mass, "robot": s.robot.effects,
    }


def _stability(name, scenario) -> dict:
    """ρ at the worst goal of the loop linearized at rest (NaN where Drake's controllers have
    continuous state, which the discrete linearization does not cover)."""
    from drake_aic.analysis import stability as st

    if scenario.controller not in st.LINEARIZED:
        return {"controller": name, "spectral_radius": math.nan, "worst_goal": "", "slowest_rate": math.nan,
                "slowest_frequency_hz": math.nan, "slowest_joint": 0}
    worst, lin, _ = st.linearize_scenario(scenario)
    slow = lin.slowest_mode()
    return {"controller": name, "spectral_radius": lin.spectral_radius, "worst_goal": worst,
            "slowest_rate": slow.rate, "slowest_frequency_hz": slow.frequency, "slowest_joint": slow.dominant_joint}


def _plot_traces(runs, labels, path):
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for name, run in runs.items():
        t, err = run.data["t"], np.abs(run.data["target"] - run.data["q"]).mean(axis=0)
        ax.plot(t[::DECIMATE], err[::DECIMATE], lw=1, label=labels[name])
    ax.set_yscale("log")
    ax.set_ylim(1e-4, 2.0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean |μ_d − q| over joints (rad)")
    ax.set_title("pick-and-place, no payload, ideal robot", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    save(fig, path)


def _plot_payload(rows, labels, path):
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for name, label in labels.items():
        mae = [next(r["mae"] for r in rows if r["controller"] == name and r["column"] == f"{m:g} kg") for m in PAYLOADS]
        ax.plot(PAYLOADS, mae, "o-", label=label)
    ax.set_yscale("log")
    ax.set_xlabel("payload (kg)")
    ax.set_ylabel("MAE (rad)")
    ax.set_title("MAE against the payload (every controller tuned at 0 kg)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save(fig, path)


def reproduce(out_dir: str, markdown_path: str, *, workers: int = 2, scheduler=None, quick: bool = False) -> None:
    """Runs every case on ``workers`` processes, writes the figures, ``controllers.csv`` and the report."""
    import pandas as pd

    from drake_aic.config import json_safe
    from drake_aic.experiments import panda
    from drake_aic.experiments.report import render
    from drake_aic.runs.outputs import write_json, write_table
    from drake_aic.runs.sweep import simulate_many

    start = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    labelled = cases()
    if quick:
        labelled = [(n, c, s.replace({"run.duration": 0.5})) for n, c, s in labelled]
    from drake_aic.runs.store import RunStore

    # Every run kept as it finishes (emptied when the package's code changes): a stopped
    # study started again runs only what is missing.
    store = RunStore(os.path.join(out_dir, ".runs"), code_stamp=True)
    runs = simulate_many([s for _, _, s in labelled], max_workers=workers, keep=KEEP, store=store)
    rows = [_row(name, column, run) for (name, column, _), run in zip(labelled, runs)]
    write_table(pd.DataFrame(rows), out_dir, "controllers")
    line = lineup()
    labels = {name: label for name, label, _ in line}
    stability = [_stability(name, s) for name, _, s in line]
    write_table(pd.DataFrame(stability), out_dir, "controllers_stability")
    no_payload = {name: run for (name, column, _), run in zip(labelled, runs) if column == "0 kg"}
    _plot_traces(no_payload, labels, os.path.join(out_dir, "controllers_traces.png"))
    _plot_payload(rows, labels, os.path.join(out_dir, "controllers_payload.png"))

    def cell(name, column, key="mae"):
        return next(r[key] for r in rows if r["controller"] == name and r["column"] == column)

    table = []
    for name, label, scenario in line:
        rho = next(r for r in stability if r["controller"] == name)
        table.append(dict(
            name=name, label=label, controller=scenario.controller,
            mae={f"{m:g}": cell(name, f"{m:g} kg") for m in PAYLOADS}, robot=cell(name, ROBOT),
            robot_limited=cell(name, ROBOT, "effort_limited_steps"),
            growth=cell(name, "3 kg") / cell(name, "0 kg"), robot_ratio=cell(name, ROBOT) / cell(name, "0 kg"),
            overshoot=cell(name, "0 kg", "overshoot_rad"), settling=cell(name, "0 kg", "settling_time"),
            peak_torque=cell(name, "0 kg", "peak_torque"), limited=cell(name, "0 kg", "effort_limited_steps"),
            rho=rho["spectral_radius"], goal=rho["worst_goal"], mode_hz=rho["slowest_frequency_hz"],
            mode_joint=rho["slowest_joint"],
            status=sorted({r["status"] for r in rows if r["controller"] == name}),
        ))
    by_name = {t["name"]: t for t in table}
    tuned = [t for t in table if t["name"] != "aic_updates"]
    facts = dict(
        table=table, c=by_name, scales=panda.PLAN["tuned_scales"], payloads=[f"{m:g}" for m in PAYLOADS], robot=ROBOT, quick=quick,
        runs=len(rows), workers=workers, wall_min=(time.perf_counter() - start) / 60,
        best_3kg=min(tuned, key=lambda t: t["mae"]["3"]), worst_3kg=max(tuned, key=lambda t: t["mae"]["3"]),
        best_robot=min(tuned, key=lambda t: t["robot"]), worst_robot=max(tuned, key=lambda t: t["robot"]),
        out=out_dir, figures=os.path.relpath(out_dir, os.path.dirname(os.path.abspath(markdown_path))),
    )
    write_json(os.path.join(out_dir, "controllers_numbers.json"), json_safe({k: v for k, v in facts.items()}))
    with open(markdown_path, "w") as f:
        f.write(render("controllers.md", **facts))
