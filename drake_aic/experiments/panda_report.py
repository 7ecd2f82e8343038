"""The Panda report: figures, ``panda_results.json`` and docs/results.md from the runs of
:func:`drake_aic.experiments.panda.run_all` (:func:`reproduce`; ``python -m
drake_aic.experiments.panda_report``)."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys

import numpy as np

from drake_aic.experiments.figures import plot_error_traces, plot_pick_and_place, plot_step_response
from drake_aic.experiments.report import render
from drake_aic.experiments import panda
from drake_aic.experiments.panda import (
    BASELINE,
    BASELINE_KAPPA_A_GAZEBO,
    FIG7_DURATION,
    FIG7_GOAL,
    FIG7_SIGMA_MU_INV,
    MATCH_TOLERANCE,
    MAX_SEARCH_STEPS,
    PLAN,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    PAPER_TABLE_III,
    PAYLOADS,
    RESULTS_JSON,
    _joint_damping,
)


# ============================================================================ report helpers
def _band() -> str:
    from drake_aic.runs.metrics import SETTLING_BAND

    return f"{SETTLING_BAND:.0%}"


def _ideal_first_order_mae(scenario, tau_inv: float) -> float:
    """MAE of joints that follow the prior's path μ' = τ⁻¹(μ_d − μ) exactly from the
    initial pose through the schedule: the MAE the prior itself asks for."""
    from drake_aic.runs.targets import initial_position, target_schedule

    times, values = target_schedule(scenario)
    ends = np.append(times[1:], scenario.run.duration)
    q = initial_position(scenario)
    total = 0.0
    for start, end, goal in zip(times, ends, values.T):
        span = end - start
        step = np.abs(goal - q)
        total += float(np.sum(step)) * (1.0 - math.exp(-tau_inv * span)) / tau_inv
        q = goal - (goal - q) * math.exp(-tau_inv * span)
    return total / (scenario.num_joints * scenario.run.duration)


def _ratio_text(ours, paper):
    return f"{ours / paper:.1f}×" if paper > 0 and math.isfinite(ours) else "—"


def write_outputs(raw: dict, out_dir: str, markdown_path: str) -> None:
    """Figures, panda_results.json and the report from the runs of :func:`_run_all`."""
    base, m_diag, cases, no_update, sweep, state, R = (
        raw[k] for k in ("base", "m_diag", "cases", "no_update", "sweep", "state", "R")
    )
    aic_payload, baseline_published, fig7_without = raw["aic_payload"], raw["baseline_published"], raw["fig7_without"]
    tunings = raw["tunings"]
    os.makedirs(out_dir, exist_ok=True)
    chosen = state["chosen"]
    main_result = R[sweep[chosen][cases[0][1]]["key"]]
    main_run = main_result["run"]
    wall = raw["wall"]

    # -- figures
    figures = {}
    figures["fig7"] = "fig6_step_sigma_mu_0.3.png"
    plot_step_response(
        R[fig7_without["key"]]["run"],
        R[state["fig7_with"]["key"]]["run"],
        os.path.join(out_dir, figures["fig7"]),
        title=(
            f"Step home → {FIG7_GOAL} goal at Σ_μ⁻¹ = {FIG7_SIGMA_MU_INV:g} I "
            f"(updates: κ_σ = {chosen[0]:g}, κ_τ = {chosen[1]:g} 1/s)"
        ),
    )
    figures["pick_and_place"] = "pick_and_place.png"
    plot_pick_and_place(main_run, os.path.join(out_dir, figures["pick_and_place"]))
    figures["tables_12"] = "tables_I_II_error.png"
    plot_error_traces(
        [
            (
                f"Table {table}: {label}",
                [
                    ("no updates", R[no_update[label]["key"]], "tab:red"),
                    ("with updates", R[sweep[chosen][label]["key"]], "tab:blue"),
                ],
            )
            for table, label, _ in cases
        ],
        os.path.join(out_dir, figures["tables_12"]),
        suptitle="Pick-and-place tracking error, without and with updates (chosen κ_σ, κ_τ)",
    )
    controllers = _table3_rows(state, R, no_update[cases[0][1]], main_result, aic_payload, baseline_published, tunings)
    figures["table3"] = "table_III_payload_error.png"
    styles = ["tab:red", "tab:blue", "tab:gray", "tab:green", "tab:purple", "tab:orange", "tab:brown"]
    plot_error_traces(
        [
            (
                f"payload {m:g} kg",
                [(row["label"], row["results"][m], style) for row, style in zip(controllers, styles) if m in row["results"]],
            )
            for m in (0.0,) + PAYLOADS
        ],
        os.path.join(out_dir, figures["table3"]),
        suptitle="Pick-and-place tracking error with payloads (controllers tuned alike at 0 kg)",
        cols=2,
    )

    # -- report
    context = dict(
        base=base,
        cases=cases,
        no_update=no_update,
        sweep=sweep,
        state=state,
        R=R,
        tunings=tunings,
        controllers=controllers,
        figures=figures,
        out_dir=out_dir,
        markdown_path=markdown_path,
        wall=wall,
        cpu=raw["cpu"],
        runs=len(R),
        workers=raw["workers"],
        quick=raw["quick"],
        m_diag=m_diag,
        fig7_without=R[fig7_without["key"]],
        fig7_with=R[state["fig7_with"]["key"]],
        baseline_gazebo=R[raw["baseline_gazebo"]["key"]],
        main=main_result,
    )
    text = _report(context)
    os.makedirs(os.path.dirname(os.path.abspath(markdown_path)), exist_ok=True)
    with open(markdown_path, "w") as f:
        f.write(text)
    if not raw["quick"]:  # the protocol study's block (docs/protocol.md), kept across reruns
        from drake_aic.experiments.protocol_report import refresh_results

        refresh_results(markdown_path)
    _write_json(os.path.join(out_dir, RESULTS_JSON), context)
    print(f"wrote {markdown_path} and {len(figures)} figures into {out_dir} ({wall:.0f} s wall, {len(R)} runs)")


def _table3_rows(state, R, reference_job, main_result, aic_payload, baseline_published, tunings):
    rows = [
        {
            "name": "aic",
            "label": "AIC, no updates",
            "paper": {m: PAPER_TABLE_III[m][0] for m in PAYLOADS},
            "results": {0.0: R[reference_job["key"]], **{m: R[j["key"]] for m, j in aic_payload.items()}},
        },
        {
            "name": "aic_updates",
            "label": "AIC with updates (the paper's method)",
            "paper": {m: PAPER_TABLE_III[m][1] for m in PAYLOADS},
            "results": {0.0: main_result, **{m: R[j["key"]] for m, j in state["updates_payload"].items()}},
        },
        {
            "name": "baseline_published",
            "label": f"baseline AIC, as published (κ_μ = {BASELINE['aic.kappa_mu']:g})",
            "paper": {},
            "results": {m: R[j["key"]] for m, j in baseline_published.items()},
        },
    ]
    for tuning in tunings:
        found = state["tuning"][tuning.name]
        rows.append(
            {
                "name": tuning.name,
                "label": f"{tuning.label}, {tuning.parameter.split(' (')[0]} = {found['scale']:.4g}",
                "paper": {},
                "results": {0.0: R[found["key"]], **{m: R[j["key"]] for m, j in found["payload_jobs"].items()}},
                "tuning": tuning,
                "found": found,
            }
        )
    return rows


# ---------------------------------------------------------------------------- markdown
def _pj(scenario, name):
    """The per-joint field ``name`` (``aic.kappa_mu``) as the report prints it: one number, or the list."""
    values = scenario.per_joint(name)
    return f"{values[0]:g}" if np.all(values == values[0]) else "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _drake_version():
    try:
        import importlib.metadata

        return importlib.metadata.version("drake")
    except Exception:
        return "unknown"


def _segment_seconds(base) -> float:
    from drake_aic.runs.targets import pick_and_place

    starts = [t for t, _ in pick_and_place(base)] + [base.run.duration]
    return min(b - a for a, b in zip(starts, starts[1:]))


def _report(ctx) -> str:
    """docs/results.md from templates/panda.md: the numbers and the facts its sentences depend on."""
    from drake_aic.runs import metrics
    from drake_aic.plants.panda import PANDA_EFFORT_LIMITS, PANDA_TORQUE_RATE_LIMIT
    from drake_aic.runs.targets import pick_and_place

    base, R, state = ctx["base"], ctx["R"], ctx["state"]
    chosen, means = state["chosen"], state["sweep_means"]
    rel = os.path.relpath(os.path.abspath(ctx["out_dir"]), os.path.dirname(os.path.abspath(ctx["markdown_path"])))
    starts = [t for t, _ in pick_and_place(base)] + [base.run.duration]
    mean = lambda x: float(np.mean(x))  # noqa: E731

    # -- the learning-rate sweep
    grid_s, grid_t = state["sigma_grid"], state["tau_grid"]
    stage_1 = [tuple(p) for p in state["sweep_stage_1"]]
    pairs = [
        dict(stage="1" if pair in stage_1 else "2", kappa_sigma=pair[0], kappa_tau=pair[1], mean=means[pair],
             chosen=pair == chosen, maes=[R[jobs[label]["key"]]["mae"] for _, label, _ in ctx["cases"]])
        for pair, jobs in sorted(ctx["sweep"].items(), key=lambda item: (item[0] not in stage_1, item[0]))
    ]
    stage_2 = sorted((p for p in ctx["sweep"] if p[0] == state["best_sigma_stage_1"]), key=lambda p: p[1])
    trend = [means[p] for p in stage_2]
    sweep = dict(
        sigma_grid=grid_s, tau_grid=grid_t, kappa_tau_first=stage_1[0][1], best_sigma=state["best_sigma_stage_1"],
        pairs=pairs, chosen=chosen, chosen_mean=means[chosen],
        edges=[name for name, value, grid in (("κ_σ", chosen[0], grid_s), ("κ_τ", chosen[1], grid_t))
               if value in (grid[0], grid[-1])],
        stage_2=[(p[1], means[p]) for p in stage_2],
        tau_trend_grows=len(trend) > 2 and chosen[1] == grid_t[0] and all(a <= b for a, b in zip(trend, trend[1:])),
    )

    # -- Tables I and II
    cases = []
    for table, label, changes in ctx["cases"]:
        paper = PAPER_TABLE_I[changes["aic.sigma_mu_inv"]] if table == "I" else PAPER_TABLE_II[changes["aic.tau_inv"]]
        r0, r1 = R[ctx["no_update"][label]["key"]], R[ctx["sweep"][chosen][label]["key"]]
        case = dict(table=table, label=label, paper=paper, r0=r0, r1=r1, learned=None,
                    change=100 * (r1["mae"] / r0["mae"] - 1), paper_change=100 * (paper[1] / paper[0] - 1))
        if "tau_inv_end" in r1:
            tau0 = float(changes.get("aic.tau_inv", base.per_joint("aic.tau_inv")[0]))
            tau1 = mean(r1["tau_inv_end"])
            case["learned"] = dict(tau0=tau0, tau1=tau1, o1=mean(r1["sigma_o_inv_end"]),
                                   op1=mean(r1["sigma_o_prime_inv_end"]), o0=mean(r1["start"]["o"]),
                                   op0=mean(r1["start"]["op"]), slower=r1["settling_time"] > r0["settling_time"],
                                   tau_fell=tau1 < 0.95 * tau0)
        cases.append(case)
    t1 = [c for c in cases if c["table"] == "I"]
    monotone = all(a["r0"]["mae"] < b["r0"]["mae"] for a, b in zip(t1, t1[1:]))
    limited = [c for c in cases if c["r0"]["effort_limited_steps"] > 0]
    for c in limited:
        c["diverges"] = c["r0"]["mae"] > 3 * cases[0]["r0"]["mae"]
    tau_inv = float(base.per_joint("aic.tau_inv")[0])
    ideal = _ideal_first_order_mae(base, tau_inv)
    t12 = dict(
        lowered=[c["label"] for c in cases if c["r1"]["mae"] < c["r0"]["mae"]],
        raised=[c for c in cases if c["r1"]["mae"] > c["r0"]["mae"]],
        calmer=sum(c["r1"]["overshoot_rad"] < c["r0"]["overshoot_rad"] for c in cases),
        t1=t1, paper_t1=[c["paper"][0] for c in t1], monotone=monotone,
        faster=[c for c in t1[1:] if c["r0"]["mae"] <= t1[0]["r0"]["mae"]] if not monotone else [],
        limited=limited, fixed=[c for c in limited if c["r1"]["effort_limited_steps"] == 0],
        ratio=_ratio_text(cases[0]["r0"]["mae"], cases[0]["paper"][0]), tau_inv=tau_inv, ideal=ideal,
        segment=_segment_seconds(base), paper_below_ideal=cases[0]["paper"][0] < ideal,
    )

    # -- Fig. 6
    f0, f1 = ctx["fig7_without"], ctx["fig7_with"]
    fig7 = dict(goal=FIG7_GOAL, duration=FIG7_DURATION, sigma_mu_inv=FIG7_SIGMA_MU_INV, without=f0, with_=f1,
                less=f1["overshoot_rad"] < f0["overshoot_rad"], with_settles=math.isfinite(f1["settling_time"]),
                without_settles=math.isfinite(f0["settling_time"]), t_end=f1["t_trace"][-1],
                tau0=mean(f1["start"]["tau"]), tau1=mean(f1["tau_inv_end"]), o0=mean(f1["start"]["o"]),
                o1=mean(f1["sigma_o_inv_end"]), op0=mean(f1["start"]["op"]), op1=mean(f1["sigma_o_prime_inv_end"]))
    fig7["with"] = fig7.pop("with_")
    fig7["tau_still"] = abs(fig7["tau1"] / fig7["tau0"] - 1) < 0.05

    # -- Table III
    target = state["target_mae"]
    rows = {r["name"]: r for r in ctx["controllers"]}
    published = rows["baseline_published"]["results"][0.0]
    gazebo = ctx["baseline_gazebo"]
    tunings = []
    for tuning in ctx["tunings"]:
        found = state["tuning"][tuning.name]
        tunings.append(dict(label=tuning.label, parameter=tuning.parameter, rule=tuning.rule, lo=tuning.lo,
                            hi=tuning.hi, found=found, name=tuning.name, short=tuning.parameter.split(" (")[0]))
    pid = state["tuning"].get("pid")
    pid_ratio = None
    if pid is not None and not pid["achieved"]:
        kp = base.per_joint("aic.kappa_a") * base.per_joint("aic.sigma_o_prime_inv")
        ki = base.per_joint("aic.kappa_a") * base.per_joint("aic.sigma_o_inv")
        pid_ratio = (_joint_damping(base) * kp / (ctx["m_diag"] * ki)).tolist()
    a0, a1 = rows["aic"]["results"], rows["aic_updates"]["results"]
    gains = [PAPER_TABLE_III[m][0] - PAPER_TABLE_III[m][1] for m in PAYLOADS]
    last = PAYLOADS[-1]
    growth0, growth1 = a0[last]["mae"] - a0[0.0]["mae"], a1[last]["mae"] - a1[0.0]["mae"]
    pd_growth = None
    if "pd" in rows:
        pd = rows["pd"]["results"]
        grow = pd[last]["mae"] / pd[0.0]["mae"] if pd[0.0]["mae"] > 0 else math.inf
        pd_growth = grow if grow > 1.5 else None
    table_rows = []
    for row in ctx["controllers"]:
        res = row["results"]
        table_rows.append(dict(
            label=row["label"], paper=[row["paper"][m] for m in PAYLOADS] if row["paper"] else [],
            maes=[res[m]["mae"] if m in res else None for m in (0.0,) + PAYLOADS],
            overshoots=[res[m].get("overshoot_rad") for m in PAYLOADS],
            settling=[res[m]["settling_time"] for m in PAYLOADS if "settling_time" in res[m]],
            effort_limited=res[last].get("effort_limited_steps", "—"),
        ))
    t3 = dict(
        target=target, max_steps=MAX_SEARCH_STEPS, tolerance=MATCH_TOLERANCE, tunings=tunings,
        baseline_kappa_a=BASELINE["aic.kappa_a"], baseline_kappa_mu=BASELINE["aic.kappa_mu"],
        gazebo_kappa_a=BASELINE_KAPPA_A_GAZEBO, published=published, gazebo=gazebo,
        kappa_a_small=abs(gazebo["mae"] - published["mae"]) < 0.05 * published["mae"],
        kappa_a_change=100 * (gazebo["mae"] / published["mae"] - 1), pid_ratio=pid_ratio,
        unmatched=[t for t in tunings if t["name"] != "pid" and not t["found"]["achieved"]],
        rows=table_rows, better=[m for m in PAYLOADS if a1[m]["mae"] < a0[m]["mae"]],
        paper_gain_min=min(gains), paper_gain_max=max(gains),
        aic_pairs=[(m, a0[m]["mae"], a1[m]["mae"]) for m in PAYLOADS],
        growth0=growth0, growth1=growth1, growth0_pct=100 * growth0 / a0[0.0]["mae"],
        growth1_pct=100 * growth1 / a1[0.0]["mae"],
        payload_cheap=max(abs(growth0) / a0[0.0]["mae"], abs(growth1) / a1[0.0]["mae"]) < 0.1,
        ranking=[(r["label"], r["results"][last]["mae"])
                 for r in sorted(rows.values(), key=lambda r: r["results"][last]["mae"])],
        pd_growth=pd_growth,
    )

    # -- the main run
    m = ctx["main"]
    t_end = m["t_trace"][-1]
    grown = [math.sqrt(p * p + chosen[0] * t_end) for p in (mean(m["start"]["o"]), mean(m["start"]["op"]))]
    ends = [mean(m["sigma_o_inv_end"]), mean(m["sigma_o_prime_inv_end"])]
    main_facts = dict(o_end=ends[0], op_end=ends[1], grown=grown, t_end=t_end,
                      follows_sqrt=all(abs(e / g - 1) < 0.05 for e, g in zip(ends, grown)))

    # -- does the shipped plan hold what this run chose (demo and the benchmark use the plan's)?
    tuned = {t["name"]: t["found"]["scale"] for t in tunings}
    plan_outdated = not ctx["quick"] and (
        (PLAN["chosen"]["kappa_sigma"], PLAN["chosen"]["kappa_tau"]) != tuple(chosen) or PLAN["tuned_scales"] != tuned
    )

    return render(
        "panda.md", quick=ctx["quick"], plan_outdated=plan_outdated, tuned=tuned, runs=ctx["runs"], wall=ctx["wall"], cpu=ctx["cpu"], workers=ctx["workers"],
        drake=_drake_version(), python=platform.python_version(), b=base,
        pj={name.split(".")[1]: _pj(base, name) for name in (
            "aic.action_limit", "aic.sigma_o_inv", "aic.sigma_o_prime_inv", "aic.sigma_mu_inv", "aic.sigma_mu_prime_inv",
            "aic.tau_inv", "aic.kappa_mu", "aic.kappa_a", "learning.precision_min", "learning.precision_max",
            "learning.tau_inv_min", "sensor.noise_std")},
        effort_limits=PANDA_EFFORT_LIMITS, rate_limit=PANDA_TORQUE_RATE_LIMIT,
        schedule=" → ".join(goal.capitalize() for _, goal in pick_and_place(base)),
        spans=sorted({round(b - a, 6) for a, b in zip(starts, starts[1:])}),
        action_limit_is_effort=bool(np.array_equal(base.per_joint("aic.action_limit"), PANDA_EFFORT_LIMITS)),
        min_step=metrics.MIN_STEP, band=_band(), damping=float(_joint_damping(base)[0]),
        sweep=sweep, case_labels=[label for _, label, _ in ctx["cases"]], cases=cases, t12=t12, fig7=fig7,
        t3=t3, payloads=PAYLOADS, main=m, main_facts=main_facts,
        fig={name: f"{rel}/{file}" for name, file in ctx["figures"].items()},
    )


def _write_json(path, ctx):
    R, state = ctx["R"], ctx["state"]

    def clean(r):
        return {k: v for k, v in r.items() if k not in ("run", "t_trace", "err_trace")}

    data = {
        "chosen_learning_rates": {"kappa_sigma": state["chosen"][0], "kappa_tau": state["chosen"][1]},
        "selection_rule": "lowest mean MAE over the Table I/II cases; kappa_sigma first, then kappa_tau",
        "sweep_mean_mae": [{"kappa_sigma": k[0], "kappa_tau": k[1], "mean_mae": v} for k, v in state["sweep_means"].items()],
        "sweep_stage_1": state["sweep_stage_1"],
        "target_mae": state["target_mae"],
        "tuning": {k: {kk: vv for kk, vv in v.items() if kk != "payload_jobs"} for k, v in state["tuning"].items()},
        "runs": [clean(r) for r in R.values()],
        "wall_seconds": ctx["wall"],
        "quick": ctx["quick"],
    }
    from drake_aic.config import json_safe

    with open(path, "w") as f:
        json.dump(json_safe(data), f, indent=1)
        f.write("\n")


# ============================================================================ reproduce
def reproduce(out_dir: str, markdown_path: str, *, workers: int | None = None, scheduler: str | None = None,
              quick: bool = False) -> None:
    """Runs Tables I–III and Fig. 6, writes the PNGs and ``panda_results.json`` into
    ``out_dir`` and the report ``markdown_path``. ``quick`` shortens everything (plan
    ``quick``) to check the pipeline; its report says so and is not the result."""
    raw = panda.run_all(workers=workers, scheduler=scheduler, quick=quick)
    write_outputs(raw, out_dir, markdown_path)
    state = raw["state"]
    tuned = {name: found["scale"] for name, found in state["tuning"].items()}
    planned = (PLAN["chosen"]["kappa_sigma"], PLAN["chosen"]["kappa_tau"])
    if not quick and (planned != tuple(state["chosen"]) or PLAN["tuned_scales"] != tuned):
        print(f"note: drake_aic/experiments/plans/panda.yaml is out of date (demo and bench use it): set chosen to "
              f"{dict(zip(PLAN['chosen'], state['chosen']))} and tuned_scales to {tuned}", file=sys.stderr)


# ============================================================================ main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/results", help="folder for the figures and panda_results.json")
    parser.add_argument("--markdown", help="report path (default: results.md beside --out)")
    parser.add_argument("--workers", type=int, default=None, help="embedded cluster's worker processes (default: one per core)")
    parser.add_argument("--scheduler", default=None, help="an existing Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--quick", action="store_true", help="shortened runs to check the pipeline (not the results)")
    args = parser.parse_args(argv)
    markdown = args.markdown or os.path.join(os.path.dirname(os.path.abspath(args.out)), "results.md")
    reproduce(args.out, markdown, workers=args.workers, scheduler=args.scheduler, quick=args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
