"""The facts of ``reproduce protocol`` computed from its table, and its report.

:func:`facts` turns the study's table (one row a run and label, :mod:`protocol`) into
the numbers the report states; :func:`write_report` writes ``protocol.json`` and the
report from ``templates/protocol.md``. Nothing here runs a simulation: ``--report-only``
re-renders from the saved table and ``run.json``.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from drake_aic.config import from_json_safe
from drake_aic.experiments import fidelity
from drake_aic.experiments.protocol import (
    CHOSEN, FACTS_JSON, PLAN, RESULTS, RUN_JSON, interval, reading_scores,
)

UPDATES = ("none", "learned")


def _nanmax(values) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(max(finite)) if finite else math.nan


def _name(reading) -> str:
    L, start = reading
    return f"{L:g} s a goal from {start}"


def _sel(table, **labels):
    t = table
    for k, v in labels.items():
        t = t[t[k].isin(v)] if isinstance(v, (list, tuple)) else t[t[k] == v]
    return t


def _mean_end(cell) -> float:
    values = json.loads(cell) if isinstance(cell, str) else cell
    return float(np.mean(values)) if values is not None and not (isinstance(values, float) and math.isnan(values)) \
        else math.nan


def _value(t, metric):
    """The metric of the single complete run in ``t`` (NaN when none or not complete)."""
    t = t[t.status == "complete"]
    return float(t[metric].iloc[0]) if len(t) else math.nan


def _end(t, column):
    """The mean over the joints of the per-joint end values in ``column`` of the single
    complete run in ``t`` (NaN when none or not complete)."""
    t = t[t.status == "complete"]
    return _mean_end(t[column].iloc[0]) if len(t) else math.nan


def _cases_run(table):
    """The cases of Tables I–III that the table has runs of, in the paper's order."""
    present = set(table.case)
    return [c for c in fidelity.cases() if c.label in present]


def case_tables(table, reading) -> list[dict]:
    """Tables I–III on one reading (ideal robot, default noise): per case and metric, the
    mean and 95 % interval over the seeds without and with updates, and the paper's."""
    L, start = reading
    rows = []
    for c in _cases_run(table):
        row = {"table": c.table, "case": c.label, "paper": list(c.paper)}
        for metric in ("mae_mu", "mae_q"):
            for u in UPDATES:
                t = _sel(table, part=("seeds", "robots"), robot="ideal", segment_length=L, start=start,
                         case=c.label, updates=u, noise=_noise0(table))
                t = t.drop_duplicates(subset=["run_id"])
                values = [float(v) if s == "complete" else math.nan for v, s in zip(t[metric], t.status)]
                row[f"{metric}_{u}"] = {**interval(values), "failed": int((t.status != "complete").sum())}
        rows.append(row)
    return rows


def _noise0(table) -> float:
    return float(table[table.part == "time_base"].noise.iloc[0]) if (table.part == "time_base").any() \
        else float(table.noise.mode().iloc[0])


def controls(table, reading) -> list[dict]:
    """Per Table I/II case on one reading: without updates, learned, (a) fixed at the
    learned final values, (b) the time ramp; the learned run's error shares and final precisions."""
    L, start = reading
    n0 = _noise0(table)
    rows = []
    for c in _cases_run(table):
        if c.table not in ("I", "II"):
            continue
        at = dict(robot="ideal", segment_length=L, start=start, case=c.label, seed=0, noise=n0)
        if _sel(table, updates="ramp", part="noise", **at).empty:
            continue
        learned = _sel(table, updates="learned", part=("time_base", "robots"), **at)
        ramp = _sel(table, updates="ramp", part="noise", **at)
        row = {"case": c.label, "table": c.table}
        for metric in ("mae_mu", "mae_q"):
            row[metric] = {u: _value(_sel(table, updates=u, part=part, **at), metric)
                           for u, part in (("none", ("time_base", "robots")), ("learned", ("time_base", "robots")),
                                           ("fixed", "fixed"), ("ramp", "noise"))}
        row["sigma_o_inv_end"] = _end(learned, "sigma_o_inv_end")
        row["sigma_o_prime_inv_end"] = _end(learned, "sigma_o_prime_inv_end")
        row["ramp_sigma_o_inv_end"] = _end(ramp, "sigma_o_inv_end")
        row["error_share_o"] = _value(learned, "error_share_o")
        row["error_share_o_prime"] = _value(learned, "error_share_o_prime")
        m = row[PLAN["match"]["metric"]]
        row["fixed_vs_learned"] = m["fixed"] / m["learned"] - 1
        row["ramp_vs_learned"] = m["ramp"] / m["learned"] - 1
        tol = PLAN["clock_tolerance"]
        fixed, ramp_gap = (abs(g) for g in (row["fixed_vs_learned"], row["ramp_vs_learned"]))
        # The ramp tells whether the errors enter the precision law at all: beyond tol they
        # steer it ("adaptation"). Within tol, the fixed gains tell whether the end values
        # suffice ("clock") or the time path of the gains matters ("clock; the path matters").
        if not math.isfinite(ramp_gap):
            row["verdict"] = "not run" if not math.isfinite(fixed) else \
                ("clock by the fixed gains only" if fixed <= tol else "undecided (no ramp)")
        elif ramp_gap > tol:
            row["verdict"] = "adaptation"
        elif not math.isfinite(fixed):
            row["verdict"] = "clock by the ramp only"
        else:
            row["verdict"] = "clock" if fixed <= tol else "clock; the path matters"
        row["clock"] = row["verdict"] == "clock"
        rows.append(row)
    return rows


def noise_levels(table, reading) -> list[dict]:
    """Per sensor-noise level on one reading: per Table I/II case, learned and ramp MAE,
    the learned final Σ_o⁻¹ (mean over joints) and the error shares."""
    L, start = reading
    metric = PLAN["match"]["metric"]
    out = []
    for sigma in sorted(set(_sel(table, part="noise").noise)):
        rows = []
        for c in _cases_run(table):
            if c.table not in ("I", "II"):
                continue
            at = dict(part="noise", robot="ideal", segment_length=L, start=start, case=c.label, noise=sigma)
            if _sel(table, **at).empty:
                continue
            learned = _sel(table, updates="learned", **at)
            rows.append({
                "case": c.label,
                **{u: _value(_sel(table, updates=u, **at), metric) for u in ("none", "learned", "ramp")},
                "sigma_o_inv_end": _end(learned, "sigma_o_inv_end"),
                "ramp_sigma_o_inv_end": _end(_sel(table, updates="ramp", **at), "sigma_o_inv_end"),
                "error_share_o": _value(learned, "error_share_o"),
                "error_share_o_prime": _value(learned, "error_share_o_prime"),
            })
        if rows and any(math.isfinite(r["learned"]) for r in rows):
            out.append({"noise": float(sigma), "rows": rows,
                        "max_share": _nanmax([max(r["error_share_o"], r["error_share_o_prime"]) for r in rows]),
                        "max_ramp_gap": _nanmax([abs(r["ramp"] / r["learned"] - 1) for r in rows]),
                        "sigma_o_inv_end": float(np.nanmean([r["sigma_o_inv_end"] for r in rows])),
                        "ramp_sigma_o_inv_end": float(np.nanmean([r["ramp_sigma_o_inv_end"] for r in rows]))})
    return out


def held_out(table, reading) -> list[dict]:
    """Each split of the plan: the (κ_σ, κ_τ) with the lowest mean MAE on its ``choose``
    tables, its mean on the ``score`` tables, the chosen-by-``reproduce panda`` pair's and
    the best pair's there."""
    L, start = reading
    metric = PLAN["match"]["metric"]
    t = _sel(table, part="rates", segment_length=L, start=start)
    pairs = sorted(set(zip(t.kappa_sigma, t.kappa_tau)))
    if len(pairs) < 2:
        return []

    def mean(pair, tables):
        s = t[(t.kappa_sigma == pair[0]) & (t.kappa_tau == pair[1]) & t.table.isin(tables)]
        values = [float(v) if st == "complete" else math.inf for v, st in zip(s[metric], s.status)]
        return float(np.mean(values)) if values else math.nan

    out = []
    for split in PLAN["rates"]["splits"]:
        choose = {p: mean(p, split["choose"]) for p in pairs}
        score = {p: mean(p, split["score"]) for p in pairs}
        chosen = min(pairs, key=lambda p: (choose[p], p))
        oracle = min(pairs, key=lambda p: (score[p], p))
        ks, kt = sorted(set(t.kappa_sigma)), sorted(set(t.kappa_tau))
        # How close the choice of κ_τ is: the runner-up κ_τ at the chosen κ_σ and its choose mean.
        runner = min((p for p in pairs if p[0] == chosen[0] and p != chosen), key=lambda p: (choose[p], p), default=None)
        out.append({
            "choose": split["choose"], "score": split["score"], "chosen": list(chosen),
            "chosen_choose_mean": choose[chosen], "chosen_score_mean": score[chosen],
            "default": list(CHOSEN), "default_score_mean": score.get(tuple(CHOSEN), math.nan),
            "oracle": list(oracle), "oracle_score_mean": score[oracle],
            "at_edge": bool((len(ks) > 1 and chosen[0] in (ks[0], ks[-1]))
                            or (len(kt) > 1 and chosen[1] in (kt[0], kt[-1]))),
            "runner_up_kappa_tau": runner[1] if runner else math.nan,
            "runner_up_gap": choose[runner] - choose[chosen] if runner else math.nan,
            "grid": [{"kappa_sigma": p[0], "kappa_tau": p[1], "choose": choose[p], "score": score[p]} for p in pairs],
        })
    return out


def robot_tables(table, reading) -> list[dict]:
    """Tables I–III on each robot of the plan (seed 0): MAE without and with updates."""
    L, start = reading
    metric = PLAN["match"]["metric"]
    out = []
    for robot in dict.fromkeys(_sel(table, part="robots", segment_length=L, start=start).robot):
        rows = []
        for c in _cases_run(table):
            at = dict(part=("robots", "time_base"), robot=robot, segment_length=L, start=start, case=c.label, seed=0,
                      noise=_noise0(table))
            rows.append({"case": c.label, "table": c.table, "paper": list(c.paper),
                         **{u: _value(_sel(table, updates=u, **at), metric) for u in UPDATES},
                         **{f"{u}_q": _value(_sel(table, updates=u, **at), "mae_q") for u in UPDATES}})
        out.append({"robot": robot, "changes": {**PLAN["robots"]}.get(robot, {}), "rows": rows})
    return out


def _pace(table, run) -> dict:
    """How many runs this start simulated, the simulated time of all of them, and a start from
    nothing estimated at the median pace of the runs (wall s per simulated s) on the workers:
    the runs finished over several starts at different loads, so their summed wall time is not it."""
    done = table[table.status.isin(["complete", "diverged"])].drop_duplicates("run_id")
    simulated = float(done.duration.sum())
    pace = float(np.median(done.wall_time / done.duration)) if len(done) else math.nan
    workers = run["workers"] or 2
    return {"ran": run.get("ran"), "simulated": simulated, "pace": pace,
            "scratch_minutes": simulated * pace / workers / 60, "scratch_workers": workers}


def facts(table, run) -> dict:
    """Everything the report states, computed from the table and ``run.json``."""
    baseline, best = tuple(run["baseline"]), tuple(run["best"])
    readings = [baseline] + ([best] if best != baseline else [])
    scores = reading_scores(table)
    scores_q = {(s["segment_length"], s["start"]): s for s in reading_scores(table, "mae_q")}
    for s in scores:
        s["score_q"] = scores_q[(s["segment_length"], s["start"])]["score"]
    names = [_name(r) for r in readings]
    by_reading = {(s["segment_length"], s["start"]): s for s in scores}
    best_cells = sorted(by_reading[best]["cells"], key=lambda c: -abs(math.log(c["ratio"]))
                        if c["ratio"] > 0 and math.isfinite(c["ratio"]) else -math.inf)
    control_rows = {n: controls(table, r) for n, r in zip(names, readings)}
    clock = [f"{r['case']}, {n}" for n in names for r in control_rows[n] if r["verdict"] == "clock"]
    adaptive = [f"{r['case']}, {n}" for n in names for r in control_rows[n] if r["verdict"] == "adaptation"]
    path = [f"{r['case']}, {n}" for n in names for r in control_rows[n] if r["verdict"] == "clock; the path matters"]
    partial = [f"{r['case']}, {n}" for n in names for r in control_rows[n] if r["verdict"].startswith("clock by")]
    tol = PLAN["clock_tolerance"]
    fixed_readings = [n for n in names if any(math.isfinite(r["mae_mu"]["fixed"]) for r in control_rows[n])]
    fixed_as_well = [f"{r['case']}, {n}" for n in fixed_readings for r in control_rows[n]
                     if math.isfinite(r["fixed_vs_learned"]) and abs(r["fixed_vs_learned"]) <= tol]
    fixed_worse = [f"{r['case']}, {n}" for n in fixed_readings for r in control_rows[n]
                   if math.isfinite(r["fixed_vs_learned"]) and abs(r["fixed_vs_learned"]) > tol]
    shares = [max(r["error_share_o"], r["error_share_o_prime"]) for n in names for r in control_rows[n]
              if r["verdict"] != "not run"]
    m = run["stability"]["mass_diagonal"]
    return {
        "baseline": _name(baseline), "best": _name(best), "same": best == baseline,
        "scores": sorted(scores, key=lambda s: s["score"]), "baseline_score": by_reading[baseline]["score"],
        "best_worst": best_cells[:2],
        "consistent": [_name((s["segment_length"], s["start"])) for s in scores if s["consistent"]],
        "readings": names,
        "cases": {n: case_tables(table, r) for n, r in zip(names, readings)},
        "controls": control_rows, "clock_cases": clock, "adaptive_cases": adaptive, "partial_cases": partial,
        "path_cases": path,
        "fixed_readings": fixed_readings, "fixed_as_well": fixed_as_well, "fixed_worse": fixed_worse,
        "fixed_ran": any(math.isfinite(r["mae_mu"]["fixed"]) for n in names for r in control_rows[n]),
        "readings_run": [_name((x["segment_length"], x["start"])) for x in scores],
        "control_cases": len(clock) + len(adaptive) + len(partial) + len(path), "max_share": _nanmax(shares),
        "noise": {n: noise_levels(table, r) for n, r in zip(names, readings)},
        "held_out": held_out(table, baseline),
        "robots": {n: robot_tables(table, r) for n, r in zip(names, readings)},
        "stability": run["stability"], "mass_ratio": [b / a for a, b in zip(m["none"], m["fr3"])],
        "runs": int(table[table.status != "not_run"].run_id.nunique()),
        "failed": int(table.drop_duplicates("run_id").status.isin(["diverged", "error"]).sum()),
        "not_run": int((table.drop_duplicates("run_id").status == "not_run").sum()),
        "cpu": float(table.drop_duplicates("run_id").wall_time.sum()),
        **_pace(table, run),
        "profile": run["profile"], "axes": run["axes"], "workers": run["workers"], "wall": run["wall"],
        "nice": run.get("nice"),
    }


SPREAD = 1e-3   # a seed interval wider than this (rad) is named in the README's summary


def summary(f) -> dict:
    """The numbers of the README's protocol bullet, picked from the report's facts ``f``
    (so the bullet states nothing the committed ``protocol.json`` does not hold)."""
    def at(name):
        rows = f["cases"][name]
        tab = lambda t: [r for r in rows if r["table"] == t]  # noqa: E731
        ctl = [r for r in rows if r["table"] in ("I", "II")]
        cells = [{"case": r["case"], "updates": u, **r[f"mae_mu_{u}"]} for r in rows for u in UPDATES
                 if r[f"mae_mu_{u}"]["n"] > 1]
        spread = [c for c in cells if c["hi"] - c["lo"] > SPREAD]
        narrow = [c["hi"] - c["lo"] for c in cells if c["hi"] - c["lo"] <= SPREAD]
        span = lambda rs, key: [min(r[key]["mean"] for r in rs), max(r[key]["mean"] for r in rs)] if rs else []  # noqa: E731
        pspan = lambda rs, k: [min(r["paper"][k] for r in rs), max(r["paper"][k] for r in rs)] if rs else []  # noqa: E731
        controls = f["controls"][name]
        verdicts = {}
        for r in controls:
            verdicts.setdefault(r["verdict"], []).append(r["case"])
        gaps = lambda key: [r[key] for r in controls if math.isfinite(r[key])]  # noqa: E731
        noise = f["noise"][name]
        ideal = next((rt for rt in f["robots"][name] if rt["robot"] == "ideal"), None)
        robots = []
        for rt in f["robots"][name]:
            if ideal is None or rt["robot"] == "ideal":
                continue
            entry = {"robot": rt["robot"]}
            for u in UPDATES:
                pairs = [(abs(r[u] / i[u] - 1), r, i) for r, i in zip(rt["rows"], ideal["rows"])
                         if math.isfinite(r[u]) and math.isfinite(i[u]) and i[u] > 0]
                worst = max(pairs, key=lambda x: x[0], default=None)
                entry[u] = None if worst is None else {"change": worst[0], "case": worst[1]["case"],
                                                       "ours": worst[1][u], "ideal": worst[2][u]}
            robots.append(entry)
        return {
            "name": name, "seeds": min((r[f"mae_mu_{u}"]["n"] for r in rows for u in UPDATES), default=0),
            "tuned": rows[0] if rows else None,
            "learned_span": span(ctl, "mae_mu_learned"), "learned_paper": pspan(ctl, 1),
            "none_span_III": span(tab("III"), "mae_mu_none"), "learned_span_III": span(tab("III"), "mae_mu_learned"),
            "paper_none_III": pspan(tab("III"), 0), "paper_learned_III": pspan(tab("III"), 1),
            "spread": spread, "narrow": max(narrow) if narrow else math.nan,
            "verdicts": verdicts, "ramp_gap": max((abs(g) for g in gaps("ramp_vs_learned")), default=math.nan),
            "fixed_gaps": gaps("fixed_vs_learned"),
            "noise": [{k: n[k] for k in ("noise", "max_share", "max_ramp_gap", "sigma_o_inv_end",
                                         "ramp_sigma_o_inv_end")} for n in noise],
            "robots": robots,
        }

    return {"scores": f["scores"], "baseline": f["baseline"], "best": f["best"], "baseline_score": f["baseline_score"],
            "consistent": f["consistent"], "best_worst": f["best_worst"], "runs": f["runs"], "profile": f["profile"],
            "readings": [at(n) for n in f["readings"]], "held_out": f["held_out"], "axes": f["axes"],
            "scratch_minutes": f.get("scratch_minutes")}


def write_report(out_dir: str, markdown_path: str) -> None:
    """``protocol.json`` and the report from the table and ``run.json`` saved in ``out_dir``."""
    import importlib.metadata

    import pandas as pd

    from drake_aic.experiments.protocol import profile
    from drake_aic.experiments.report import render
    from drake_aic.runs.outputs import write_atomic, write_json

    table = pd.read_parquet(os.path.join(out_dir, f"{RESULTS}.parquet"))
    with open(os.path.join(out_dir, RUN_JSON)) as saved:
        run = from_json_safe(json.load(saved))
    f = facts(table, run)
    write_json(os.path.join(out_dir, FACTS_JSON), f)
    rel = os.path.relpath(os.path.abspath(out_dir), os.path.dirname(os.path.abspath(markdown_path)))
    full = profile(None)
    cut = {k: {"full": full[k], "run": v} for k, v in run["axes"].items() if v != full[k]}
    text = render("protocol.md", f=f, plan=PLAN, chosen=CHOSEN, quick=run["profile"] == "quick", cut=cut,
                  table_path=f"{rel}/{RESULTS}.csv", drake=importlib.metadata.version("drake"))
    def write(path):
        with open(path, "w") as out:
            out.write(text)

    write_atomic(markdown_path, write)
    docs = os.path.dirname(os.path.abspath(markdown_path))
    results = os.path.join(docs, "results.md")
    if os.path.exists(results) and not run["profile"] == "quick":
        _update_results(results, render("protocol_results.md", f=f))
        _update_between(os.path.join(os.path.dirname(docs), "README.md"), readme_block(f), README_BEGIN, README_END)
    print(f"wrote {markdown_path} and {out_dir}/ ({f['runs']} runs)")


BEGIN, END = "<!-- protocol: begin", "<!-- protocol: end -->"


def refresh_results(results_path: str, protocol_dir: str | None = None) -> None:
    """Re-renders the protocol block of ``results_path`` (docs/results.md) from the saved
    ``protocol.json`` of ``protocol_dir`` (default: ``protocol/`` beside it), if there is one."""
    from drake_aic.experiments.report import render

    folder = protocol_dir or os.path.join(os.path.dirname(os.path.abspath(results_path)), "protocol")
    path = os.path.join(folder, FACTS_JSON)
    if os.path.exists(path) and os.path.exists(results_path):
        with open(path) as saved:
            f = from_json_safe(json.load(saved))
        if f["profile"] != "quick":
            _update_results(results_path, render("protocol_results.md", f=f))


README_BEGIN, README_END = "<!-- protocol summary: begin", "<!-- protocol summary: end -->"


def readme_block(f) -> str:
    """The README's protocol bullet (between its markers), from the report's facts."""
    import textwrap

    from drake_aic.experiments.report import render

    chunks = [" ".join(c.split()) for c in render("protocol_readme.md", s=summary(f)).split("§§")]
    wrap = lambda text, first, rest: textwrap.fill(text, 88, initial_indent=first, subsequent_indent=rest,  # noqa: E731
                                                   break_long_words=False, break_on_hyphens=False)
    lines = [wrap(chunks[0], "- ", "  ")] + [wrap(c, "  - ", "    ") for c in chunks[1:] if c]
    return "\n".join([f"{README_BEGIN} (written by `drake-aic reproduce protocol` from docs/protocol/protocol.json; "
                      "do not edit by hand) -->", *lines, README_END])


def _update_between(path: str, block: str, begin: str, end: str, *, append: bool = False) -> None:
    """Puts ``block`` between the markers ``begin`` … ``end`` of ``path``; without both
    markers, at the file's end if ``append``, else the file is left alone (as is a missing file)."""
    from drake_aic.runs.outputs import write_atomic

    if not os.path.exists(path):
        return
    with open(path) as f:
        text = f.read()
    if begin in text and end in text:
        text = text[: text.index(begin)] + block.rstrip("\n") + text[text.index(end) + len(end):]
    elif append:
        text = text.rstrip("\n") + "\n\n" + block
    else:
        return

    def write(out_path):
        with open(out_path, "w") as out:
            out.write(text if text.endswith("\n") else text + "\n")

    write_atomic(path, write)


def _update_results(path: str, block: str) -> None:
    """Puts ``block`` (the baseline's schedule beside the best-matching reading) into
    ``docs/results.md`` between its markers, or at its end the first time."""
    _update_between(path, block, BEGIN, END, append=True)
