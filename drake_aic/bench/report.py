"""The report of ``drake-aic bench``: its Markdown, its targets table and its growth plot.

The measuring modules of :mod:`drake_aic.bench` fill ``bench.json``; this module only turns
that dictionary into ``docs/benchmarks.md`` and ``growth.png``. The prose is the template
``drake_aic/bench/templates/benchmarks.md`` (the targets table ``targets.md``); the code
passes the measured numbers and the facts a sentence depends on. A saved ``bench.json``
is re-rendered with :func:`render_saved` (``drake-aic bench --render FILE``); an item the
file lacks (one added to the benchmark after it was measured) is left out of the report.
"""

import json
import os

import numpy as np

from drake_aic.bench.closed_loop import RATIOS, SLICE_S
from drake_aic.bench.sweep import SWEEP_KEEP
from drake_aic.bench.timing import MIB
from drake_aic.experiments.report import environment

__all__ = ["plot_growth", "render_saved", "report_markdown", "targets_table", "write_report"]


def _render(name: str, **context) -> str:
    return environment(__package__).get_template(name).render(**context)


def targets_table(targets: dict) -> str:
    return _render("targets.md", targets=targets).rstrip("\n")


def _errorbar(ax, x, figures, **kwargs) -> None:
    """Medians of timed figures with their (min, max) as error bars."""
    med = np.array([f["median"] for f in figures])
    spread = [med - [f["min"] for f in figures], [f["max"] for f in figures] - med]
    ax.errorbar(x, med, yerr=spread, capsize=3, linestyle="none", **kwargs)


def plot_growth(r: dict, path: str) -> None:
    from drake_aic.experiments.figures import plt, save

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    g, j, c = r["growth"]["duration"], r["growth"]["joints"], r["growth"]["closed_loop"]
    t, n = np.asarray(g["simulated_s"]), np.asarray(j["n"])
    _errorbar(left, t, g["wall_s"], marker="o", label="(d), median (min–max)")
    left.plot(t, g["slope_s_per_s"] * t + g["intercept_s"], "-", label=f"fit: {g['slope_s_per_s']:.3g} s/s")
    left.set(xlabel="simulated duration (s)", ylabel="wall time of AdvanceTo (s)", title="AIC with updates, Panda")
    _errorbar(right, n, j["us_per_tick"], marker="o", label="blocks wired, fixed inputs (µs/tick)")
    right.plot(n, j["slope_us_per_joint"] * n + j["intercept_us"], "-",
               label=f"fit: {j['slope_us_per_joint']:.3g} µs/joint")
    _errorbar(right, c["n"], c["us_per_step"], marker="s", label="closed loop without updates: msd, Panda (µs/step)")
    right.set(xlabel="joints n", ylabel="µs per 1 ms tick", title="cost against the number of joints")
    for ax in (left, right):
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save(fig, path)


def report_markdown(r: dict, figure: str) -> str:
    """The Markdown report of the measured ``r``; ``figure`` is growth.png relative to the report."""
    dc = r["diagram_cost"]
    ratios = [(k.removesuffix("_ratio").replace("_over_", " / "), dc[k])
              for k in (*RATIOS, "logged_over_d_ratio") if k in dc]
    return _render(
        "benchmarks.md", command=r["command"], bench_wall_s=r["bench_wall_s"], quick=r["quick"],
        settings=r["settings"], m=r["machine"], slice_s=SLICE_S, dc=dc, ratios=ratios,
        linear="c_linear_over_b_ratio" in dc,
        bc=r["block_cost"], ub=r.get("uaic_block_cost"), mem=r["memory"], mib=MIB, figure=figure,
        growth=r["growth"], sw=r["sweep"], sweep_keep=SWEEP_KEEP, pr=r["profile"], cs=r["cold_start"],
        runner=r.get("runner"), stability=r.get("stability"), geometry=r.get("geometry"), soak=r.get("soak"),
        lat=r.get("lcm_latency"), redone=r.get("redone", []),
        soak_figure=os.path.join(os.path.dirname(figure), "soak.png"), targets=r["targets"], zip=zip)


def write_report(r: dict, out_dir: str, report: str) -> str:
    """Writes ``out_dir/growth.png`` and the Markdown ``report``; returns the figure's path."""
    os.makedirs(out_dir, exist_ok=True)
    os.makedirs(os.path.dirname(os.path.abspath(report)), exist_ok=True)
    figure = os.path.join(out_dir, "growth.png")
    plot_growth(r, figure)
    with open(report, "w") as f:
        f.write(report_markdown(r, os.path.relpath(figure, os.path.dirname(os.path.abspath(report)))))
    return figure


def render_saved(bench_json: str, report: str | None = None) -> str:
    """Re-renders the report (default: benchmarks.md beside the file) and growth.png (beside the
    file) from a saved ``bench.json``, measuring nothing; returns the report's path."""
    try:
        with open(bench_json, encoding="utf-8") as f:
            r = json.load(f)
    except (UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"bench --render: '{bench_json}' is not a bench.json (not JSON: {str(e).splitlines()[0][:80]}); "
                         "allowed: the bench.json that drake-aic bench writes") from None
    if not isinstance(r, dict) or not {"machine", "settings"} <= set(r):
        raise ValueError(f"bench --render: '{bench_json}' is JSON but not a bench.json; allowed: the bench.json that "
                         "drake-aic bench writes")
    out_dir = os.path.dirname(os.path.abspath(bench_json))
    report = report or os.path.join(out_dir, "benchmarks.md")
    write_report(r, out_dir, report)
    return report
