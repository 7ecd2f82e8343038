"""The benchmark's targets: each a goal, the measured figure, whether it is met and by how much."""


def _target(what: str, goal: float, measured: float, at_most: bool = True) -> dict:
    return {"what": what, "goal": f"{'≤' if at_most else '≥'} {goal:g}", "goal_value": goal, "measured": measured,
            "met": bool(measured <= goal if at_most else measured >= goal),
            "margin": (goal - measured) if at_most else (measured - goal)}


def evaluate_targets(r: dict) -> dict:
    """{name: {what, goal, goal_value, measured, met, margin}}; margin ≥ 0 exactly when the target is met."""
    cores = r["sweep"]["cores"]
    dc = r["diagram_cost"]
    logged = dc["variants"]["d_aic_learning_logged"]
    targets = {
        "d_over_b_ratio": _target("wall time of (d), the AIC with updates, over (b), Drake's PidController",
                                  1.3, dc["d_over_b_ratio"]["median"]),
        "d_minus_a_us_per_step": _target("what the AIC blocks add to the plant's diagram: (d) − (a), µs per step",
                                         35.0, dc["d_minus_a_us_per_step"]["median"]),
        "blocks_n7_us_per_tick": _target("estimator + controller + learner wired, n = 7, raw µs per tick",
                                         20.0, r["block_cost"]["n7"]["all"]["raw_us_per_tick"]["median"]),
        "logged_realtime_factor_ratio": _target("real-time factor of (d) with the default logging",
                                                10.0, logged["realtime_factor_ratio"]["median"], at_most=False),
        "logged_over_d_ratio": _target("wall time of (d) with the default logging over (d) unlogged",
                                       1.2, dc["logged_over_d_ratio"]["median"]),
        "wall_linearity_long_over_fresh_ratio": _target(
            "wall time of one long (d) run over fresh short runs of the same total length, taking turns "
            "(1 = linear, > 1 = it slows down as it runs)",
            1.05, r["growth"]["duration"]["long_over_fresh_ratio"]["median"]),
        "decimated_rss_slope_mib_per_100s": _target("peak RSS of decimated runs: MiB per 100 s simulated",
                                                    5.0, r["memory"]["growth"]["rss_slope_mib_per_100s"]),
        "sweep_speedup_over_ceiling_ratio": _target(
            f"Table I sweep speed-up on {cores} cores over the parallel ceiling measured on this machine",
            0.95, r["sweep"]["speedup_over_ceiling_ratio"]["median"], at_most=False),
    }
    if "runner" in r:  # a bench.json measured before item 8 has no such figure
        runner = r["runner"]
        targets["runner_overhead_per_run_s"] = _target(
            f"the sweep runner's overhead per run ({runner['runs']} runs of {runner['simulated_s']:g} s, "
            f"{runner['workers']} workers, cluster start-up included): (workers × wall − Σ runs) / runs, s",
            0.2, runner["overhead_per_run_s"]["median"])
    return targets

