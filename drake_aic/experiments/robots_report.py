"""``docs/robots.md`` from the runs of :mod:`drake_aic.experiments.robots`: the table, the
error-trace figures, a Meshcat screenshot per arm, and the report filled from
``templates/robots.md``.

:func:`reproduce` runs the study and writes everything into ``--out``: ``robots_runs.json``
and ``.parquet`` (one row per arm, controller and task), ``robots_traces.json`` (each row's
error against time), ``robots_run.json`` (what the study was: its arms, run counts and
times), the screenshots, then the figures and the report from those files, which
``python -m drake_aic.experiments.robots_report --report-only`` re-renders without running
anything.
"""

import argparse
import json
import math
import os
import sys

from drake_aic.experiments.robots import CONTROLLERS, LABELS, PLAN, SUMMARY, run_all, transfers

RUNS_FILE = "robots_runs"
TRACES_FILE = "robots_traces.json"  # each row's error against time (the figures), keyed arm/controller/task
RUN_FILE = "robots_run.json"  # the study itself: arms, quick, run counts, times, screenshots
FIGURES = {"step": "robots_step.png", "schedule": "robots_schedule.png"}
COLOURS = {"panda_gains": "0.45", "aic": "tab:blue", "aic_learn": "tab:green", "uaic": "tab:orange", "mrac": "tab:brown", "pid": "tab:red", "idc": "tab:purple"}
TASKS = ("step", "schedule")


def reproduce(out_dir: str, markdown_path: str, *, workers=None, scheduler=None, quick: bool = False) -> None:
    """Runs the study, writes ``out_dir`` (table, traces, screenshots, figures) and the report."""
    os.makedirs(out_dir, exist_ok=True)
    raw = run_all(out_dir, workers=workers, scheduler=scheduler, quick=quick)
    meta = dict(arms=raw["arms"], quick=quick, ran=raw["ran"], reused=raw["reused"], cpu=raw["cpu"], wall=raw["wall"],
                workers=raw["workers"], shots=raw["shots"])
    write_table(table(raw), meta, out_dir)
    report_from_table(out_dir, markdown_path)


def table(raw: dict) -> list[dict]:
    """One record a row of the report: arm, controller, task, the scale, the numbers, the trace."""
    out = []
    for arm in raw["arms"]:
        entry = raw["study"][arm]
        for name in CONTROLLERS:
            found = entry["found"].get(name)
            for task in TASKS:
                row = entry["rows"][name][task]
                m = row["metrics"]
                out.append(dict(
                    arm=arm, joints=entry["base"].num_joints, controller=name, task=task, status=row["status"],
                    scale=1.0 if found is None else float(found["scale"]),
                    achieved=True if found is None else bool(found["achieved"]),
                    bracketed=True if found is None else bool(found["bracketed"]),
                    evaluations=[] if found is None else [[float(x), float(mae)] for x, mae, _ in found["evaluations"]],
                    target=entry["target"], e0=entry["e0"],
                    spectral_radius=entry["radius"].get((name, task), math.nan),
                    **{k: float(m[k]) if k in m else math.nan for k in SUMMARY},
                    run_id=row["id"], t_trace=m.get("t_trace", []), err_trace=m.get("err_trace", []),
                ))
    return out


def write_table(records: list[dict], meta: dict, out_dir: str) -> None:
    import pandas as pd

    from drake_aic.config import json_safe
    from drake_aic.runs.outputs import write_atomic

    traces = {f"{r['arm']}/{r['controller']}/{r['task']}": {k: r.pop(k) for k in ("t_trace", "err_trace")}
              for r in records}
    for name, value in ((f"{RUNS_FILE}.json", records), (TRACES_FILE, traces), (RUN_FILE, meta)):
        def write(tmp, value=value):
            with open(tmp, "w") as f:
                json.dump(json_safe(value), f, indent=None if value is traces else 1)
                f.write("\n")

        write_atomic(os.path.join(out_dir, name), write)
    write_atomic(os.path.join(out_dir, f"{RUNS_FILE}.parquet"),
                 lambda tmp: pd.DataFrame(records).to_parquet(tmp, index=False))


def _load(path: str):
    from drake_aic.config import from_json_safe

    with open(path) as f:
        return from_json_safe(json.load(f))


def report_from_table(out_dir: str, markdown_path: str) -> None:
    """The figures and the report from the files :func:`reproduce` wrote into ``out_dir``."""
    records = _load(os.path.join(out_dir, f"{RUNS_FILE}.json"))
    traces = _load(os.path.join(out_dir, TRACES_FILE))
    meta = _load(os.path.join(out_dir, RUN_FILE))
    write_figures(records, traces, meta["arms"], out_dir)
    rel = os.path.relpath(out_dir, os.path.dirname(os.path.abspath(markdown_path)) or ".")
    write_report(markdown_path, records, meta, rel)


def write_figures(records: list[dict], traces: dict, arms: list, out_dir: str) -> None:
    from drake_aic.experiments.figures import plot_error_traces

    status = {(r["arm"], r["controller"], r["task"]): r["status"] for r in records}
    for task, title in (("step", "Step from home"), ("schedule", "Two-goal schedule")):
        panels = []
        for arm in arms:
            lines = [(LABELS[n], traces[f"{arm}/{n}/{task}"], COLOURS[n]) for n in CONTROLLERS
                     if status[(arm, n, task)] == "complete"]
            panels.append((arm, lines))
        plot_error_traces(panels, os.path.join(out_dir, FIGURES[task]),
                          suptitle=f"{title}: each controller at the scale its search chose on the step")


def _arm_numbers(arm: str, records: list[dict]) -> dict:
    from drake_aic.config import load_scenario
    from drake_aic.experiments.robots import mass_diagonal, tunings
    from drake_aic.plants.arm_checks import inertia_ratio

    base = load_scenario(arm)
    rows = {(r["controller"], r["task"]): r for r in records if r["arm"] == arm}
    step = rows[("panda_gains", "step")]
    verdict = transfers(rows, step["target"])
    aic = rows[("aic", "step")]
    return dict(
        name=arm, joints=base.num_joints, model=base.robot.arm.model, e0=step["e0"], target=step["target"],
        rows=rows, tunings=tunings(base, mass_diagonal(base)), transfers=verdict["transfers"],
        reasons=verdict["reasons"], aic_scale=aic["scale"], aic_achieved=aic["achieved"],
        aic_bracketed=aic["bracketed"], kappa_a=base.per_joint("aic.kappa_a")[0], inertia_ratio=inertia_ratio(base.robot.arm),
        pace=step["mae"] / step["e0"] if step["status"] == "complete" else math.inf,
    )


def write_report(path: str, records: list[dict], meta: dict, rel: str) -> None:
    from drake_aic.config import load_scenario
    from drake_aic.experiments.report import render
    from drake_aic.experiments.robots import learning_changes
    from drake_aic.plants.arm_checks import INERTIA_SLACK

    arms = [_arm_numbers(arm, records) for arm in meta["arms"]]
    reference = next((a for a in arms if a["name"] == "panda_urdf"), None)
    learning = learning_changes()
    text = render(
        "robots.md", quick=meta["quick"], arms=arms, reference=reference, labels=LABELS, controllers=CONTROLLERS,
        figures=FIGURES, shots=meta["shots"], rel=rel, plan=PLAN, runs=meta["ran"] + meta["reused"], ran=meta["ran"],
        reused=meta["reused"], cpu_min=meta["cpu"] / 60, wall_min=meta["wall"] / 60, workers=meta["workers"],
        not_transferring=[a for a in arms if not a["transfers"]], slack=INERTIA_SLACK,
        learning={k: learning[f"learning.{k}"] for k in ("kappa_sigma", "kappa_tau")}, refused=refused_models(),
        gains=_gains(load_scenario(meta["arms"][0])),
    )
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        f.write(text)


def refused_models() -> list[dict]:
    """The plan's ``refused`` models, each with the one-line error loading it gives now."""
    from drake_aic.config import apply, load_scenario

    out = []
    for name, spec in PLAN["refused"].items():
        base = load_scenario(spec["like"])
        try:
            apply(base, {k: v for k, v in spec.items() if k not in ("like", "why")})
            error = None
        except ValueError as e:
            error = str(e)
        model = next(v for k, v in spec.items() if k.endswith("model"))
        out.append(dict(name=name, model=model, why=spec["why"], error=error))
    return out


def _gains(base) -> dict:
    """The Panda's AIC as every arm's scenario ships it (one value on every joint)."""
    names = ("aic.kappa_mu", "aic.kappa_a", "aic.sigma_o_inv", "aic.sigma_o_prime_inv", "aic.sigma_mu_inv",
             "aic.sigma_mu_prime_inv", "aic.tau_inv", "sensor.noise_std")
    return {name.split(".")[1]: float(base.per_joint(name)[0]) for name in names}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/robots", help="folder for the table, the figures and the screenshots")
    parser.add_argument("--markdown", help="report path (default: robots.md beside --out)")
    parser.add_argument("--workers", type=int, default=None, help="embedded cluster's worker processes")
    parser.add_argument("--scheduler", default=None, help="an existing Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--quick", action="store_true", help="shortened runs to check the pipeline (not the results)")
    parser.add_argument("--report-only", action="store_true",
                        help="re-render the figures and the report from the files already in --out (no runs)")
    args = parser.parse_args(argv)
    markdown = args.markdown or os.path.join(os.path.dirname(os.path.abspath(args.out)), "robots.md")
    if args.report_only:
        report_from_table(args.out, markdown)
    else:
        reproduce(args.out, markdown, workers=args.workers, scheduler=args.scheduler, quick=args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
