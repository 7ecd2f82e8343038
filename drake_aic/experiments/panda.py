"""The paper's Panda experiments (Baioumy et al. 2021, §VI): Tables I–III, Fig. 6, docs/results.md.

``drake-aic reproduce panda --out docs/results`` (or ``python -m
drake_aic.experiments.panda --out docs/results``) runs every experiment from the
shipped scenario ``drake_aic/scenarios/panda.yaml`` (the paper's "optimally
tuned" AIC on the baseline's 30 s pick-and-place), writes the PNGs and
``panda_results.json`` into ``--out`` and the report ``docs/results.md``. Every
number in the report comes from these runs; the only numbers typed in here are
the paper's own table values (for the side-by-side columns), the experiment
grid (which cases, which candidate learning rates, which search ranges) and the
baseline's published settings.

What is run (all on the same Panda plant and diagram builder):

* **AIC, no updates** (``learn: []``) and **AIC with updates** of τ⁻¹, Σ_o⁻¹,
  Σ_o'⁻¹ (``learn: [tau, sensory_precision]``, the paper's method) for the
  Table I (Σ_μ⁻¹) and Table II (τ⁻¹) cases. The learning rates κ_σ, κ_τ are
  chosen by a sweep with the rule *lowest mean MAE over the five Table I/II
  cases*, one coordinate at a time: κ_σ over :data:`KAPPA_SIGMA_GRID` at κ_τ =
  :data:`KAPPA_TAU_FIRST`, then κ_τ over :data:`KAPPA_TAU_GRID` at the best κ_σ;
  the sweep's runs at the chosen rates are the "with updates" entries of
  Tables I and II.
* **Baseline AIC** of Pezzato et al. (:data:`BASELINE`): τ⁻¹ = 1, F without the
  log-det terms, no learning, its own precisions.
* **Drake's PidController**: ``controller: pid`` with the AIC's equivalent
  gains (kp = κ_a Σ_o'⁻¹, ki = κ_a Σ_o⁻¹, kd = 0), ``controller: pd`` with
  kp = M_jj ω², kd = 2ζω M_jj (M the mass matrix at the initial pose, ζ = 1),
  and, as our addition because the kd = 0 PID cannot be stabilised on this
  arm, a full PID with all three closed-loop poles of M_jj s³ + kd s² + kp s +
  ki at −ω (kd = 3 M_jj ω, kp = 3 M_jj ω², ki = M_jj ω³).
* Table III, "all controllers tuned to perform alike with no payload": each
  controller's one free scale (baseline κ_μ, PID gain factor, PD and PID ω) is
  found by a 1-D search in code (:func:`_gain_search`) so that its no-payload
  pick-and-place MAE equals the AIC-without-updates one within 1 %; where no
  value in the search range gets there the report says so and the controller
  is run at its nominal setting.

Runs go through a 2-process pool ('spawn' start: one Drake per process); the
searches are driven from the main process one evaluation at a time and get
priority, so they never wait behind the sweep.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

# --------------------------------------------------------------------------- the paper
# MAE (rad) of the real robot, the paper's Tables I, II and III (Baioumy et al. 2021, §VI):
# case → (no updates, updating τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹).
PAPER_TABLE_I = {0.1: (0.028, 0.028), 0.3: (0.088, 0.025), 0.5: (0.118, 0.032)}  # Σ_μ⁻¹ (× I)
PAPER_TABLE_II = {2.0: (0.091, 0.025), 3.0: (0.123, 0.032)}  # τ⁻¹ (× I)
PAPER_TABLE_III = {1.0: (0.024, 0.020), 2.0: (0.029, 0.020), 3.0: (0.027, 0.021)}  # payload (kg)

# --------------------------------------------------------------------------- the grid
SIGMA_MU_INV = tuple(PAPER_TABLE_I)  # Table I cases
TAU_INV = tuple(PAPER_TABLE_II)  # Table II cases (at the tuned Σ_μ⁻¹ = 0.1)
PAYLOADS = tuple(PAPER_TABLE_III)  # Table III cases
LEARN = "learn=[tau, sensory_precision]"
# Candidate learning rates (1/s), searched one coordinate at a time: κ_σ over its grid
# at κ_τ = KAPPA_TAU_FIRST, then κ_τ over its grid at the best κ_σ (6 pairs, not 12).
KAPPA_SIGMA_GRID = (0.1, 1.0, 10.0)
KAPPA_TAU_GRID = (0.01, 0.1, 1.0, 10.0)
KAPPA_TAU_FIRST = 1.0
# The baseline AIC of Pezzato et al. (RA-L 2020), its published real-robot settings: cpezzato/active_inference,
# AICpandapickplace.cpp (var_mu = 5, var_muprime = 10, var_q = var_qdot = 1, k_mu = 11.67, k_a = 200).
BASELINE = (
    "tau_inv=1",
    "log_det_terms=false",
    "learn=[]",
    "sigma_mu_inv=0.2",
    "sigma_mu_prime_inv=0.1",
    "sigma_o_inv=1",
    "sigma_o_prime_inv=1",
    "kappa_mu=11.67",
    "kappa_a=200",
    "action_belief=after_update",  # its loop updates the belief, then the action from it
)
BASELINE_KAPPA_A_GAZEBO = 700.0  # the baseline's Gazebo κ_a: one extra run shows κ_a's effect
PD_ZETA = 1.0  # damping ratio of the PD rule
MATCH_TOLERANCE = 0.01  # |MAE / target − 1| at which a gain search stops
MAX_SEARCH_STEPS = 8  # evaluations after the two bracket ends
# Fig. 6: the step from home to the goal that moves every joint (Center moves only
# joints 2 and 4 by more than 0.04 rad), at Σ_μ⁻¹ = 0.3 I.
FIG7_SIGMA_MU_INV = 0.3
FIG7_GOAL = "release"
FIG7_DURATION = 8.0  # s
DECIMATE = 10  # error traces kept for the figures: every 10th control step
RESULTS_JSON = "panda_results.json"


def _fmt_list(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


# ============================================================================ workers
def _overshoot_rad(q, target, min_step) -> float:
    """Largest excursion past the goal (rad), worst over joints and target segments."""
    change = np.flatnonzero(np.any(np.diff(target, axis=1) != 0, axis=0)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [target.shape[1]]])
    worst = 0.0
    for a, b in zip(starts, stops):
        step = target[:, a] - q[:, a]
        for j in np.flatnonzero(np.abs(step) >= min_step):
            worst = max(worst, float(np.max((q[j, a:b] - target[j, a]) * np.sign(step[j]))))
    return worst


def _measure(run) -> dict:
    """The figures of one run that the report uses (all measured on the true q)."""
    from drake_aic import metrics

    d, s = run.data, run.summary
    n = run.scenario.num_joints
    err = np.abs(d["target"] - d["q"])
    out = {k: s[k] for k in ("mae", "overshoot", "settling_time", "final_error", "clipped_steps", "torque_finite")}
    out["mae_joint"] = err.mean(axis=1).tolist()
    out["overshoot_rad"] = _overshoot_rad(d["q"], d["target"], metrics.MIN_STEP)
    out["effort_limited_steps"] = int(sum(s.get("effort_limited_steps", [0])))
    out["rate_limited_steps"] = int(sum(s.get("rate_limited_steps", [0])))
    out["max_abs_actuation"] = np.abs(d["actuation"]).max(axis=1).tolist()
    out["max_abs_torque_command"] = np.abs(d["torque_command"]).max(axis=1).tolist()
    if "belief" in d:  # the paper's printed formula, |μ_d − μ| on the belief
        out["mae_belief"] = float(np.mean(np.abs(d["target"] - d["belief"][:n])))
        out["start"] = {
            "tau": d["tau_inverse"][:, 0].tolist(),
            "o": d["sensory_precision"][:n, 0].tolist(),
            "op": d["sensory_precision"][n:, 0].tolist(),
        }
        out["tau_inv_end"] = d["tau_inverse"][:, -1].tolist()
        out["sigma_o_inv_end"] = d["sensory_precision"][:n, -1].tolist()
        out["sigma_o_prime_inv_end"] = d["sensory_precision"][n:, -1].tolist()
    out["t_trace"] = d["t"][::DECIMATE].tolist()
    out["err_trace"] = err.mean(axis=0)[::DECIMATE].tolist()
    return out


_KEEP = ("t", "q", "target", "belief", "actuation", "torque_command", "tau_inverse", "sensory_precision")


def _simulate_job(job: dict) -> dict:
    """Worker: one Panda scenario (shipped YAML + overrides) → its measured figures."""
    from drake_aic.config import load_scenario
    from drake_aic.simulate import Run, simulate

    start = time.perf_counter()
    result = {"key": job["key"], "overrides": list(job["overrides"])}
    try:
        run = simulate(load_scenario("panda", list(job["overrides"])))
        result.update(_measure(run))
        if job.get("keep"):
            data = {k: v for k, v in run.data.items() if k in _KEEP}
            result["run"] = Run(scenario=run.scenario, data=data, summary=run.summary)
    except Exception as e:  # a failed run is reported, never hidden
        result["error"] = f"{type(e).__name__}: {e}"
        result["mae"] = math.inf
    result["wall"] = time.perf_counter() - start
    return result


# ============================================================================ scheduling
class _Runner:
    """Keeps ``workers`` simulations in flight; jobs wait in a priority queue
    (lower first), identical jobs run once, callbacks may submit more jobs."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._pool = (
            ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
            if self.workers > 1
            else None
        )
        self._queue: list = []
        self._seq = 0
        self._running: dict = {}
        self._waiting: dict = {}  # key → callbacks
        self._priority: dict = {}  # key → best priority queued
        self._started: set = set()
        self.results: dict = {}
        self.cpu_seconds = 0.0

    @staticmethod
    def job(overrides, keep=False) -> dict:
        overrides = list(overrides)
        return {"key": ("keep|" if keep else "") + "|".join(overrides), "overrides": overrides, "keep": keep}

    def submit(self, job, callback=None, priority=1):
        key = job["key"]
        if callback is not None:
            self._waiting.setdefault(key, []).append(callback)
        if key in self.results:
            self._finish(key)
            return
        best = self._priority.get(key)
        if best is not None and best <= priority:
            return  # already queued (or running) at this priority or better
        self._priority[key] = priority
        self._seq += 1
        heapq.heappush(self._queue, (priority, self._seq, key, job))

    def submit_batch(self, jobs, on_done, priority=1):
        """Calls ``on_done([results in order])`` once every job in ``jobs`` has finished."""
        jobs = list(jobs)
        pending = {j["key"] for j in jobs}

        def done(_result):
            if all(j["key"] in self.results for j in jobs) and pending:
                pending.clear()
                on_done([self.results[j["key"]] for j in jobs])

        for j in jobs:
            self.submit(j, done, priority)

    def _finish(self, key):
        for callback in self._waiting.pop(key, []):
            callback(self.results[key])

    def run(self):
        while self._queue or self._running:
            while self._queue and len(self._running) < self.workers:
                _, _, key, job = heapq.heappop(self._queue)
                if key in self._started:
                    continue  # a duplicate entry of a job already run
                self._started.add(key)
                if self._pool is None:
                    self._store(_simulate_job(job))
                    continue
                self._running[self._pool.submit(_simulate_job, job)] = job
            if not self._running:
                continue
            done, _ = wait(list(self._running), return_when=FIRST_COMPLETED)
            for future in done:
                self._running.pop(future)
                self._store(future.result())

    def _store(self, result):
        self.cpu_seconds += result["wall"]
        self.results[result["key"]] = result
        tag = "FAILED " + result["error"] if "error" in result else f"MAE {result['mae']:.4f}"
        print(f"  [{len(self.results):3d}] {result['wall']:5.1f} s  {tag}  {result['key'][:110]}", flush=True)
        self._finish(result["key"])

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()


def _drive(runner: _Runner, search, on_finish, priority=0):
    """Runs a generator that yields batches of jobs and receives their results."""

    def advance(results):
        try:
            batch = search.send(results)
        except StopIteration as stop:
            on_finish(stop.value)
            return
        runner.submit_batch(batch, advance, priority)

    advance(None)


# ============================================================================ tuning
@dataclass
class Tuning:
    """One controller's free scale and the rule turning it into scenario overrides."""

    name: str
    label: str  # as printed in the report
    parameter: str  # the free scale, as printed
    rule: str  # how the gains follow from it, as printed
    lo: float
    hi: float
    nominal: float | None  # used if the target is not bracketed (None: the closer end)
    overrides: callable  # scale → list of overrides (payload added by the caller)


def _mass_diagonal(scenario) -> np.ndarray:
    from drake_aic.plants.panda import make_panda_plant

    plant = make_panda_plant(time_step=scenario.time_step)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, scenario.per_joint("initial_position"))
    return np.diag(plant.CalcMassMatrix(context)).copy()


def _joint_damping(scenario) -> np.ndarray:
    from drake_aic.plants.panda import PANDA_JOINT_NAMES, make_panda_plant

    plant = make_panda_plant(time_step=scenario.time_step)
    return np.array([plant.GetJointByName(name).default_damping() for name in PANDA_JOINT_NAMES])


def _tunings(scenario, m_diag) -> list[Tuning]:
    kappa_a = scenario.per_joint("kappa_a")
    kp_aic = kappa_a * scenario.per_joint("sigma_o_prime_inv")
    ki_aic = kappa_a * scenario.per_joint("sigma_o_inv")
    baseline_value = dict(o.split("=") for o in BASELINE).get
    base_kappa_mu = float(baseline_value("kappa_mu"))

    def baseline(x):
        return [f"kappa_mu={x!r}" if o.startswith("kappa_mu=") else o for o in BASELINE]

    def pid(c):
        return ["controller=pid", f"kp={_fmt_list(c * kp_aic)}", f"ki={_fmt_list(c * ki_aic)}", "kd=[0.0]"]

    def pd(w):
        return ["controller=pd", f"kp={_fmt_list(m_diag * w**2)}", f"kd={_fmt_list(2 * PD_ZETA * w * m_diag)}"]

    def pid3(w):
        return [
            "controller=pid",
            f"kp={_fmt_list(3 * m_diag * w**2)}",
            f"ki={_fmt_list(m_diag * w**3)}",
            f"kd={_fmt_list(3 * m_diag * w)}",
        ]

    return [
        Tuning(
            "baseline",
            "baseline AIC (Pezzato et al.)",
            "κ_μ (1/s)",
            f"its published precisions and κ_a = {baseline_value('kappa_a')}; κ_μ searched below its published "
            f"{baseline_value('kappa_mu')}",
            2.0,
            base_kappa_mu,
            None,
            baseline,
        ),
        Tuning(
            "pid",
            "Drake PidController, AIC-equivalent gains (kd = 0)",
            "gain factor c",
            "kp = c κ_a Σ_o'⁻¹, ki = c κ_a Σ_o⁻¹, kd = 0 (c = 1: the AIC's τ⁻¹ → ∞ limit)",
            0.1,
            1.0,
            1.0,
            pid,
        ),
        Tuning(
            "pd",
            "Drake PidController as PD (ki = 0)",
            "ω (rad/s)",
            f"kp = M_jj ω², kd = 2ζω M_jj, ζ = {PD_ZETA:g}, M = mass matrix at the initial pose",
            0.5,
            8.0,
            None,
            pd,
        ),
        Tuning(
            "pid3",
            "Drake PidController, full PID (our addition)",
            "ω (rad/s)",
            "kp = 3 M_jj ω², ki = M_jj ω³, kd = 3 M_jj ω (closed-loop poles of M_jj s³ + kd s² + kp s + ki at −ω)",
            0.5,
            8.0,
            None,
            pid3,
        ),
    ]


def _gain_search(tuning: Tuning, target: float, runner: _Runner, max_steps=MAX_SEARCH_STEPS):
    """Finds the scale whose no-payload MAE equals ``target`` (MAE assumed to fall as the
    scale grows): the two ends of [lo, hi], then Illinois regula falsi on
    log(MAE/target) over log(scale). Generator: yields job batches, returns a dict."""

    def job(x):
        return runner.job(tuning.overrides(x))

    def f(result):
        mae = result["mae"]
        return math.log(mae / target) if math.isfinite(mae) and mae > 0 else math.inf

    ends = yield [job(tuning.lo), job(tuning.hi)]
    evals = [(tuning.lo, ends[0]), (tuning.hi, ends[1])]
    fa, fb = f(ends[0]), f(ends[1])
    bracketed = math.isfinite(fa) and math.isfinite(fb) and fa * fb <= 0
    if bracketed:
        a, b = math.log(tuning.lo), math.log(tuning.hi)
        side = 0
        for _ in range(max_steps):
            if min(abs(math.exp(fa) - 1), abs(math.exp(fb) - 1)) <= MATCH_TOLERANCE:
                break
            x = (a * fb - b * fa) / (fb - fa)
            (result,) = yield [job(math.exp(x))]
            evals.append((math.exp(x), result))
            fx = f(result)
            if not math.isfinite(fx):
                break
            if fx * fb > 0:
                b, fb = x, fx
                if side == -1:
                    fa /= 2
                side = -1
            else:
                a, fa = x, fx
                if side == 1:
                    fb /= 2
                side = 1
    best_scale, best = min(evals, key=lambda e: abs(e[1]["mae"] / target - 1) if math.isfinite(e[1]["mae"]) else math.inf)
    achieved = bracketed and abs(best["mae"] / target - 1) <= MATCH_TOLERANCE
    if not bracketed:
        if tuning.nominal is not None:
            best_scale = tuning.nominal
            best = next((r for x, r in evals if x == tuning.nominal), best)
    return {
        "name": tuning.name,
        "scale": best_scale,
        "mae": best["mae"],
        "key": best["key"],
        "achieved": achieved,
        "bracketed": bracketed,
        "evaluations": [(x, r["mae"], r["key"]) for x, r in evals],
    }


# ============================================================================ plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_step_response(run_without, run_with, path, *, title=None):
    """The paper's Fig. 6: every joint's step response without and with updates, target dashed."""
    plt = _plt()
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_pick_and_place(run, path):
    """Pick-and-place of one run: q (and the belief μ, if any) of each joint against the
    dashed target, plus the learned τ⁻¹ and Σ_o⁻¹, Σ_o'⁻¹ when the run has a learner."""
    plt = _plt()
    d = run.data
    n = d["q"].shape[0]
    has_belief = "belief" in d
    fig, axes = plt.subplots(3, 3, figsize=(15, 10), sharex=True)
    axes = axes.ravel()
    for j in range(n):
        ax = axes[j]
        ax.plot(d["t"], d["q"][j], color="tab:blue", label="q (true)")
        if has_belief:
            ax.plot(d["t"], d["belief"][j], color="tab:orange", lw=0.9, alpha=0.8, label="belief μ")
        ax.plot(d["t"], d["target"][j], "k--", lw=1.1, label="target μ_d")
        ax.set_title(f"joint {j + 1}")
        ax.set_ylabel("position (rad)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if has_belief and "tau_inverse" in d:
        ax = axes[n]
        for j in range(n):
            ax.plot(d["t"], d["tau_inverse"][j], label=f"joint {j + 1}")
        ax.set_title("τ⁻¹")
        ax.set_ylabel("τ⁻¹ (1/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
        ax = axes[n + 1]
        p = d["sensory_precision"]
        ax.plot(d["t"], p[:n].mean(axis=0), label="Σ_o⁻¹ (mean over joints)")
        ax.plot(d["t"], p[n:].mean(axis=0), label="Σ_o'⁻¹ (mean over joints)")
        ax.set_title("sensory precisions")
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_error_traces(panels, path, *, suptitle, cols=3):
    """panels: list of (title, [(label, result, colour)]) → mean |μ_d − q| over joints vs
    time, one panel each, one legend for all (lines with the same label share it)."""
    plt = _plt()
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
    fig.tight_layout(rect=(0, 0.015 + 0.25 * math.ceil(len(handles) / ncol) / fig.get_figheight(), 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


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


# ============================================================================ reproduce
def demo_scenario(results_dir: str | None = None):
    """The README demo: the Panda pick-and-place with updates at the learning rates the
    last ``reproduce`` chose (read from ``panda_results.json`` in ``results_dir``, by
    default ``docs/results`` of this checkout). Without that file the rates are the
    sweep's starting point (the middle κ_σ, κ_τ = KAPPA_TAU_FIRST) and a note says so."""
    from drake_aic.config import load_scenario

    if results_dir is None:
        results_dir = os.path.join(os.path.dirname(__file__), "..", "..", "docs", "results")
    path = os.path.join(results_dir, RESULTS_JSON)
    try:
        with open(path) as f:
            chosen = json.load(f)["chosen_learning_rates"]
        kappa_sigma, kappa_tau = chosen["kappa_sigma"], chosen["kappa_tau"]
    except (OSError, KeyError, ValueError):
        kappa_sigma = KAPPA_SIGMA_GRID[len(KAPPA_SIGMA_GRID) // 2]
        kappa_tau = KAPPA_TAU_FIRST
        print(
            f"note: {path} not found; using the sweep's starting point κ_σ = {kappa_sigma:g}, κ_τ = {kappa_tau:g} "
            "(run `drake-aic reproduce panda` to choose them)",
            file=sys.stderr,
        )
    return load_scenario("panda", [LEARN, f"kappa_sigma={kappa_sigma!r}", f"kappa_tau={kappa_tau!r}"])


def _cases():
    """Table I/II cases: (table, label, overrides)."""
    cases = [("I", f"Σ_μ⁻¹ = {s:g} I", [f"sigma_mu_inv={s!r}"]) for s in SIGMA_MU_INV]
    cases += [("II", f"τ⁻¹ = {t:g} I", [f"tau_inv={t!r}"]) for t in TAU_INV]
    return cases


def _learn(kappa_sigma, kappa_tau):
    return [LEARN, f"kappa_sigma={kappa_sigma!r}", f"kappa_tau={kappa_tau!r}"]


def reproduce(out_dir: str, markdown_path: str, *, workers: int = 2, quick: bool = False) -> None:
    """Runs Tables I–III and Fig. 6, writes the PNGs and ``panda_results.json`` into
    ``out_dir`` and the report ``markdown_path``. ``quick`` shortens everything (a
    12 s schedule, a 2 × 1 grid, 2 search steps) to check the pipeline; its report
    says so and is not the result."""
    _write_outputs(_run_all(workers=workers, quick=quick), out_dir, markdown_path)


def _run_all(*, workers: int = 2, quick: bool = False) -> dict:
    """Every simulation of the report; returns the results and what chose them."""
    from drake_aic.config import load_scenario
    from drake_aic.targets import PANDA_GOALS

    wall_start = time.perf_counter()
    base = load_scenario("panda")
    common = ["duration=12.0"] if quick else []
    sigma_grid = KAPPA_SIGMA_GRID[1:] if quick else KAPPA_SIGMA_GRID
    tau_grid = (KAPPA_TAU_FIRST,) if quick else KAPPA_TAU_GRID
    max_steps = 2 if quick else MAX_SEARCH_STEPS
    m_diag = _mass_diagonal(base)
    tunings = _tunings(base, m_diag)
    runner = _Runner(workers)
    J = lambda overrides, keep=False: runner.job(common + list(overrides), keep)  # noqa: E731
    state: dict = {"tuning": {}}

    # -- Tables I/II without updates; the Σ_μ⁻¹ = 0.1 one is the tuned reference.
    cases = _cases()
    no_update = {label: J(ov) for _, label, ov in cases}
    reference_job = no_update[cases[0][1]]

    # -- the learning-rate sweep (its runs are the "with updates" entries), filled in two stages.
    sweep: dict = {}

    def sweep_jobs(pairs):
        for ks, kt in pairs:
            sweep.setdefault(
                (ks, kt), {label: J(ov + _learn(ks, kt), keep=(label == cases[0][1])) for _, label, ov in cases}
            )
        return [j for pair in pairs for j in sweep[pair].values()]

    def mean_mae(pair):
        return float(np.mean([runner.results[j["key"]]["mae"] for j in sweep[pair].values()]))
    fig7_goal = "target=" + _fmt_list(PANDA_GOALS[FIG7_GOAL])
    fig7 = ["task=step", f"duration={FIG7_DURATION!r}", f"sigma_mu_inv={FIG7_SIGMA_MU_INV!r}", fig7_goal]
    fig7 = [o for o in fig7 if not (quick and o.startswith("duration"))] + (["duration=3.0"] if quick else [])
    fig7_without = runner.job(fig7, keep=True)

    def payload(m):
        return [f"payload_mass={m!r}"]

    # AIC without updates, payloads: independent of everything.
    aic_payload = {m: J(payload(m)) for m in PAYLOADS}
    baseline_published = {m: J(list(BASELINE) + payload(m)) for m in (0.0,) + PAYLOADS}
    baseline_gazebo = J([o for o in BASELINE if not o.startswith("kappa_a=")] + [f"kappa_a={BASELINE_KAPPA_A_GAZEBO!r}"])

    stage_1 = [(ks, KAPPA_TAU_FIRST) for ks in sigma_grid]

    def after_stage_1(_results):
        best_sigma = min(stage_1, key=lambda pair: (mean_mae(pair), pair))[0]
        state["best_sigma_stage_1"] = best_sigma
        stage_2 = [(best_sigma, kt) for kt in tau_grid]
        runner.submit_batch(sweep_jobs(stage_2), after_sweep, priority=1)

    def after_sweep(_results):
        means = {pair: mean_mae(pair) for pair in sweep}
        chosen = min(means, key=lambda r: (means[r], r))
        state["sweep_means"] = means
        state["sweep_stage_1"] = stage_1
        state["sigma_grid"], state["tau_grid"] = tuple(sigma_grid), tuple(tau_grid)
        state["chosen"] = chosen
        state["fig7_with"] = runner.job(fig7 + _learn(*chosen), keep=True)
        state["updates_payload"] = {m: J(payload(m) + _learn(*chosen)) for m in PAYLOADS}
        for j in [state["fig7_with"], *state["updates_payload"].values()]:
            runner.submit(j, priority=1)

    def after_reference(result):
        target = result["mae"]
        state["target_mae"] = target
        for tuning in tunings:

            def finish(found, tuning=tuning):
                state["tuning"][tuning.name] = found
                jobs = {m: J(tuning.overrides(found["scale"]) + payload(m)) for m in PAYLOADS}
                found["payload_jobs"] = jobs
                for j in jobs.values():
                    runner.submit(j, priority=1)

            search = _gain_search(tuning, target, _PrefixedRunner(runner, common), max_steps=max_steps)
            _drive(runner, search, finish, priority=0)

    runner.submit(reference_job, after_reference, priority=0)
    for j in no_update.values():
        runner.submit(j, priority=2)
    runner.submit_batch(sweep_jobs(stage_1), after_stage_1, priority=1)
    for j in [fig7_without, *aic_payload.values(), *baseline_published.values(), baseline_gazebo]:
        runner.submit(j, priority=3)

    print(f"Panda experiments: {workers} worker(s)", flush=True)
    try:
        runner.run()
    finally:
        runner.close()

    return dict(
        base=base,
        m_diag=m_diag,
        cases=cases,
        no_update=no_update,
        sweep=sweep,
        state=state,
        R=runner.results,
        aic_payload=aic_payload,
        baseline_published=baseline_published,
        baseline_gazebo=baseline_gazebo,
        fig7_without=fig7_without,
        wall=time.perf_counter() - wall_start,
        cpu=runner.cpu_seconds,
        workers=workers,
        quick=quick,
    )


def _write_outputs(raw: dict, out_dir: str, markdown_path: str) -> None:
    """Figures, panda_results.json and the report from the runs of :func:`_run_all`."""
    base, m_diag, cases, no_update, sweep, state, R = (
        raw[k] for k in ("base", "m_diag", "cases", "no_update", "sweep", "state", "R")
    )
    aic_payload, baseline_published, fig7_without = raw["aic_payload"], raw["baseline_published"], raw["fig7_without"]
    tunings = _tunings(base, m_diag)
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
    _plot_error_traces(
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
    _plot_error_traces(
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


class _PrefixedRunner:
    """The search's view of the runner: every job gets the common overrides first."""

    def __init__(self, runner, prefix):
        self._runner, self._prefix = runner, list(prefix)

    def job(self, overrides, keep=False):
        return self._runner.job(self._prefix + list(overrides), keep)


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
            "label": f"baseline AIC, as published (κ_μ = {dict(o.split('=') for o in BASELINE)['kappa_mu']})",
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
    for table, label, _ in ctx["cases"]:
        key = float(label.split("=")[1].split()[0])
        paper = (PAPER_TABLE_I if table == "I" else PAPER_TABLE_II)[key]
        rows.append((table, label, paper, R[ctx["no_update"][label]["key"]], R[sweep[chosen][label]["key"]]))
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
    add("# Panda experiments: Tables I–III and Fig. 6 of Baioumy et al. (ICRA 2021), simulated in Drake\n")
    add(
        "Written entirely by `drake-aic reproduce panda --out docs/results` "
        "(`python -m drake_aic.experiments.panda --out docs/results`); every number below comes from "
        "the runs of that command, except the paper's own values, which are quoted from its Tables I–III "
        "(the paper's §VI). Do not edit by hand.\n"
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
        "(see docs/equations.md §8; no published code computes it). The column *MAE (μ)* is the paper's printed formula "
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
    for table, label, paper, r0, r1 in rows:
        add(f"| {table} | {label} | no updates | {paper[0]:.3f} | " + _result_cells(r0))
        add(f"| {table} | {label} | with updates | {paper[1]:.3f} | " + _result_cells(r1))
    add("")
    add(f"![Tracking error per case]({fig('tables_12')})\n")
    add(_prose_tables_12(ctx, rows))

    # -- Fig. 6
    add("## Fig. 6: step response at Σ_μ⁻¹ = 0.3 I\n")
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
            "As in the paper's Fig. 6, updating the hyperparameters removes most of the oscillation: the overshoot "
            f"falls from {f0['overshoot_rad']:.4f} rad to {f1['overshoot_rad']:.4f} rad"
            if less
            else "Unlike the paper's Fig. 6, updating the hyperparameters does not reduce the overshoot here "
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
    add(f"![Fig. 6]({fig('fig7')})\n")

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
    return f"{values[0]:g}" if np.all(values == values[0]) else _fmt_list(values)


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
    label = row[1]
    return float(label.split("=")[1].split()[0]) if label.startswith("τ") else float(base.per_joint("tau_inv")[0])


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
        f"Why κ_μ for the baseline: raising its κ_a from {dict(o.split('=') for o in BASELINE)['kappa_a']} to the Gazebo value {BASELINE_KAPPA_A_GAZEBO:g} changes its "
        f"no-payload MAE from {pub['mae']:.4f} to {g['mae']:.4f} rad"
        + (
            ", so κ_a hardly sets its speed; κ_μ, the rate at which the belief moves, does. "
            if small
            else f" ({100 * (g['mae'] / pub['mae'] - 1):+.0f} %). "
        )
        + f"As published (κ_μ = {dict(o.split('=') for o in BASELINE)['kappa_mu']}) the baseline is "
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


# ============================================================================ main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/results", help="folder for the figures and panda_results.json")
    parser.add_argument("--markdown", help="report path (default: results.md beside --out)")
    parser.add_argument("--workers", type=int, default=2, help="simulation processes (default 2)")
    parser.add_argument("--quick", action="store_true", help="shortened runs to check the pipeline (not the results)")
    args = parser.parse_args(argv)
    markdown = args.markdown or os.path.join(os.path.dirname(os.path.abspath(args.out)), "results.md")
    # Through the importable module, so worker processes unpickle the same functions.
    from drake_aic.experiments import panda

    panda.reproduce(args.out, markdown, workers=args.workers, quick=args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
