"""The Panda report: figures, ``panda_results.json`` and docs/results.md from the runs of
:func:`drake_aic.experiments.panda.run_all`."""

from __future__ import annotations

import json
import math
import os
import platform

import numpy as np

from drake_aic.experiments.figures import plot_error_traces, plot_pick_and_place, plot_step_response
from drake_aic.experiments.panda import (
    BASELINE,
    BASELINE_KAPPA_A_GAZEBO,
    FIG7_DURATION,
    FIG7_GOAL,
    FIG7_SIGMA_MU_INV,
    MATCH_TOLERANCE,
    MAX_SEARCH_STEPS,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    PAPER_TABLE_III,
    PAYLOADS,
    RESULTS_JSON,
    _joint_damping,
)


# ============================================================================ report helpers
def _fmt(x, digits=3):
    if x is None:
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.{digits}f}"


def _fmt_time(x):
    return f"never within {_band()}" if math.isinf(x) else f"{x:.2f} s"


def _band() -> str:
    from drake_aic.metrics import SETTLING_BAND

    return f"{SETTLING_BAND:.0%}"


def _ideal_first_order_mae(scenario, tau_inv: float) -> float:
    """MAE of joints that follow the prior's path μ' = τ⁻¹(μ_d − μ) exactly from the
    initial pose through the schedule: the MAE the prior itself asks for."""
    from drake_aic.targets import target_schedule

    times, values = target_schedule(scenario)
    ends = np.append(times[1:], scenario.duration)
    q = scenario.per_joint("initial_position")
    total = 0.0
    for start, end, goal in zip(times, ends, values.T):
        span = end - start
        step = np.abs(goal - q)
        total += float(np.sum(step)) * (1.0 - math.exp(-tau_inv * span)) / tau_inv
        q = goal - (goal - q) * math.exp(-tau_inv * span)
    return total / (scenario.num_joints * scenario.duration)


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
    figures["fig7"] = "fig7_step_sigma_mu_0.3.png"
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
            "label": f"baseline AIC, as published (κ_μ = {BASELINE['kappa_mu']:g})",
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
def _case_rows(ctx):
    R, sweep, chosen = ctx["R"], ctx["sweep"], ctx["state"]["chosen"]
    rows = []
    for table, label, changes in ctx["cases"]:
        paper = PAPER_TABLE_I[changes["sigma_mu_inv"]] if table == "I" else PAPER_TABLE_II[changes["tau_inv"]]
        rows.append((table, label, paper, R[ctx["no_update"][label]["key"]], R[sweep[chosen][label]["key"]], changes))
    return rows


def _result_cells(r):
    if "error" in r:
        return f"failed: {r['error'][:60]} | | | | |"
    return (
        f"{_fmt(r['mae'], 4)} | {_fmt(r.get('mae_belief'), 4)} | {_fmt(r['overshoot'], 2)} | {_fmt(r['overshoot_rad'], 3)} "
        f"| {_fmt_time(r['settling_time'])} | {r['effort_limited_steps']} |"
    )


_CASE_HEADER = (
    "| table | case | controller | paper MAE | our MAE (q) | our MAE (μ) | overshoot (fraction of step) "
    "| overshoot (rad) | settling time | effort-limited steps |\n|---|---|---|---|---|---|---|---|---|---|"
)


def _report(ctx) -> str:
    base, R, state = ctx["base"], ctx["R"], ctx["state"]
    chosen = state["chosen"]
    means = state["sweep_means"]
    rel = os.path.relpath(os.path.abspath(ctx["out_dir"]), os.path.dirname(os.path.abspath(ctx["markdown_path"])))
    fig = lambda name: f"{rel}/{ctx['figures'][name]}"  # noqa: E731
    L = []
    add = L.append
    add("# Panda experiments: Tables I–III and Fig. 7 of Baioumy et al. (ICRA 2021), simulated in Drake\n")
    add(
        "Written entirely by `drake-aic reproduce panda --out docs/results` "
        "(`python -m drake_aic.experiments.panda --out docs/results`); every number below comes from "
        "the runs of that command, except the paper's own values, which are quoted from its Tables I–III "
        "(REFERENCE.md §4). Do not edit by hand.\n"
    )
    if ctx["quick"]:
        add("> **QUICK MODE** (`--quick`): shortened runs to check the pipeline. These are not the results.\n")
    add(
        f"{ctx['runs']} simulations, {ctx['wall'] / 60:.1f} min wall on {ctx['workers']} worker process(es) "
        f"({ctx['cpu'] / 60:.1f} min of simulation in total), drake {_drake_version()}, Python {platform.python_version()}.\n"
    )

    # -- setup
    from drake_aic import metrics
    from drake_aic.plants.panda import PANDA_EFFORT_LIMITS, PANDA_TORQUE_RATE_LIMIT
    from drake_aic.targets import PICK_AND_PLACE

    schedule = " → ".join(goal.capitalize() for _, goal in PICK_AND_PLACE)
    starts = [t for t, _ in PICK_AND_PLACE] + [base.duration]
    spans = sorted({round(b - a, 6) for a, b in zip(starts, starts[1:])})
    add("## Setup\n")
    add(
        f"- Plant: the 7-DoF Panda of `drake_aic/plants/panda.py` (inertias from the example-robot-data URDF), "
        f"stepped at h = {base.time_step * 1e3:g} ms, the same step as the controllers ({1 / base.time_step:g} Hz). "
        "Torque commands go on top of a gravity compensation computed from a payload-free copy of the model (as "
        f"the Franka interface does), through Franka's effort ({', '.join(f'{x:g}' for x in PANDA_EFFORT_LIMITS)} N·m) "
        f"and rate ({PANDA_TORQUE_RATE_LIMIT:g} N·m/s) limits.\n"
        f"- Task: the baseline's pick-and-place ({schedule}, {' or '.join(f'{x:g}' for x in spans)} s each, "
        f"{base.duration:g} s) from home; the AIC action is additionally clipped at "
        + (
            "the same effort limits.\n"
            if np.array_equal(base.per_joint("action_limit"), PANDA_EFFORT_LIMITS)
            else f"{_pj(base, 'action_limit')} N·m.\n"
        )
        + f"- The paper's tuned AIC (`drake_aic/scenarios/panda.yaml`): Σ_o⁻¹ = {_pj(base, 'sigma_o_inv')} I, "
        f"Σ_o'⁻¹ = {_pj(base, 'sigma_o_prime_inv')} I, Σ_μ⁻¹ = {_pj(base, 'sigma_mu_inv')} I, "
        f"Σ_μ'⁻¹ = {_pj(base, 'sigma_mu_prime_inv')} I, τ⁻¹ = {_pj(base, 'tau_inv')} I, κ_μ = {_pj(base, 'kappa_mu')}, "
        f"κ_a = {_pj(base, 'kappa_a')} 1/s, precisions kept in [{_pj(base, 'precision_min')}, {_pj(base, 'precision_max')}], "
        f"τ⁻¹ ≥ {_pj(base, 'tau_inv_min')}.\n"
        f"- Sensor: o = q + w, o' = q̇ + w', w ~ N(0, σ²) with σ = {_pj(base, 'noise_std')} rad (rad/s), a level "
        f"we chose (the paper gives none), seed {base.seed}.\n"
        "- **MAE** is measured on the true joint positions q: the mean over time steps and joints of |μ_d − q| "
        "(REFERENCE.md §4; no published code computes it). The column *MAE (μ)* is the paper's printed formula "
        "taken literally, on the belief μ. Overshoot is the largest excursion past the goal after a target "
        "switch, worst over joints and segments, as a fraction of the step (steps under "
        f"{metrics.MIN_STEP * 1e3:g} mrad ignored) and in rad; a joint that barely moves (a step of a few mrad) makes "
        "the fraction large, so read the rad column too. Settling time: time after a switch until every joint "
        f"stays within {metrics.SETTLING_BAND:.0%} of its step, worst over segments.\n"
    )
    add("**What the simulation lacks vs the real robot.** No joint friction, no joint or link compliance, no "
        "motor or sensor dynamics and no communication delay; only the URDF's tiny viscous damping "
        f"({_fmt(float(_joint_damping(base)[0]), 3)} N·m·s/rad). Gravity is compensated *exactly* with the nominal "
        "model (the robot's own compensation is only approximately right), so without a payload a zero torque "
        "holds the arm still. The sensor noise level is our choice. No contact: the payload is a point mass "
        "welded at the TCP from t = 0, not something picked up.\n")

    # -- sweep
    add("## Learning rates: the sweep\n")
    grid_s, grid_t = state["sigma_grid"], state["tau_grid"]
    stage_1 = [tuple(p) for p in state["sweep_stage_1"]]
    add(
        "The paper publishes no learning rates. We ran the AIC with updates (`learn: [tau, sensory_precision]`) "
        "on all five Table I/II cases and chose the rates with the **lowest mean MAE over the five cases**, one "
        f"coordinate at a time: first κ_σ ∈ {{{', '.join(f'{k:g}' for k in grid_s)}}} at κ_τ = {stage_1[0][1]:g}, "
        f"then κ_τ ∈ {{{', '.join(f'{k:g}' for k in grid_t)}}} at the best κ_σ "
        f"({state['best_sigma_stage_1']:g}); all rates in 1/s. MAE (rad) of every pair run:\n"
    )
    add("| stage | κ_σ | κ_τ | mean | " + " | ".join(label for _, label, _ in ctx["cases"]) + " |")
    add("|---|---|---|---|" + "---|" * len(ctx["cases"]))
    for pair, jobs in sorted(ctx["sweep"].items(), key=lambda item: (item[0] not in stage_1, item[0])):
        stage = "1" if pair in stage_1 else "2"
        mean = _fmt(means[pair], 4)
        mean = f"**{mean}**" if pair == chosen else mean
        cells = [_fmt(R[jobs[label]["key"]]["mae"], 4) for _, label, _ in ctx["cases"]]
        add(f"| {stage} | {pair[0]:g} | {pair[1]:g} | {mean} | " + " | ".join(cells) + " |")
    add("")
    edges = []
    if chosen[0] in (grid_s[0], grid_s[-1]):
        edges.append("κ_σ")
    if chosen[1] in (grid_t[0], grid_t[-1]):
        edges.append("κ_τ")
    chosen_text = (
        f"**Chosen: κ_σ = {chosen[0]:g} 1/s, κ_τ = {chosen[1]:g} 1/s** (mean MAE {means[chosen]:.4f} rad). "
        + (
            f"The chosen {' and '.join(edges)} {'lie' if len(edges) > 1 else 'lies'} on the edge of "
            f"{'their grids' if len(edges) > 1 else 'its grid'}, so a wider grid might do better."
            if edges
            else "Both lie inside their grids."
        )
        + " These rates are used for every \"with updates\" run below."
    )
    stage_2 = sorted((p for p in ctx["sweep"] if p[0] == state["best_sigma_stage_1"]), key=lambda p: p[1])
    trend = [means[p] for p in stage_2]
    if len(trend) > 2 and chosen[1] == grid_t[0] and all(a <= b for a, b in zip(trend, trend[1:])):
        chosen_text += (
            f" The smallest κ_τ won and the mean MAE grows with κ_τ ({', '.join(f'{p[1]:g}: {means[p]:.4f}' for p in stage_2)}): "
            "in this simulation learning τ⁻¹ does not lower the MAE, so what the updates achieve below comes from "
            "learning the sensory precisions Σ_o⁻¹, Σ_o'⁻¹ (at the chosen κ_τ, τ⁻¹ hardly moves)."
        )
    add(chosen_text + "\n")

    # -- Tables I and II
    rows = _case_rows(ctx)
    add("## Tables I and II: robustness to the initial Σ_μ⁻¹ and τ⁻¹\n")
    add(_CASE_HEADER)
    for table, label, paper, r0, r1, _ in rows:
        add(f"| {table} | {label} | no updates | {paper[0]:.3f} | " + _result_cells(r0))
        add(f"| {table} | {label} | with updates | {paper[1]:.3f} | " + _result_cells(r1))
    add("")
    add(f"![Tracking error per case]({fig('tables_12')})\n")
    add(_prose_tables_12(ctx, rows))

    # -- Fig. 7
    add("## Fig. 7: step response at Σ_μ⁻¹ = 0.3 I\n")
    f0, f1 = ctx["fig7_without"], ctx["fig7_with"]
    add(
        f"Step from home to the {FIG7_GOAL} goal (the goal that moves every joint), "
        f"{FIG7_DURATION:g} s, Σ_μ⁻¹ = {FIG7_SIGMA_MU_INV:g} I, without and with updates.\n"
    )
    add("| controller | MAE (q) | overshoot (fraction) | overshoot (rad) | settling time | final error (rad) |\n|---|---|---|---|---|---|")
    for label, r in (("no updates", f0), ("with updates", f1)):
        add(
            f"| {label} | {_fmt(r['mae'], 4)} | {_fmt(r['overshoot'], 3)} | {_fmt(r['overshoot_rad'], 4)} "
            f"| {_fmt_time(r['settling_time'])} | {_fmt(r['final_error'], 4)} |"
        )
    add("")
    less = f1["overshoot_rad"] < f0["overshoot_rad"]
    add(
        (
            "As in the paper's Fig. 7, updating the hyperparameters removes most of the oscillation: the overshoot "
            f"falls from {f0['overshoot_rad']:.4f} rad to {f1['overshoot_rad']:.4f} rad"
            if less
            else "Unlike the paper's Fig. 7, updating the hyperparameters does not reduce the overshoot here "
            f"({f0['overshoot_rad']:.4f} rad without, {f1['overshoot_rad']:.4f} rad with updates)"
        )
        + f", and the run {'settles' if math.isfinite(f1['settling_time']) else 'does not settle'} with updates "
        f"({'it does' if math.isfinite(f0['settling_time']) else 'it never does'} without). Over the "
        f"{f1['t_trace'][-1]:g} s the learner moved τ⁻¹ from {np.mean(_start(f1, 'tau')):.2f} to "
        f"{np.mean(f1['tau_inv_end']):.3f}, Σ_o⁻¹ from {np.mean(_start(f1, 'o')):.2f} to {np.mean(f1['sigma_o_inv_end']):.2f} "
        f"and Σ_o'⁻¹ from {np.mean(_start(f1, 'op')):.2f} to {np.mean(f1['sigma_o_prime_inv_end']):.2f} (means over "
        "joints): "
        + (
            "at these rates it is the sensory precisions that change, τ⁻¹ barely moves.\n"
            if abs(np.mean(f1["tau_inv_end"]) / np.mean(_start(f1, "tau")) - 1) < 0.05
            else "both the sensory precisions and τ⁻¹ change.\n"
        )
    )
    add(f"![Fig. 7]({fig('fig7')})\n")

    # -- Table III
    add("## Table III: payloads, all controllers tuned alike with no payload\n")
    add(_prose_tuning(ctx))
    add(
        "| controller | paper MAE 1 / 2 / 3 kg | our MAE 0 kg | our MAE 1 kg | our MAE 2 kg | our MAE 3 kg "
        "| overshoot (rad) 1 / 2 / 3 kg | settling time 1 / 2 / 3 kg | effort-limited steps 3 kg |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    for row in ctx["controllers"]:
        res = row["results"]
        paper = " / ".join(f"{row['paper'][m]:.3f}" for m in PAYLOADS) if row["paper"] else "—"
        cells = [_fmt(res[m]["mae"], 4) if m in res else "—" for m in (0.0,) + PAYLOADS]
        over = " / ".join(_fmt(res[m].get("overshoot_rad"), 3) for m in PAYLOADS)
        settle = " / ".join("∞" if math.isinf(res[m]["settling_time"]) else f"{res[m]['settling_time']:.2f}" for m in PAYLOADS if "settling_time" in res[m])
        add(
            f"| {row['label']} | {paper} | " + " | ".join(cells) + f" | {over} | {settle} | {res[PAYLOADS[-1]].get('effort_limited_steps', '—')} |"
        )
    add("")
    add(
        f"(Settling times in s; ∞: some joint never stays within {_band()} of its step before the next switch.)\n"
    )
    add(_prose_table3(ctx))
    add(f"![Payload tracking error]({fig('table3')})\n")

    # -- main run
    add("## The main run: pick-and-place with updates\n")
    m = ctx["main"]
    add(
        f"The paper's tuned AIC learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹ at the chosen rates, no payload: MAE {m['mae']:.4f} rad "
        f"(per joint: {', '.join(f'{x:.3f}' for x in m['mae_joint'])}), overshoot {m['overshoot']:.3f} "
        f"({m['overshoot_rad']:.4f} rad), settling {_fmt_time(m['settling_time'])}; at the end τ⁻¹ = "
        f"{', '.join(f'{x:.2f}' for x in m['tau_inv_end'])}, Σ_o⁻¹ = {np.mean(m['sigma_o_inv_end']):.2f}, "
        f"Σ_o'⁻¹ = {np.mean(m['sigma_o_prime_inv_end']):.2f} (mean over joints). Largest controller torque per joint "
        f"(N·m): {', '.join(f'{x:.2f}' for x in m['max_abs_actuation'])}."
    )
    kappa_sigma, t_end = state["chosen"][0], m["t_trace"][-1]
    p_o0, p_op0 = np.mean(m["start"]["o"]), np.mean(m["start"]["op"])
    grown = [math.sqrt(p * p + kappa_sigma * t_end) for p in (p_o0, p_op0)]
    ends = [np.mean(m["sigma_o_inv_end"]), np.mean(m["sigma_o_prime_inv_end"])]
    if all(abs(e / g - 1) < 0.05 for e, g in zip(ends, grown)):
        L[-1] += (
            f" The sensory precisions follow √(P₀² + κ_σ t) ({grown[0]:.2f} and {grown[1]:.2f} at t = {t_end:g} s), what "
            "Ṗ = −κ_σ ½(ε² − 1/P) integrates to when ε² ≪ 1/P. With errors at the noise level the precisions "
            "do not settle at 1/ε² within a run; they keep growing (toward precision_max), so here learning them acts "
            "as a slow, steady rise of the AIC's gains κ_a Σ_o⁻¹, κ_a Σ_o'⁻¹ and of the weight of the observations "
            "against the prior."
        )
    add("")
    add(f"![Pick-and-place with updates]({fig('pick_and_place')})\n")
    return "\n".join(L) + "\n"


def _start(result, which):
    """Initial τ⁻¹ ('tau'), Σ_o⁻¹ ('o') or Σ_o'⁻¹ ('op') of a run, from its scenario."""
    return result["start"][which]


def _pj(scenario, name):
    values = scenario.per_joint(name)
    return f"{values[0]:g}" if np.all(values == values[0]) else "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _drake_version():
    try:
        import importlib.metadata

        return importlib.metadata.version("drake")
    except Exception:
        return "unknown"


def _prose_tables_12(ctx, rows) -> str:
    base = ctx["base"]
    out = []
    n = len(rows)
    lowered = [r for r in rows if r[4]["mae"] < r[3]["mae"]]
    out.append(
        f"**Do updates help?** Updates lowered the MAE in {len(lowered)} of {n} cases"
        + (f" ({', '.join(r[1] for r in lowered)})" if lowered else "")
        + f"; the paper reports a lower or equal MAE with updates in all {n}."
    )
    raised = [r for r in rows if r[4]["mae"] > r[3]["mae"]]
    if raised:
        out.append(
            " They raised it in "
            + ", ".join(f"{r[1]} ({r[3]['mae']:.4f} → {r[4]['mae']:.4f} rad)" for r in raised)
            + "."
        )
        for r in raised:
            if "tau_inv_end" not in r[4]:
                continue
            tau0, tau1 = _initial_tau_inv(base, r), float(np.mean(r[4]["tau_inv_end"]))
            p0, p1 = r[4]["start"], (np.mean(r[4]["sigma_o_inv_end"]), np.mean(r[4]["sigma_o_prime_inv_end"]))
            out.append(
                f" In {r[1]} the learned τ⁻¹ ended at {tau1:.3f} (mean over joints; it started at {tau0:g}), "
                f"Σ_o⁻¹ at {p1[0]:.2f} and Σ_o'⁻¹ at {p1[1]:.2f} (from {np.mean(p0['o']):g} and {np.mean(p0['op']):g}), "
                f"and the approach got {'slower' if r[4]['settling_time'] > r[3]['settling_time'] else 'no slower'} "
                f"(settling {_fmt_time(r[3]['settling_time'])} → {_fmt_time(r[4]['settling_time'])})"
                + (
                    ": a smaller τ⁻¹ asks for a slower approach to each goal."
                    if tau1 < 0.95 * tau0
                    else "; τ⁻¹ barely moved, so the change comes from the growing sensory precisions."
                )
            )
    out.append(
        " MAE change with updates, ours vs the paper's: "
        + ", ".join(
            f"{r[1]} {100 * (r[4]['mae'] / r[3]['mae'] - 1):+.0f} % vs {100 * (r[2][1] / r[2][0] - 1):+.0f} %"
            for r in rows
        )
        + "."
    )
    calmer = [r for r in rows if r[4]["overshoot_rad"] < r[3]["overshoot_rad"]]
    out.append(
        f" Updates reduced the overshoot in {len(calmer)} of {n} cases ("
        + ", ".join(f"{r[1]}: {r[3]['overshoot_rad']:.3f} → {r[4]['overshoot_rad']:.3f} rad" for r in rows)
        + ").\n\n"
    )
    t1 = [r for r in rows if r[0] == "I"]
    maes = [r[3]["mae"] for r in t1]
    monotone = all(a < b for a, b in zip(maes, maes[1:]))
    paper_t1 = ", ".join(f"{r[2][0]:.3f}" for r in t1)
    out.append(
        f"**Trend without updates.** The paper's MAE rises with Σ_μ⁻¹ ({paper_t1}). Ours: "
        + ", ".join(f"{r[1]}: {r[3]['mae']:.4f}" for r in t1)
        + (": it rises too" if monotone else ": it does not rise monotonically")
    )
    if not monotone:
        faster = [r for r in t1[1:] if r[3]["mae"] <= t1[0][3]["mae"]]
        for r in faster:
            out.append(
                f"; at {r[1]} the arm oscillates more (overshoot {r[3]['overshoot_rad']:.3f} rad vs "
                f"{t1[0][3]['overshoot_rad']:.3f}, settling {_fmt_time(r[3]['settling_time'])} vs "
                f"{_fmt_time(t1[0][3]['settling_time'])}) yet its MAE is lower: a larger Σ_μ⁻¹ weighs the prior, which "
                "pulls the belief toward the goal, more heavily against the observations, the arm gets there sooner, "
                "and the MAE rewards that speed more than it penalises the oscillation"
            )
    limited = [r for r in rows if r[3]["effort_limited_steps"] > 0]
    if limited:
        reference_mae = rows[0][3]["mae"]
        out.append(
            ". Without updates "
            + ", ".join(
                f"{r[1]} {'diverges into' if r[3]['mae'] > 3 * reference_mae else 'oscillates hard enough to hit'} "
                f"the torque limits ({r[3]['effort_limited_steps']} effort-limited steps, overshoot "
                f"{r[3]['overshoot_rad']:.2f} rad, MAE {r[3]['mae']:.3f} rad vs the paper's {r[2][0]:.3f})"
                for r in limited
            )
            + "; the paper's robot degraded less there"
        )
        fixed = [r for r in limited if r[4]["effort_limited_steps"] == 0]
        if fixed:
            out.append(
                (
                    ". With updates none of them touches the limits ("
                    if len(fixed) == len(limited)
                    else f". With updates {', '.join(r[1] for r in fixed)} no longer touch the limits ("
                )
                + ", ".join(f"{r[1]}: MAE {r[4]['mae']:.4f} rad" for r in fixed)
                + ")"
            )
    out.append(".\n\n")
    ref = rows[0]
    tau_inv = float(base.per_joint("tau_inv")[0])
    ideal = _ideal_first_order_mae(base, tau_inv)
    out.append(
        f"**MAE level.** At the paper's tuning (Σ_μ⁻¹ = 0.1 I) our MAE is {ref[3]['mae']:.4f} rad, "
        f"{_ratio_text(ref[3]['mae'], ref[2][0])} the paper's {ref[2][0]:.3f}. The level is set by τ⁻¹: the prior asks for "
        f"μ' = τ⁻¹(μ_d − μ), a first-order approach with a {1 / tau_inv:g} s time constant. "
        f"Joints that followed that path *exactly* on this schedule would score {ideal:.4f} rad (computed from the "
        f"schedule and the step sizes); the simulated arm lags the belief a little (settling "
        f"{_fmt_time(ref[3]['settling_time'])} of each {_segment_seconds(base):g} s segment). The paper's {ref[2][0]:.3f} is "
        + (
            "below that first-order figure, so its robot either approached the goals faster than its prior asks for, "
            "or its MAE was computed differently (the printed formula uses the belief μ and does not say how joints "
            f"are combined; on μ ours is {_fmt(ref[3].get('mae_belief'), 4)} rad). We cannot tell which from the paper; "
            "the ratios between cases are the comparable part.\n"
            if ref[2][0] < ideal
            else "above that first-order figure.\n"
        )
    )
    return "".join(out)


def _segment_seconds(base) -> float:
    from drake_aic.targets import PICK_AND_PLACE

    starts = [t for t, _ in PICK_AND_PLACE] + [base.duration]
    return min(b - a for a, b in zip(starts, starts[1:]))


def _initial_tau_inv(base, row) -> float:
    return float(row[5].get("tau_inv", base.per_joint("tau_inv")[0]))


def _prose_tuning(ctx) -> str:
    state = ctx["state"]
    target = state["target_mae"]
    out = [
        f"**How the controllers were tuned alike.** The reference is the AIC without updates at the paper's tuning, "
        f"no payload: MAE {target:.4f} rad. For each other controller one free scale was searched in code (the two "
        f"ends of the range, then Illinois regula falsi on log MAE over log scale, at most {MAX_SEARCH_STEPS} more "
        f"runs) until its no-payload pick-and-place MAE was within {MATCH_TOLERANCE:.0%} of that. "
        "The AIC with updates is not re-tuned: it starts from the same hyperparameters as the AIC without "
        f"updates (that is the method) and its no-payload MAE is {ctx['main']['mae']:.4f} rad.\n\n",
        "| controller | free scale | rule | range searched | evaluations (scale → MAE) | chosen | MAE 0 kg | matched? |\n"
        "|---|---|---|---|---|---|---|---|\n",
    ]
    for tuning in ctx["tunings"]:
        found = state["tuning"][tuning.name]
        evals = ", ".join(f"{x:.4g} → {_fmt(mae, 4)}" for x, mae, _ in found["evaluations"])
        verdict = "yes" if found["achieved"] else ("no (not in range)" if not found["bracketed"] else "no (search stopped)")
        out.append(
            f"| {tuning.label} | {tuning.parameter} | {tuning.rule} | [{tuning.lo:g}, {tuning.hi:g}] | {evals} "
            f"| {found['scale']:.4g} | {_fmt(found['mae'], 4)} | {verdict} |\n"
        )
    out.append("\n")
    # baseline note: κ_a
    g = ctx["baseline_gazebo"]
    pub = next(r for r in ctx["controllers"] if r["name"] == "baseline_published")["results"][0.0]
    small = abs(g["mae"] - pub["mae"]) < 0.05 * pub["mae"]
    out.append(
        f"Why κ_μ for the baseline: raising its κ_a from {BASELINE['kappa_a']:g} to the Gazebo value {BASELINE_KAPPA_A_GAZEBO:g} changes its "
        f"no-payload MAE from {pub['mae']:.4f} to {g['mae']:.4f} rad"
        + (
            ", so κ_a hardly sets its speed; κ_μ, the rate at which the belief moves, does. "
            if small
            else f" ({100 * (g['mae'] / pub['mae'] - 1):+.0f} %). "
        )
        + f"As published (κ_μ = {BASELINE['kappa_mu']:g}) the baseline is "
        f"{'faster' if pub['mae'] < target else 'slower'} than the "
        f"reference ({pub['mae']:.4f} rad); its rows as published are in the table too.\n\n"
    )
    pid = state["tuning"].get("pid")
    if pid is not None and not pid["achieved"]:
        base = ctx["base"]
        b = _joint_damping(base)
        kp = base.per_joint("kappa_a") * base.per_joint("sigma_o_prime_inv")
        ki = base.per_joint("kappa_a") * base.per_joint("sigma_o_inv")
        ratio = b * kp / (ctx["m_diag"] * ki)
        out.append(
            "**The kd = 0 PID cannot be tuned alike.** With kd = 0 each joint's loop is M_jj s³ + b s² + kp s + ki = 0 "
            "(b the joint's viscous damping), which is stable only if b·kp > M_jj·ki, a condition no common gain "
            f"factor c changes. Here b·kp / (M_jj·ki) = {', '.join(f'{x:.2g}' for x in ratio)} (joints 1–7), far below 1 "
            "for every joint: the PID diverges at every c (MAE above in the table). On the real robot the friction "
            "and joint elasticity add damping; in this simulation nothing does. It is run at c = 1 (the AIC's "
            "equivalent gains, as specified), and the full PID (our addition) is the stable Drake PID for comparison.\n\n"
        )
    for tuning in ctx["tunings"]:
        found = state["tuning"][tuning.name]
        if tuning.name != "pid" and not found["achieved"]:
            out.append(
                f"{tuning.label}: the target MAE {target:.4f} rad was not reached in [{tuning.lo:g}, {tuning.hi:g}]; "
                f"run at {tuning.parameter.split(' (')[0]} = {found['scale']:.4g} (MAE {found['mae']:.4f} rad).\n\n"
            )
    return "".join(out)


def _prose_table3(ctx) -> str:
    rows = {r["name"]: r for r in ctx["controllers"]}
    a0, a1 = rows["aic"]["results"], rows["aic_updates"]["results"]
    gains = [PAPER_TABLE_III[m][0] - PAPER_TABLE_III[m][1] for m in PAYLOADS]
    out = []
    better = [m for m in PAYLOADS if a1[m]["mae"] < a0[m]["mae"]]
    out.append(
        f"**AIC with vs without updates.** The paper's method had the lower MAE at {len(better)} of {len(PAYLOADS)} "
        f"payloads{' (' + ', '.join(f'{m:g} kg' for m in better) + ')' if better else ''}; the paper reports it lower at "
        f"all {len(PAYLOADS)} (by {min(gains):.3f}–{max(gains):.3f} rad). Ours, without → with updates: "
        + "; ".join(f"{m:g} kg: {a0[m]['mae']:.4f} → {a1[m]['mae']:.4f}" for m in PAYLOADS)
        + ". (The paper's \"AIC no updates\" row may be the baseline of Pezzato et al. rather than its own AIC "
        "with learning switched off; we put its numbers beside ours.) "
    )
    growth0 = a0[PAYLOADS[-1]]["mae"] - a0[0.0]["mae"]
    growth1 = a1[PAYLOADS[-1]]["mae"] - a1[0.0]["mae"]
    out.append(
        f"From 0 to {PAYLOADS[-1]:g} kg the MAE changes by {growth0:+.4f} rad without and {growth1:+.4f} rad with "
        f"updates ({100 * growth0 / a0[0.0]['mae']:+.0f} % and {100 * growth1 / a1[0.0]['mae']:+.0f} %)"
        + (
            ": the payload costs the AICs little, since their action integrates the precision-weighted sensory "
            "errors and so removes the sag. "
            if max(abs(growth0) / a0[0.0]["mae"], abs(growth1) / a1[0.0]["mae"]) < 0.1
            else ". "
        )
        + "The paper's MAE levels are lower for the reason given under Tables I and II.\n\n"
    )
    ranking = sorted(rows.values(), key=lambda r: r["results"][PAYLOADS[-1]]["mae"])
    out.append(
        f"**Ranking at {PAYLOADS[-1]:g} kg** (MAE, rad): "
        + "; ".join(f"{r['label']} {r['results'][PAYLOADS[-1]]['mae']:.4f}" for r in ranking)
        + ". "
    )
    if "pd" in rows:
        pd = rows["pd"]["results"]
        grow = pd[PAYLOADS[-1]]["mae"] / pd[0.0]["mae"] if pd[0.0]["mae"] > 0 else math.inf
        if grow > 1.5:
            out.append(
                f"The PD, tuned to the same no-payload MAE, has no integral action and low gains (the match needs a "
                f"slow loop), so the payload makes it sag: its MAE grows {grow:.1f}× from 0 to {PAYLOADS[-1]:g} kg. "
            )
    out.append("\n")
    return "".join(out)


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


