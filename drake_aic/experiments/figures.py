"""Every figure of the reports, in one matplotlib style (:data:`STYLE`)."""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_aic.runs.metrics import SETTLING_BAND  # noqa: E402

# One style for every figure: light grid, small legends, one resolution.
STYLE = {"grid.alpha": 0.3, "legend.fontsize": 8, "savefig.dpi": 110}
plt.rcParams.update(STYLE)


def save(fig, path, **layout):
    fig.tight_layout(**layout)
    fig.savefig(path)
    plt.close(fig)


def _fmt_time(x):
    return f"never within {SETTLING_BAND:.0%}" if math.isinf(x) else f"{x:.2f} s"


# ---------------------------------------------------------------------------- mass-spring-damper
def _axes_labels(ax, ylabel="position (m)"):
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _target(ax, run):
    ax.plot(run.data["t"], run.data["target"][0], "k--", lw=1.2, label="target $\\mu_d$")


def plot_estimation(tau_inv, runs, path):
    fig, ax = plt.subplots(figsize=(7, 4))
    # The paper's colours: τ⁻¹ = 0.1 red, 8 green, the true position blue dashed.
    for tau, run, color in zip(tau_inv, runs, ("tab:red", "tab:orange", "tab:green")):
        ax.plot(run.data["t"], run.data["belief"][0], color=color, label=f"belief $\\mu$, $\\tau^{{-1}}$ = {tau:g}")
    ax.plot(runs[0].data["t"], runs[0].data["q"][0], "--", color="tab:blue", lw=1.5, label="true position $x$")
    _target(ax, runs[0])
    ax.set_title("Estimation only (no action): higher $\\tau^{-1}$, more bias toward the target")
    _axes_labels(ax)
    save(fig, path)


def plot_control(tau_inv, runs, path):
    fig, ax = plt.subplots(figsize=(7, 4))
    for tau, run in zip(tau_inv, runs):
        ax.plot(run.data["t"], run.data["q"][0], label=f"$x$, $\\tau^{{-1}}$ = {tau:g}")
    _target(ax, runs[0])
    ax.set_title("Control: higher $\\tau^{-1}$, more aggressive control and overshoot")
    _axes_labels(ax)
    save(fig, path)


def plot_pid_limit(tau_inv, runs, path):
    """x(t) for growing τ⁻¹, the PID mode, and Drake's PidController with the equivalent gains."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for tau, run in zip(tau_inv, runs):
        ax.plot(run.data["t"], run.data["q"][0], label=f"AIC, $\\tau^{{-1}}$ = {tau:g}")
    ax.plot(runs[-2].data["t"], runs[-2].data["q"][0], color="k", lw=2.5, alpha=0.4, label="AIC, $\\tau^{-1}$ = ∞ (PID mode)")
    ax.plot(runs[-1].data["t"], runs[-1].data["q"][0], "m:", lw=1.5, label="Drake PidController (kp = κ_a Σ_o'⁻¹, ki = κ_a Σ_o⁻¹)")
    _target(ax, runs[0])
    ax.set_title("The τ⁻¹ → ∞ limit is Drake's PI controller")
    _axes_labels(ax)
    save(fig, path)


def plot_learning(sigma_mu_inv, fixed, learned, what, kappa, path):
    """Three panels: x without learning, x with learning, the learned hyperparameters."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for s_mu, run in zip(sigma_mu_inv, fixed):
        axes[0].plot(run.data["t"], run.data["q"][0], label=f"$\\Sigma_\\mu^{{-1}}$ = {s_mu:g}")
    for s_mu, run in zip(sigma_mu_inv, learned):
        axes[1].plot(run.data["t"], run.data["q"][0], label=f"$\\Sigma_\\mu^{{-1}}$ = {s_mu:g}")
    for ax in axes[:2]:
        _target(ax, fixed[0])
        _axes_labels(ax)
    axes[0].set_title("no learning")
    if what == "sensory_precision":
        axes[1].set_title(f"learning $\\Sigma_o^{{-1}}, \\Sigma_{{o'}}^{{-1}}$ ($\\kappa_\\sigma$ = {kappa:g}/s)")
        for s_mu, run in zip(sigma_mu_inv, learned):
            line = axes[2].plot(run.data["t"], run.data["sensory_precision"][0], label=f"$\\Sigma_o^{{-1}}$, $\\Sigma_\\mu^{{-1}}$ = {s_mu:g}")
            axes[2].plot(run.data["t"], run.data["sensory_precision"][1], ":", color=line[0].get_color(), label=f"$\\Sigma_{{o'}}^{{-1}}$, $\\Sigma_\\mu^{{-1}}$ = {s_mu:g}")
        _axes_labels(axes[2], "learned precision")
    else:
        axes[1].set_title(f"learning $\\tau^{{-1}}$ ($\\kappa_\\tau$ = {kappa:g}/s)")
        for s_mu, run in zip(sigma_mu_inv, learned):
            axes[2].plot(run.data["t"], run.data["tau_inverse"][0], label=f"$\\Sigma_\\mu^{{-1}}$ = {s_mu:g}")
        _axes_labels(axes[2], "learned $\\tau^{-1}$")
    axes[2].set_title("learned hyperparameters")
    save(fig, path)


# ---------------------------------------------------------------------------- Panda


def plot_step_response(run_without, run_with, path, *, title=None):
    """The paper's Fig. 6: every joint's step response without and with updates, target dashed."""
    n = run_without.scenario.num_joints
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5), sharex=True)
    axes = axes.ravel()
    for j in range(n):
        ax = axes[j]
        ax.plot(run_without.data["t"], run_without.data["q"][j], color="tab:red", label="no updates")
        ax.plot(run_with.data["t"], run_with.data["q"][j], color="tab:blue", label="updating τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹")
        ax.plot(run_with.data["t"], run_with.data["target"][j], "k--", lw=1.2, label="target μ_d")
        ax.set_title(f"joint {j + 1}")
        ax.set_ylabel("q (rad)")
        ax.grid(alpha=0.3)
    ax = axes[n]
    if "tau_inverse" in run_with.data:
        d = run_with.data
        ax.plot(d["t"], d["tau_inverse"].mean(axis=0), label="τ⁻¹ (1/s)")
        ax.plot(d["t"], d["sensory_precision"][:n].mean(axis=0), label="Σ_o⁻¹")
        ax.plot(d["t"], d["sensory_precision"][n:].mean(axis=0), label="Σ_o'⁻¹")
        ax.set_title("learned, mean over joints (with updates)")
        ax.set_ylabel("value")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[n - 3 :]:
        ax.set_xlabel("time (s)")
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    save(fig, path)


#: The demo figure's colours: the true q as a wide light line, the belief μ as a thin dark
#: line on top (the viewer's belief colour), so the two stay apart where they overlap.
Q_STYLE = {"color": "tab:blue", "lw": 3.0, "alpha": 0.35}
BELIEF_STYLE = {"color": "#b0179c", "lw": 0.9}
#: The τ⁻¹ panel spans at least this fraction of its starting value, so that a drift of a
#: fraction of a percent does not fill the axis.
MIN_RELATIVE_SPAN = 0.1
#: Seconds at the end of the run over which the precisions' final slope is taken.
END_SLOPE_WINDOW = 3.0


def end_slope(t, values, window: float = END_SLOPE_WINDOW) -> float:
    """Least-squares slope (per second) of ``values`` over the last ``window`` seconds."""
    keep = t >= t[-1] - window
    if np.count_nonzero(keep) < 2:
        return 0.0
    return float(np.polyfit(t[keep], values[keep], 1)[0])


def relative_change(rows) -> float:
    """Largest |x(t) − x(0)| / |x(0)| over the rows (joints) and samples of ``rows``."""
    start = np.abs(rows[:, :1])
    return float(np.max(np.abs(rows - rows[:, :1]) / np.where(start > 0, start, 1.0)))


def tau_axis_limits(tau) -> tuple[float, float]:
    """y limits of the τ⁻¹ panel: the data's range, widened to at least
    :data:`MIN_RELATIVE_SPAN` of the largest starting value, with a 10 % margin."""
    middle, half = 0.5 * (tau.min() + tau.max()), 0.5 * (tau.max() - tau.min())
    half = max(half, 0.5 * MIN_RELATIVE_SPAN * float(np.max(np.abs(tau[:, 0]))))
    return middle - 1.1 * half, middle + 1.1 * half


def plot_pick_and_place(run, path):
    """Pick-and-place of one run: q (and the belief μ, if any) of each joint against the
    dashed target, plus the learned τ⁻¹ and Σ_o⁻¹, Σ_o'⁻¹ when the run has a learner.

    q is drawn as a wide light line and μ as a thin dark one over it; the τ⁻¹ panel spans
    at least :data:`MIN_RELATIVE_SPAN` of its starting value and states its largest
    relative change; the precision panel states each precision's slope over the last
    :data:`END_SLOPE_WINDOW` seconds (a positive slope: still rising when the run ends)."""
    d = run.data
    t = d["t"]
    n = d["q"].shape[0]
    has_belief = "belief" in d
    fig, axes = plt.subplots(3, 3, figsize=(15, 10), sharex=True)
    axes = axes.ravel()
    for j in range(n):
        ax = axes[j]
        ax.plot(t, d["q"][j], label="q (true)", **Q_STYLE)
        if has_belief:
            ax.plot(t, d["belief"][j], label="belief μ", **BELIEF_STYLE)
        ax.plot(t, d["target"][j], "k--", lw=1.1, label="target μ_d")
        ax.set_title(f"joint {j + 1}")
        ax.set_ylabel("position (rad)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if has_belief and "tau_inverse" in d:
        ax = axes[n]
        tau = d["tau_inverse"]
        for j in range(n):
            ax.plot(t, tau[j], label=f"joint {j + 1}")
        ax.set_ylim(*tau_axis_limits(tau))
        ax.set_title(f"τ⁻¹ (largest change {100 * relative_change(tau):.2g} % of its start)")
        ax.set_ylabel("τ⁻¹ (1/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
        ax = axes[n + 1]
        p = d["sensory_precision"]
        for rows, name in ((p[:n], "Σ_o⁻¹"), (p[n:], "Σ_o'⁻¹")):
            mean = rows.mean(axis=0)
            slope = end_slope(t, mean)
            ax.plot(t, mean, label=f"{name} (mean over joints); last {END_SLOPE_WINDOW:g} s: {slope:+.3g} /s")
        ax.set_title(f"sensory precisions (slopes > 0: still rising at {t[-1]:g} s)")
        ax.set_ylabel("precision")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    else:
        for ax in axes[n:]:
            ax.axis("off")
    for ax in axes[-3:]:
        ax.set_xlabel("time (s)")
    s = run.summary
    fig.suptitle(
        f"Panda pick-and-place: MAE {s['mae']:.4f} rad (true q), overshoot {s['overshoot']:.3f}, "
        f"settling {_fmt_time(s['settling_time'])}"
    )
    save(fig, path)


def plot_error_traces(panels, path, *, suptitle, cols=3):
    """panels: list of (title, [(label, result, colour)]) → mean |μ_d − q| over joints vs
    time, one panel each, one legend for all (lines with the same label share it)."""
    cols = min(cols, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.4 * rows + 1.0), squeeze=False, sharey=True)
    axes = axes.ravel()
    handles = {}
    for ax, (title, lines) in zip(axes, panels):
        for label, result, colour in lines:
            if "err_trace" in result:
                (line,) = ax.semilogy(
                    result["t_trace"], np.maximum(result["err_trace"], 1e-6), color=colour, lw=1.0, label=label
                )
                handles.setdefault(label, line)
        ax.set_title(title)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("mean |μ_d − q| over joints (rad)")
        ax.grid(alpha=0.3, which="both")
    for ax in axes[len(panels) :]:
        ax.axis("off")
    fig.suptitle(suptitle)
    ncol = min(cols, len(handles))
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize=8)
    save(fig, path, rect=(0, 0.015 + 0.25 * math.ceil(len(handles) / ncol) / fig.get_figheight(), 1, 1))


# ---------------------------------------------------------------------------- τ⁻¹ learning (docs/tau.md)
def plot_tau_grid(grid, panels, path, *, title):
    """One column a case: MAE against κ_τ (τ⁻¹ only, both; no learning and Σ_o⁻¹ only as
    lines; diverged runs as red crosses) above τ⁻¹ at the end and its range over the run."""
    fig, axes = plt.subplots(2, len(panels), figsize=(3.3 * len(panels), 6.0), squeeze=False, sharex=True)
    for (top, bottom), p in zip(axes.T, panels):
        top.semilogx(grid, p["tau"], "o-", color="tab:blue", label="τ⁻¹ only")
        top.semilogx(grid, p["both"], "s--", color="tab:purple", label="τ⁻¹ and Σ_o⁻¹")
        top.axhline(p["fixed"], color="k", lw=1.2, label="no learning")
        top.axhline(p["sigma"], color="tab:green", ls=":", lw=1.5, label="Σ_o⁻¹ only")
        finite = [v for v in p["tau"] + p["both"] + [p["fixed"], p["sigma"]] if np.isfinite(v)]
        for k, _ in p["diverged"]:
            top.plot(k, max(finite), "x", color="tab:red", ms=9, mew=2, label="diverged")
        top.set_title(p["label"])
        top.set_ylabel("MAE")
        top.grid(alpha=0.3, which="both")
        bottom.fill_between(grid, p["tau_min"], p["tau_max"], color="tab:blue", alpha=0.2, label="τ⁻¹ range over the run (τ⁻¹ only)")
        bottom.semilogx(grid, p["tau_end"], "o-", color="tab:blue", label="τ⁻¹ at the end (τ⁻¹ only)")
        bottom.semilogx(grid, p["both_end"], "s--", color="tab:purple", label="τ⁻¹ at the end (both)")
        bottom.set_xlabel("κ_τ (1/s)")
        bottom.set_ylabel("τ⁻¹ (1/s, mean over joints)")
        bottom.grid(alpha=0.3, which="both")
    for row in axes:
        handles = dict(zip(*reversed(row[0].get_legend_handles_labels())))
        row[0].legend(list(handles.values()), list(handles), fontsize=7)
    fig.suptitle(title)
    save(fig, path)


def plot_tau_fig5(panels, path):
    """The paper's Fig. 5 cases with a high initial τ⁻¹: x(t) and τ⁻¹(t), without learning
    and learning τ⁻¹ at each κ_τ. panels: (label, fixed run, [(κ_τ, run)])."""
    fig, axes = plt.subplots(2, len(panels), figsize=(6.5 * len(panels), 6.5), squeeze=False, sharex=True)
    for (top, bottom), (label, fixed, learned) in zip(axes.T, panels):
        colors = plt.cm.viridis(np.linspace(0.0, 0.9, len(learned)))
        top.plot(fixed.data["t"], fixed.data["q"][0], color="k", lw=1.8, label="no learning")
        bottom.plot(fixed.data["t"], fixed.data["tau_inverse"][0], color="k", lw=1.8, label="no learning")
        for (k, run), color in zip(learned, colors):
            top.plot(run.data["t"], run.data["q"][0], color=color, lw=1.0, label=f"learning τ⁻¹, κ_τ = {k:g}")
            bottom.plot(run.data["t"], run.data["tau_inverse"][0], color=color, lw=1.0, label=f"κ_τ = {k:g}")
        _target(top, fixed)
        top.set_title(label)
        _axes_labels(top)
        _axes_labels(bottom, "τ⁻¹ (1/s)")
        bottom.axhline(fixed.scenario.learning.tau_inv_min[0], color="gray", ls=":", lw=1, label="lower bound")
        bottom.legend(fontsize=7)
    fig.suptitle("mass-spring-damper, high initial τ⁻¹ (the paper's Fig. 5): without and with learning τ⁻¹")
    save(fig, path)
