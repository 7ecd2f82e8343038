"""The report of ``drake-aic bench``: its Markdown, its targets table and its growth plot.

:mod:`drake_aic.bench` measures and evaluates the targets; this module only turns the
measured dictionary (``bench.json``) into ``docs/benchmarks.md`` and ``growth.png``.
"""

import os

import numpy as np

from drake_aic.bench import MIB, RATIOS, SLICE_S, SWEEP_KEEP

__all__ = ["plot_growth", "report_markdown", "targets_table"]


def _spread(s: dict) -> str:
    return f"{s['median']:.3g} ({s['min']:.3g}–{s['max']:.3g})"


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def targets_table(targets: dict) -> str:
    return _table(["target", "what", "goal", "measured", "met"],
                  [[name, t["what"], t["goal"], f"{t['measured']:.3g}", "yes" if t["met"] else "**no**"]
                   for name, t in targets.items()])


def _errorbar(ax, x, figures, **kwargs) -> None:
    """Medians of timed figures with their (min, max) as error bars."""
    med = np.array([f["median"] for f in figures])
    spread = [med - [f["min"] for f in figures], [f["max"] for f in figures] - med]
    ax.errorbar(x, med, yerr=spread, capsize=3, linestyle="none", **kwargs)


def plot_growth(r: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _report_diagram_cost(dc: dict) -> list:
    rows = [[k, v["what"], f"{v['build_s']:.3g}", _spread(v["wall_s"]), _spread(v["realtime_factor_ratio"]),
             _spread(v["us_per_step"])] for k, v in dc["variants"].items()]
    ratios = [[k.removesuffix("_ratio").replace("_over_", " / "), _spread(dc[k])]
              for k in (*RATIOS, "logged_over_d_ratio")]
    ratios.append(["d − a (µs per step)", _spread(dc["d_minus_a_us_per_step"])])
    return [f"## 1. Diagram cost on the Panda pick-and-place ({dc['simulated_s']:g} s simulated, "
            f"{dc['time_step_s'] * 1e3:g} ms step, {dc['repeats']} repeats)",
            f"PID gains: {dc['pid_gains_source']}. No loggers except in the last row. Build: build the diagram, "
            "create the context and initialize, measured once.",
            _table(["variant", "what", "build (s)", "wall (s)", "real-time factor", "µs per step"], rows),
            _table(["ratio of wall times (per repeat)", "value"], ratios),
            "logged / d compares the logged run with (d) of the same simulated length. (d) and (d) reference "
            "differ only in `blocks`: the fast float blocks (drake_aic.fast) or the TemplateSystem blocks; "
            "their trajectories are the same to the last bit (tests/test_fast.py)."]


def _report_blocks(bc: dict) -> list:
    label = {"all": "all three, wired", "all_reference": "all three, reference blocks",
             "fused": "fused reference (not the library)"}
    rows = [[f"n = {n}", label.get(w, w), _spread(v["raw_us_per_tick"]), _spread(v["net_us_per_tick"]),
             f"{v['raw_tick_fraction']:.3f}", f"{v['net_tick_fraction']:.3f}"]
            for n in (1, 7) for w, v in bc[f"n{n}"].items()]
    ratio = bc["three_blocks_over_fused_ratio"]
    return [f"## 2. Per-tick cost of the blocks ({bc['ticks']} ticks per repeat after {bc['warmup_ticks']}, "
            f"{bc['repeats']} repeats)",
            "Fixed inputs; `none` is the empty diagram (the framework floor); net = raw − floor of the same repeat.",
            _table(["joints", "block(s)", "raw µs/tick", "net µs/tick", "raw share of 1 ms", "net share of 1 ms"],
                   rows),
            "The fused reference is the estimator, controller and learner (learning both) as one float-only "
            "block with constant parameters and one state vector, calling the same `free_energy` functions "
            "(`bench.FusedReference`; a test checks it steps exactly like the three blocks). It measures the "
            f"price of the three-block shape: the three blocks cost {_spread(ratio['n7'])} times the fused "
            f"block at n = 7 ({_spread(ratio['n1'])} at n = 1). The reference blocks (the TemplateSystems, "
            f"`blocks: reference`) cost {_spread(bc['reference_over_fast_ratio']['n7'])} times the fast ones "
            f"at n = 7."]


def _report_cold_start(cs: dict) -> list:
    rows = [[name, f"{cs[name]['import_s']:.2f}", f"{cs[name]['simulate_s']:.2f}"] for name in ("first", "second")]
    return ["## 7. Cold start (numba's compile cache)",
            f"Two fresh processes one after the other, each importing drake-aic and simulating {cs['simulated_s']:g} s "
            "of (d) with every port logged, sharing a `NUMBA_CACHE_DIR` that is empty before the first: the "
            "first compiles the kernels and writes the cache, the second loads them.",
            _table(["process", "import (s)", "build + simulate (s)"], rows),
            f"Compiling once costs {cs['first_minus_second_s']:.1f} s."]


def _report_memory(mem: dict) -> list:
    g = mem["growth"]
    return [f"## 3. Memory (peak RSS of a fresh process running (d), {mem['simulated_s']:g} s simulated)",
            "Peak RSS is the child's VmHWM (`/proc/self/status`). Its `ru_maxrss` is not used: in a child "
            "started from this process it begins at the parent's RSS, because Linux keeps the high-water "
            "mark across `exec`. Logs held: the summed sizes of the arrays `simulate()` returns.",
            _table(["child process", "peak RSS (MiB)", "logs held (MiB)"],
                   [["import + build only (baseline)", f"{mem['baseline_rss_mib']:.0f}", "0"],
                    ["full logging (every step)", f"{mem['full_log_rss_mib']:.0f}",
                     f"{mem['full_log_bytes'] / MIB:.2f}"],
                    [f"decimated logging ({mem['log_period_s']:g} s)", f"{mem['decimated_rss_mib']:.0f}",
                     f"{mem['decimated_log_bytes'] / MIB:.2f}"]]),
            _table(["decimated run (s simulated)", "peak RSS (MiB)", "logs held (MiB)"],
                   [[f"{t:g}", f"{p:.0f}", f"{b / MIB:.2f}"]
                    for t, p, b in zip(g["simulated_s"], g["peak_rss_mib"], g["log_bytes"])]),
            f"With decimated logging, peak RSS grows by {g['rss_slope_mib_per_100s']:.2f} MiB per 100 s simulated; "
            f"the logs it holds grow by {g['log_slope_mib_per_100s']:.2f} MiB per 100 s. At the end of a run "
            "`simulate()` holds each log twice (the loggers' buffers, reserved up front, and the returned "
            f"copies), so growth beyond the logs is {g['rss_slope_beyond_logs_mib_per_100s']:+.2f} MiB per 100 s."]


def _report_growth(g: dict, figure: str) -> list:
    d, j, c = g["duration"], g["joints"], g["closed_loop"]
    return ["## 4. Growth", f"![wall time against duration, cost against joints]({figure})",
            _table(["(d) simulated (s)", "wall (s)", "relative residual of the fit"],
                   [[f"{t:g}", _spread(w), f"{e:.3f}"]
                    for t, w, e in zip(d["simulated_s"], d["wall_s"], d["rel_residuals_ratio"])]),
            f"Fit: wall = {d['slope_s_per_s']:.4g} s/s × simulated {d['intercept_s']:+.3g} s; "
            f"max relative residual {d['max_rel_residual_ratio']:.3f}. The times are one "
            f"{max(d['simulated_s']):g} s run read when it reached each duration. Alongside it, fresh "
            f"{min(d['simulated_s']):g} s runs one after another (rebuilt outside the timer) covered the same "
            f"{max(d['simulated_s']):g} s in {_spread(d['fresh_chain_wall_s'])} s: the long run took "
            f"{_spread(d['long_over_fresh_ratio'])} times as long (1 is linear growth; the target uses this, "
            "since both saw the same machine speed).",
            _table(["joints n", "blocks wired, raw µs/tick"],
                   [[n, _spread(u)] for n, u in zip(j["n"], j["us_per_tick"])]),
            f"Fit: {j['slope_us_per_joint']:.3g} µs per joint {j['intercept_us']:+.3g} µs.",
            "The blocks learn (τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹); the closed-loop figures are AICs without updates.",
            _table(["closed loop", "n", "µs per step"],
                   [[s, n, _spread(u)] for s, n, u in zip(c["scenario"], c["n"], c["us_per_step"])])]


def _report_sweep(sw: dict) -> list:
    c = sw["machine_ceiling"]
    rows = [[sw[k]["workers"], _spread(sw[k]["wall_s"]), _spread(sw[k]["runs_per_min"])]
            for k in ("one_worker", "all_cores")]
    return [f"## 5. Sweep (Table I: {sw['runs']} runs of {sw['simulated_s']:g} s, {sw['repeats']} repeats, "
            f"{sw['cores']} cores)",
            *([f"This item has {sw['repeats']} repeats where the others have 5: each repeat is "
               f"{2 * sw['runs']} runs of {sw['simulated_s']:g} s, and more would take the full run past "
               "15 minutes."] if sw["repeats"] < 5 and not sw["quick"] else []),
            f"Wall time of `simulate_many(..., keep={SWEEP_KEEP})`, including process start-up: each run "
            "brings back its summary and the arrays Table I's metrics need, as `reproduce` does. This "
            "process is one lane and the other cores are worker processes.",
            _table(["workers", "wall (s)", "runs per minute"], rows), f"Speed-up: {_spread(sw['speedup_ratio'])}; "
            f"over the ceiling below, measured in the same repeat: {_spread(sw['speedup_over_ceiling_ratio'])}.",
            f"What the machine allows: one {c['simulated_s']:g} s run of (d) alone in a fresh process takes "
            f"{_spread(c['alone_wall_s'])} s; {sw['cores']} of them side by side, in {sw['cores']} processes, "
            f"take {_spread(c['side_by_side_wall_s'])} s each at the slowest. So {sw['cores']} cores give at most "
            f"{_spread(c['ceiling_ratio'])} times one core's throughput on this work, start-up aside."]


def _report_profile(pr: dict) -> list:
    units = [[name, _spread(v)] for name, v in pr["unit_costs_us"].items()]
    bp = pr["blocks_profile"]
    top = [[f"`{row['function']}`", f"{row['calls_per_tick']:.3g}", f"{row['own_us_per_tick']:.3g}",
            f"{row['cumulative_us_per_tick']:.3g}", f"{100 * row['own_share']:.1f} %"] for row in bp["top"]]
    return ["## 6. Where the time goes",
            "What one operation of a Python block costs on this machine (µs, median (min–max); the callback is "
            "the tick cost of a diagram with one empty Python update minus the same diagram without it):",
            _table(["operation", "µs"], units),
            f"cProfile of the three wired blocks (n = 7, fixed inputs, {bp['ticks']} ticks). The profiler slows "
            f"the run (here {bp['profiled_us_per_tick']:.0f} µs per tick), so read the shares, not the times. "
            "Numpy's arithmetic operators do not appear as calls of their own: their cost is in the own time "
            "of the function that uses them.",
            _table(["function", "calls per tick", "own µs per tick", "cumulative µs per tick", "own share"], top)]


def report_markdown(r: dict, figure: str) -> str:
    m = r["machine"]
    parts = ["# drake-aic benchmarks", f"Made with `{r['command']}` in {r['bench_wall_s']:.0f} s."]
    if r["quick"]:
        parts.append("**Quick run** (`--quick`): short runs and few repeats; the figures are indicative only.")
    parts += [f"Machine: {m['cpu_model']}, {m['nproc']} cores, {m['platform']}; Python {m['python']}, "
              f"numpy {m['numpy']}, Drake {m['drake']}; {m['date']}; load average at start "
              + ", ".join(f"{x:.2f}" for x in m["load_average_at_start"]) + ".",
              "Timed figures are the median (min–max) of repeats interleaved across the variants of an item; "
              "only `Simulator.AdvanceTo` is timed. In items 1 and 4 the closed-loop runs of a repeat take "
              f"turns, {SLICE_S:g} s of simulated time each, so a drift in the machine's speed hits every "
              "variant alike."]
    parts += _report_diagram_cost(r["diagram_cost"]) + _report_blocks(r["block_cost"]) + _report_memory(r["memory"])
    parts += _report_growth(r["growth"], figure) + _report_sweep(r["sweep"]) + _report_profile(r["profile"])
    parts += _report_cold_start(r["cold_start"])
    if "stability" in r:
        st = r["stability"]
        parts += ["## Stability maps (`drake-aic stability`)",
                  f"One linearization of the Panda loop ({st['panda_states']} states, build and AutoDiffXd conversion "
                  f"included): {st['panda_linearization_s']:.3f} s (median of 5). A {st['map_points']}-point map on "
                  f"{st['map_workers']} processes, pool start included: {st['map_wall_s']:.1f} s "
                  f"({st['map_s_per_point']:.3f} s per point)."]
    if "geometry" in r:
        g = r["geometry"]
        parts += ["## What the Panda's meshes cost a step",
                  "Plant + gravity compensation with zero torque and no viewer, µs a step. A simulated run has no "
                  "geometry unless it is watched (then its visual meshes), so it costs what the plant did before "
                  "it had meshes; the collision meshes serve SceneGraph's queries (`add_panda(..., "
                  "geometry=\"collision\")`). "
                  f"No SceneGraph: {_spread(g['none'])}; visual meshes: {_spread(g['visual'])} "
                  f"({_spread(g['visual_over_none'])}×); visual and collision meshes: {_spread(g['collision'])} "
                  f"({_spread(g['collision_over_none'])}×)."]
    if "soak" in r:  # the soak of drake_aic/soak.py; its figure sits beside growth.png
        from drake_aic.soak import soak_markdown

        parts.append(soak_markdown(r["soak"], os.path.join(os.path.dirname(figure), "soak.png")))
    parts += ["## Targets", "The blocks target uses the raw wired-together figure (not net of the floor)."
              + (" Quick figures are indicative only." if r["quick"] else ""), targets_table(r["targets"])]
    return "\n\n".join(parts) + "\n"
