"""The paper's mass-spring-damper experiments (§IV-C, §V): figures and docs/msd.md.

``drake-aic reproduce msd --out docs/figures`` runs every experiment from the
shipped scenario (drake_aic/scenarios/msd.yaml), chooses the learning rates by
the sweep below, writes the PNGs into ``--out`` and the report ``docs/msd.md``
beside that folder. Every number in the report comes from these runs.
"""

import argparse
import os

import numpy as np

from drake_aic.config import load_scenario
from drake_aic.experiments.figures import plot_control, plot_estimation, plot_learning, plot_pid_limit
from drake_aic.experiments.plans import load_plan
from drake_aic.sweep import Runner, simulate_many

PLAN = load_plan("msd")
ESTIMATION_TAU_INV = tuple(PLAN["estimation_tau_inv"])
CONTROL_TAU_INV = tuple(PLAN["control_tau_inv"])
SIGMA_MU_INV = tuple(PLAN["sigma_mu_inv"])
SWEEP_CASES = tuple(PLAN["sweep_cases"])
SWEEP_RATES = tuple(PLAN["sweep_rates"])
PID_LIMIT_TAU_INV = tuple(PLAN["pid_limit_tau_inv"])
PID_LIMIT_SETTINGS = dict(PLAN["pid_limit_settings"])


def _fmt(x, digits=3):
    return "∞" if x == float("inf") else f"{x:.{digits}f}"


def _row(label, summary):
    s = summary
    return (
        f"| {label} | {_fmt(s['mae'])} | {_fmt(s['overshoot'])} | {_fmt(s['settling_time'], 2)} "
        f"| {_fmt(s['final_error'], 4)} | {s['clipped_steps']} |"
    )


_HEADER = "| case | MAE (m) | overshoot (fraction of step) | settling time, 2 % (s) | final error (m) | clipped steps |\n|---|---|---|---|---|---|"


def _choose_rate(sweep_runs):
    """The candidate rate with the lowest mean MAE over SWEEP_CASES (ties: the smaller rate)."""
    means = [np.mean([r.summary["mae"] for r in runs]) for runs in sweep_runs]
    return SWEEP_RATES[int(np.argmin(means))], means


def reproduce(out_dir: str, markdown_path: str, *, workers=None, scheduler=None, quick: bool = False) -> None:
    """Runs every experiment of the plan on the sweep runner, writes the PNGs into
    ``out_dir`` and the report ``markdown_path``; ``quick`` runs the plan's short runs."""
    os.makedirs(out_dir, exist_ok=True)
    with Runner(scheduler, workers) as runner:
        _reproduce(out_dir, markdown_path, runner, quick)


def _reproduce(out_dir, markdown_path, runner, quick):
    common = PLAN["quick"] if quick else {}

    def _scenario(**changes):
        return load_scenario("msd", **{**common, **changes})

    plan = {}
    plan["estimation"] = [_scenario(tau_inv=t, close_loop=False) for t in ESTIMATION_TAU_INV]
    plan["control"] = [_scenario(tau_inv=t) for t in CONTROL_TAU_INV]
    plan["fixed"] = [_scenario(sigma_mu_inv=s) for s in SIGMA_MU_INV]
    plan["pid_limit"] = [_scenario(tau_inv=t, **PID_LIMIT_SETTINGS) for t in PID_LIMIT_TAU_INV] + [
        _scenario(tau_inv=float("inf"), **PID_LIMIT_SETTINGS),
        _scenario(tau_inv=float("inf"), controller="pid", **PID_LIMIT_SETTINGS),
    ]
    for what, rate in (("sensory_precision", "kappa_sigma"), ("tau", "kappa_tau")):
        plan[f"sweep_{what}"] = [
            _scenario(sigma_mu_inv=s, learn=[what], **{rate: k}) for k in SWEEP_RATES for s in SWEEP_CASES
        ]
    keys = list(plan)
    flat = [s for k in keys for s in plan[k]]
    runs_flat = simulate_many(flat, runner=runner)
    runs, i = {}, 0
    for k in keys:
        runs[k] = runs_flat[i : i + len(plan[k])]
        i += len(plan[k])

    chosen = {}
    sweeps = {}
    for what, rate in (("sensory_precision", "kappa_sigma"), ("tau", "kappa_tau")):
        flat_sweep = runs[f"sweep_{what}"]
        per_rate = [flat_sweep[j * len(SWEEP_CASES) : (j + 1) * len(SWEEP_CASES)] for j in range(len(SWEEP_RATES))]
        chosen[what], means = _choose_rate(per_rate)
        sweeps[what] = (per_rate, means)
    learned_plan = {
        what: [_scenario(sigma_mu_inv=s, learn=[what], **{rate: chosen[what]}) for s in SIGMA_MU_INV]
        for what, rate in (("sensory_precision", "kappa_sigma"), ("tau", "kappa_tau"))
    }
    learned_flat = simulate_many(learned_plan["sensory_precision"] + learned_plan["tau"], runner=runner)
    learned = {"sensory_precision": learned_flat[: len(SIGMA_MU_INV)], "tau": learned_flat[len(SIGMA_MU_INV) :]}

    figures = {
        "estimation": "msd_estimation_tau.png",
        "control": "msd_control_tau.png",
        "sensory_precision": "msd_learning_sensory_precision.png",
        "tau": "msd_learning_tau.png",
        "pid_limit": "msd_pid_limit.png",
    }
    plot_pid_limit(PID_LIMIT_TAU_INV, runs["pid_limit"], os.path.join(out_dir, figures["pid_limit"]))
    plot_estimation(ESTIMATION_TAU_INV, runs["estimation"], os.path.join(out_dir, figures["estimation"]))
    plot_control(CONTROL_TAU_INV, runs["control"], os.path.join(out_dir, figures["control"]))
    for what in ("sensory_precision", "tau"):
        plot_learning(SIGMA_MU_INV, runs["fixed"], learned[what], what, chosen[what],
                      os.path.join(out_dir, figures[what]))

    rel = os.path.relpath(out_dir, os.path.dirname(os.path.abspath(markdown_path)) or ".")
    _write_markdown(markdown_path, rel, figures, runs, learned, chosen, sweeps, quick)


def _bias(run):
    return float(np.mean(np.abs(run.data["belief"][0] - run.data["q"][0])))


def _write_markdown(path, rel, figures, runs, learned, chosen, sweeps, quick=False):
    base = runs["control"][0].scenario
    lines = [
        "# Mass-spring-damper: the paper's running example",
        "",
        "Written by `drake-aic reproduce msd --out docs/figures` from its own runs; do not edit by hand.",
        "",
        *(["> **QUICK MODE** (`--quick`): shortened runs to check the pipeline. These are not the results.", ""]
          if quick else []),
        f"Plant ẍ = a − {base.msd.stiffness:g}·x − {base.msd.damping:g}·ẋ (m = {base.msd.mass:g} kg), "
        f"x(0) = {base.initial_position[0]:g} m, ẋ(0) = {base.initial_velocity[0]:g} m/s, "
        f"belief μ(0) = {base.initial_mu[0]:g}, μ'(0) = {base.initial_mu_prime[0]:g}, target {base.target[0]:g} m, "
        f"h = {base.time_step * 1000:g} ms, {base.duration:g} s, κ_μ = {base.kappa_mu[0]:g}/s, κ_a = {base.kappa_a[0]:g}/s, "
        f"Σ_μ⁻¹ = {base.sigma_mu_inv[0]:g}, Σ_μ'⁻¹ = {base.sigma_mu_prime_inv[0]:g}, Σ_o⁻¹ = {base.sigma_o_inv[0]:g}, "
        f"Σ_o'⁻¹ = {base.sigma_o_prime_inv[0]:g}, |a| ≤ {base.action_limit[0]:g} N, sensor noise std {base.noise_std[0]:g} "
        "(drake_aic/scenarios/msd.yaml). The μ' update includes the −κ_μ Σ_μ⁻¹ ε_μ term that the authors' "
        "published script omits. Metrics are measured on the true position x.",
        "",
        "## Estimation only (Fig. 2 of the paper)",
        "",
        f"![estimation]({rel}/{figures['estimation']})",
        "",
        "| τ⁻¹ | mean \\|μ − x\\| (m) |",
        "|---|---|",
    ]
    biases = [_bias(r) for r in runs["estimation"]]
    for tau, b in zip(ESTIMATION_TAU_INV, biases):
        lines.append(f"| {tau:g} | {b:.3f} |")
    grows = all(a < b for a, b in zip(biases, biases[1:]))
    lines += [
        "",
        "The bias toward the target " + ("grows with τ⁻¹, as in the paper." if grows else "does **not** grow monotonically with τ⁻¹ here, unlike the paper."),
        "",
        "## Control for several τ⁻¹ (Fig. 3)",
        "",
        f"![control]({rel}/{figures['control']})",
        "",
        _HEADER,
    ]
    for tau, r in zip(CONTROL_TAU_INV, runs["control"]):
        lines.append(_row(f"τ⁻¹ = {tau:g}", r.summary))
    over = [r.summary["overshoot"] for r in runs["control"]]
    peak = int(np.argmax(over))
    lines += [""]
    if peak == len(over) - 1:
        lines.append("Overshoot grows with τ⁻¹ over the whole range, as in the paper.")
    else:
        lines.append(
            f"Overshoot grows with τ⁻¹ up to τ⁻¹ = {CONTROL_TAU_INV[peak]:g}, as in the paper; beyond it the action "
            f"hits its ±{base.action_limit[0]:g} N limit (see the clipped steps), which caps the overshoot, and the "
            "response keeps oscillating instead of settling. The paper's figure does not say whether its action "
            "was clipped; the authors' script clips at the same ±50 N."
        )
    lines += [
        "",
        "In the τ⁻¹ → ∞ limit the controller is a PI controller with kp = κ_a Σ_o'⁻¹ = "
        f"{base.kappa_a[0] * base.sigma_o_prime_inv[0]:g} and ki = κ_a Σ_o⁻¹ = {base.kappa_a[0] * base.sigma_o_inv[0]:g}. "
        "On this nearly undamped plant that loop is unstable (the characteristic polynomial "
        f"s³ + {base.msd.damping:g}s² + {base.msd.stiffness + base.kappa_a[0] * base.sigma_o_prime_inv[0]:g}s + "
        f"{base.kappa_a[0] * base.sigma_o_inv[0]:g} fails Routh's test): the finite-τ belief dynamics are what "
        "damp the AIC at these gains.",
        "",
    ]
    pid = runs["pid_limit"]
    limit_run, drake_run = pid[-2], pid[-1]
    ref = limit_run.scenario
    lines += [
        "## The PID limit, continuously",
        "",
        f"![pid limit]({rel}/{figures['pid_limit']})",
        "",
        f"Settings changed for this comparison only: Σ_o⁻¹ = {ref.sigma_o_inv[0]:g} (so the PI loop, ki = "
        f"{ref.kappa_a[0] * ref.sigma_o_inv[0]:g}, is stable on this plant), κ_μ = {ref.kappa_mu[0]:g}/s (so the "
        "explicit belief update stays stable at large τ⁻¹), no noise, no action limit.",
        "",
        "| τ⁻¹ | max \\|x_τ − x_PID mode\\| (m) |",
        "|---|---|",
    ]
    gaps = [float(np.max(np.abs(r.data["q"] - limit_run.data["q"]))) for r in pid[:-2]]
    for tau, gap in zip(PID_LIMIT_TAU_INV, gaps):
        lines.append(f"| {tau:g} | {gap:.4f} |")
    to_drake = float(np.max(np.abs(limit_run.data["q"] - drake_run.data["q"])))
    shrinking = all(a > b for a, b in zip(gaps, gaps[1:]))
    lines += [
        "",
        ("The gap to the limit shrinks as τ⁻¹ grows. " if shrinking else "The gap to the limit does **not** shrink monotonically. ")
        + f"The PID mode (`tau_inv: .inf`) and Drake's `PidController` with kp = κ_a Σ_o'⁻¹, ki = κ_a Σ_o⁻¹ and "
        f"kd = 0 differ by at most {to_drake:.1e} m over the run.",
        "",
    ]
    names = {"sensory_precision": ("Σ_o⁻¹ and Σ_o'⁻¹", "κ_σ"), "tau": ("τ⁻¹", "κ_τ")}
    for what in ("sensory_precision", "tau"):
        label, kappa = names[what]
        per_rate, means = sweeps[what]
        fig_no = "Fig. 4" if what == "sensory_precision" else "Fig. 5"
        lines += [
            f"## Learning {label} ({fig_no})",
            "",
            f"Σ_μ'⁻¹ = {base.sigma_mu_prime_inv[0]:g} fixed and Σ_μ⁻¹ raised until the response oscillates.",
            "",
            f"![learning {what}]({rel}/{figures[what]})",
            "",
            f"The paper gives no learning rate. {kappa} was chosen by this sweep: each candidate on the "
            f"oscillating cases Σ_μ⁻¹ ∈ {{{', '.join(f'{c:g}' for c in SWEEP_CASES)}}}, the lowest mean MAE wins.",
            "",
            f"| {kappa} (1/s) | " + " | ".join(f"MAE, Σ_μ⁻¹ = {c:g}" for c in SWEEP_CASES) + " | mean MAE |",
            "|---|" + "---|" * (len(SWEEP_CASES) + 1),
        ]
        for k, runs_k, m in zip(SWEEP_RATES, per_rate, means):
            mark = " (chosen)" if k == chosen[what] else ""
            lines.append(f"| {k:g}{mark} | " + " | ".join(f"{r.summary['mae']:.3f}" for r in runs_k) + f" | {m:.3f} |")
        lines += ["", f"With {kappa} = {chosen[what]:g}/s:", "", _HEADER]
        better = 0
        for s_mu, fixed, lrn in zip(SIGMA_MU_INV, runs["fixed"], learned[what]):
            lines.append(_row(f"Σ_μ⁻¹ = {s_mu:g}, fixed", fixed.summary))
            lines.append(_row(f"Σ_μ⁻¹ = {s_mu:g}, learning {label}", lrn.summary))
            better += lrn.summary["mae"] < fixed.summary["mae"]
        oscillating = [
            s_mu for s_mu, fixed in zip(SIGMA_MU_INV, runs["fixed"]) if fixed.summary["settling_time"] == float("inf")
        ]
        settled = [
            s_mu
            for s_mu, fixed, lrn in zip(SIGMA_MU_INV, runs["fixed"], learned[what])
            if fixed.summary["settling_time"] == float("inf") and lrn.summary["settling_time"] < float("inf")
        ]
        lines += [
            "",
            f"Learning {label} lowered the MAE in {better} of {len(SIGMA_MU_INV)} cases. Without learning the "
            f"response does not settle for Σ_μ⁻¹ ∈ {{{', '.join(f'{c:g}' for c in oscillating)}}}; with learning "
            + (
                f"it settles for Σ_μ⁻¹ ∈ {{{', '.join(f'{c:g}' for c in settled)}}}."
                if settled
                else "it still does not settle in any of them."
            ),
            "",
        ]
        if what == "tau":
            for s_mu, fixed, lrn in zip(SIGMA_MU_INV, runs["fixed"], learned[what]):
                if fixed.summary["settling_time"] == float("inf") and lrn.summary["settling_time"] == float("inf"):
                    tau = lrn.data["tau_inverse"][0]
                    lines += [
                        f"The paper finds that learning τ⁻¹ alone is enough to remove the oscillations. Here, for "
                        f"Σ_μ⁻¹ = {s_mu:g}, it is not: τ⁻¹ falls from {tau[0]:g} to {tau[-1]:.2f} (bound "
                        f"{base.tau_inv_min[0]:g}) but the loop keeps oscillating against the action limit "
                        f"({lrn.summary['clipped_steps']} clipped steps).",
                        "",
                    ]
        if what == "sensory_precision":
            p_end = [float(r.data["sensory_precision"][0, -1]) for r in learned[what]]
            lines += [
                "The learned precisions do not converge to the sensor noise: with small prediction errors "
                "Ṗ = κ_σ/(2P) − κ_σ ε²/2 keeps them growing (Σ_o⁻¹ at the end: "
                + ", ".join(f"{p:.2f}" for p in p_end)
                + f"; upper bound {base.precision_max[0]:g}), which raises the controller's gains κ_a Σ_o⁻¹ — "
                "the paper's remark that the precisions lose their physical meaning.",
                "",
            ]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/figures")
    parser.add_argument("--markdown", default=None)
    parser.add_argument("--quick", action="store_true", help="short runs to check the pipeline (not the results)")
    args = parser.parse_args(argv)
    reproduce(args.out, args.markdown or os.path.join(os.path.dirname(os.path.abspath(args.out)), "msd.md"),
              quick=args.quick)


if __name__ == "__main__":
    main()
