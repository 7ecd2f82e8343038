"""The paper's Panda experiments (Baioumy et al. 2021, §VI): Tables I–III and Fig. 6 as runs.

``drake-aic reproduce panda --out docs/results`` runs every experiment of the shipped
plan ``drake_aic/experiments/plans/panda.yaml`` from the shipped scenario
``drake_aic/scenarios/panda.yaml`` (the paper's "optimally tuned" AIC on the
baseline's 30 s pick-and-place) on the sweep runner (:mod:`drake_aic.runs.sweep`), then
:mod:`drake_aic.experiments.panda_report` writes the PNGs, ``panda_results.json`` and
``docs/results.md``. The plan holds every number typed in: the paper's table values,
the cases, the candidate learning rates, the baseline's published settings, the search
ranges, and what the last full run chose (used by ``demo`` and the benchmark).

What is run (all on the same Panda plant and diagram builder):

* **AIC, no updates** (``learn: []``) and **AIC with updates** of τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹
  (``learn: [tau, sensory_precision]``, the paper's method) for the Table I (Σ_μ⁻¹) and
  Table II (τ⁻¹) cases. The learning rates κ_σ, κ_τ are chosen by a sweep with the rule
  *lowest mean MAE over the five Table I/II cases*, one coordinate at a time: κ_σ over
  its grid at κ_τ = ``kappa_tau_first``, then κ_τ over its grid at the best κ_σ; the
  sweep's runs at the chosen rates are the "with updates" entries of Tables I and II.
* **Baseline AIC** of Pezzato et al. (plan ``baseline``): τ⁻¹ = 1, F without the log-det
  terms, no learning, its own precisions.
* **Drake's PidController**: ``controller: pid`` with the AIC's equivalent gains
  (kp = κ_a Σ_o'⁻¹, ki = κ_a Σ_o⁻¹, kd = 0), ``controller: pd`` with kp = M_jj ω²,
  kd = 2ζω M_jj (M the mass matrix at the initial pose), and, as our addition because
  the kd = 0 PID cannot be stabilised on this arm, a full PID with all three
  closed-loop poles of M_jj s³ + kd s² + kp s + ki at −ω.
* **Drake's InverseDynamicsController** (``controller: inverse_dynamics``, computed
  torque on the payload-free model) with the full PID's rule in accelerations:
  kp = 3ω², ki = ω³, kd = 3ω.
* The **u-AIC** (``controller: uaic``, its published ``franka_dev`` estimator, the PID
  gains scaled) and the **MRAC** baseline of Pezzato et al. (``controller: mrac``, every
  gain of its ``franka`` preset scaled), in Table III only (Tables I–II vary the AIC's
  own Σ_μ⁻¹ and τ⁻¹, which these controllers do not have).
* Table III, "all controllers tuned to perform alike with no payload": each
  controller's one free scale is found by :func:`gain_search` so that its no-payload
  pick-and-place MAE equals the AIC-without-updates one within ``match_tolerance``.

The searches and the learning-rate stages are plain functions that block on the
runner's futures; they run in threads of this process so that they and the
independent runs share the workers (the searches' runs have priority).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from drake_aic.experiments.plans import load_plan
from drake_aic.mrac.adaptation import GAIN_FIELDS as MRAC_GAIN_FIELDS

PLAN = load_plan("panda")
# The paper's real-robot MAE (rad): case → (no updates, with updates).
PAPER_TABLE_I, PAPER_TABLE_II, PAPER_TABLE_III = (
    {c: tuple(p) for c, p in zip(PLAN[t]["cases"], PLAN[t]["paper"])} for t in ("table_I", "table_II", "table_III")
)
PAYLOADS = tuple(PAPER_TABLE_III)
BASELINE = PLAN["baseline"]
BASELINE_KAPPA_A_GAZEBO = PLAN["baseline_kappa_a_gazebo"]
PD_ZETA = PLAN["pd_zeta"]
MATCH_TOLERANCE = PLAN["match_tolerance"]
MAX_SEARCH_STEPS = PLAN["max_search_steps"]
FIG7_SIGMA_MU_INV, FIG7_GOAL, FIG7_DURATION = (PLAN["fig7"][k] for k in ("sigma_mu_inv", "goal", "duration"))
DECIMATE = 10  # error traces kept for the figures: every 10th control step
RESULTS_JSON = "panda_results.json"


# ============================================================================ one run
def _measure(run) -> dict:
    """The figures of one run that the report uses beyond the summary (all on the true q)."""
    d = run.data
    n = run.scenario.num_joints
    err = np.abs(d["target"] - d["q"])
    out = {"mae_joint": err.mean(axis=1).tolist()}
    out["max_abs_actuation"] = np.abs(d["actuation"]).max(axis=1).tolist()
    out["max_abs_torque_command"] = np.abs(d["torque_command"]).max(axis=1).tolist()
    if "tau_inverse" in d:  # the AIC: the paper's printed formula, |μ_d − μ| on the belief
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
_SUMMARY = ("mae", "overshoot", "overshoot_rad", "settling_time", "final_error", "clipped_steps", "torque_finite",
            "effort_limited_steps", "rate_limited_steps")


class Jobs:
    """The experiment's view of a :class:`~drake_aic.runs.sweep.Runner`: ``job(changes)`` is a
    typed scenario (plan base + common changes + ``changes``), ``run(jobs)`` blocks until
    their results (dicts of metrics, ``error`` if the run failed) are in ``results``."""

    def __init__(self, runner, base, common: dict, store: str | None = None):
        self.runner, self.base, self.common = runner, base, dict(common)
        self.results: dict = {}
        self._lock = threading.Lock()
        self.store = RunStore(store) if store else None
        self._reused: set = set()  # keys of the results read back from the store instead of simulated

    def job(self, changes: dict, keep: bool = False, *, common: bool = True) -> dict:
        from drake_aic.config import apply
        from drake_aic.runs.sweep import run_id

        changes = {**(self.common if common else {}), **changes}
        scenario = apply(self.base, changes)
        return {"key": f"{run_id(scenario)}{'-keep' if keep else ''}", "scenario": scenario, "changes": changes,
                "keep": keep}

    def submit(self, jobs, priority: int = 1):
        return [self.runner.submit(j["scenario"], keep=_KEEP if j["keep"] else None, measure=_measure,
                                   priority=-priority) for j in jobs]

    def run(self, jobs, priority: int = 1) -> list[dict]:
        jobs = list(jobs)
        todo = [j for j in jobs if j["key"] not in self.results]
        if self.store is not None:
            for j in list(todo):
                row = self.store.load(j)
                if row is not None:
                    with self._lock:
                        self._reused.add(j["key"])
                    self._store(j, row)
                    todo.remove(j)
        for j, f in zip(todo, self.submit(todo, priority)):
            row = f.result()
            if self.store is not None:
                self.store.save(j, row)
            self._store(j, row)
        return [self.results[j["key"]] for j in jobs]

    def _store(self, job, row) -> dict:
        from drake_aic.runs.simulate import Run

        with self._lock:
            if job["key"] in self.results:
                return self.results[job["key"]]
            result = {"key": job["key"], "changes": job["changes"], "wall": row["wall_time"]}
            if row["status"] == "error":
                result.update(error=row["message"], mae=math.inf)
            else:
                result.update({k: row["metrics"][k] for k in _SUMMARY})
                result.update({k: v for k, v in row["metrics"].items() if k not in row["summary"]})
            if job["keep"] and row["data"] is not None:
                result["run"] = Run(scenario=job["scenario"], data=row["data"], summary=row["summary"])
            self.results[job["key"]] = result
            tag = "FAILED " + result["error"] if "error" in result else f"MAE {result['mae']:.4f}"
            print(f"  [{len(self.results):3d}] {result['wall']:5.1f} s  {tag}  {_label(job['changes'])[:110]}", flush=True)
            return result

    @property
    def reused(self) -> int:
        return len(self._reused)

    @property
    def cpu_seconds(self) -> float:
        return sum(r["wall"] for r in self.results.values())


class RunStore:
    """The runs of an earlier, interrupted or finished ``reproduce panda`` in ``folder``, read
    back instead of simulated again (:class:`drake_aic.runs.store.RunStore`, stamped with the
    package's source digest): ``<key>.json`` (the worker's row without its arrays) and, for a
    kept run, ``<key>.npz``. The key is :func:`~drake_aic.runs.sweep.run_id` (``-keep`` for a
    kept run)."""

    def __init__(self, folder: str):
        from drake_aic.runs.store import RunStore as Store

        self._store = Store(folder, code_stamp=True, required=("status", "message", "wall_time", "metrics"))
        self.folder, self.code = folder, self._store.code

    def save(self, job, row: dict) -> None:
        keep = job["keep"] and row.get("data") is not None
        self._store.put(job["key"], {k: v for k, v in row.items() if k != "data"}, row["data"] if keep else None)

    def load(self, job) -> dict | None:
        row = self._store.get(job["key"])
        if row is None:
            return None
        row["data"] = None
        if job["keep"] and row["status"] != "error":
            kept = self._store.get(job["key"], arrays=True)
            if kept is None:
                return None
            row["data"] = kept["data"]
        return row


def _label(changes: dict) -> str:
    return ", ".join(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}" for k, v in changes.items()
                     if not isinstance(v, list) or len(v) <= 2) or "the plan's base scenario"


# ============================================================================ tuning
@dataclass
class Tuning:
    """One controller's free scale and the rule turning it into typed scenario changes."""

    name: str
    label: str  # as printed in the report
    parameter: str  # the free scale, as printed
    rule: str  # how the gains follow from it, as printed
    lo: float
    hi: float
    nominal: float | None  # used if the target is not bracketed (None: the closer end)
    changes: Callable[[float], dict]  # scale → scenario changes (payload added by the caller)


def _mass_diagonal(scenario) -> np.ndarray:
    from drake_aic.plants.panda import make_panda_plant

    plant = make_panda_plant(time_step=scenario.run.time_step)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, scenario.per_joint("robot.initial_position"))
    return np.diag(plant.CalcMassMatrix(context)).copy()


def _joint_damping(scenario) -> np.ndarray:
    from drake_aic.plants.panda import PANDA_JOINT_NAMES, make_panda_plant

    plant = make_panda_plant(time_step=scenario.run.time_step)
    return np.array([plant.GetJointByName(name).default_damping() for name in PANDA_JOINT_NAMES])


def _floats(values) -> list:
    return [float(v) for v in values]


def tunings(scenario, m_diag) -> list[Tuning]:
    """The Table III controllers with a free scale (plan ``search``)."""
    kappa_a = scenario.per_joint("aic.kappa_a")
    kp_aic = kappa_a * scenario.per_joint("aic.sigma_o_prime_inv")
    ki_aic = kappa_a * scenario.per_joint("aic.sigma_o_inv")
    search = PLAN["search"]

    def rng(name):
        s = search[name]
        return float(s["lo"]), float(s.get("hi", BASELINE["aic.kappa_mu"])), s.get("nominal")

    uaic, mrac = scenario.uaic.resolved(), scenario.mrac.resolved()

    def scaled(group, params, names, c):
        return {f"{group}.{name}": _floats(c * np.asarray(getattr(params, name), float)) for name in names}

    mrac_gains = [name for name in MRAC_GAIN_FIELDS if name not in ("omega", "zeta", "l1", "l2")]
    return [
        Tuning("baseline", "baseline AIC (Pezzato et al.)", "κ_μ (1/s)",
               f"its published precisions and κ_a = {BASELINE['aic.kappa_a']:g}; κ_μ searched below its published "
               f"{BASELINE['aic.kappa_mu']:g}",
               *rng("baseline"), lambda x: {**BASELINE, "aic.kappa_mu": x}),
        Tuning("pid", "Drake PidController, AIC-equivalent gains (kd = 0)", "gain factor c",
               "kp = c κ_a Σ_o'⁻¹, ki = c κ_a Σ_o⁻¹, kd = 0 (c = 1: the AIC's τ⁻¹ → ∞ limit)",
               *rng("pid"), lambda c: {"controller": "pid", "gains.kp": _floats(c * kp_aic),
                                       "gains.ki": _floats(c * ki_aic), "gains.kd": [0.0]}),
        Tuning("pd", "Drake PidController as PD (ki = 0)", "ω (rad/s)",
               f"kp = M_jj ω², kd = 2ζω M_jj, ζ = {PD_ZETA:g}, M = mass matrix at the initial pose",
               *rng("pd"), lambda w: {"controller": "pd", "gains.kp": _floats(m_diag * w**2),
                                      "gains.kd": _floats(2 * PD_ZETA * w * m_diag)}),
        Tuning("pid3", "Drake PidController, full PID (our addition)", "ω (rad/s)",
               "kp = 3 M_jj ω², ki = M_jj ω³, kd = 3 M_jj ω (closed-loop poles of M_jj s³ + kd s² + kp s + ki at −ω)",
               *rng("pid3"), lambda w: {"controller": "pid", "gains.kp": _floats(3 * m_diag * w**2),
                                        "gains.ki": _floats(m_diag * w**3), "gains.kd": _floats(3 * m_diag * w)}),
        Tuning("idc", "Drake InverseDynamicsController (computed torque)", "ω (rad/s)",
               "kp = 3ω², ki = ω³, kd = 3ω (accelerations: the full PID's rule with M = I, since computed torque "
               "multiplies by M(q)), on the payload-free model",
               *rng("idc"), lambda w: {"controller": "inverse_dynamics", "gains.kp": [float(3 * w**2)],
                                       "gains.ki": [float(w**3)], "gains.kd": [float(3 * w)]}),
        Tuning("uaic", f"u-AIC (Baioumy et al.), preset {uaic.preset}", "gain factor c",
               f"K_p = c·{_g(uaic.kp)}, K_d = c·{_g(uaic.kd)}, K_i = c·{_g(uaic.ki)} (c = 1: the published "
               "gains; its estimator as published)",
               *rng("uaic"), lambda c: {"controller": "uaic", **scaled("uaic", uaic, ("kp", "kd", "ki"), c)}),
        Tuning("mrac", f"MRAC (Pezzato et al.), preset {mrac.preset}", "gain factor c",
               "α1, α2 and every adaptation gain e01 … f12 × c (c = 1: the published gains; ω, ζ as published)",
               *rng("mrac"), lambda c: {"controller": "mrac", **scaled("mrac", mrac, mrac_gains, c)}),
    ]


def _g(values) -> str:
    """A per-joint list as printed: one number, or the list."""
    values = [float(v) for v in values]
    return f"{values[0]:g}" if len(set(values)) == 1 else "(" + ", ".join(f"{v:g}" for v in values) + ")"


def gain_search(evaluate, lo: float, hi: float, target: float, *, nominal=None, max_steps=MAX_SEARCH_STEPS,
                tolerance=MATCH_TOLERANCE) -> dict:
    """The scale whose MAE equals ``target`` (MAE assumed to fall as the scale grows):
    the two ends of [lo, hi], then Illinois regula falsi on log(MAE/target) over
    log(scale). ``evaluate(scales)`` returns their results (dicts with ``mae``)."""

    def f(result):
        mae = result["mae"]
        return math.log(mae / target) if math.isfinite(mae) and mae > 0 else math.inf

    ends = evaluate([lo, hi])
    evals = [(lo, ends[0]), (hi, ends[1])]
    fa, fb = f(ends[0]), f(ends[1])
    bracketed = math.isfinite(fa) and math.isfinite(fb) and fa * fb <= 0
    if bracketed:
        a, b = math.log(lo), math.log(hi)
        side = 0
        for _ in range(max_steps):
            if min(abs(math.exp(fa) - 1), abs(math.exp(fb) - 1)) <= tolerance:
                break
            x = (a * fb - b * fa) / (fb - fa)
            (result,) = evaluate([math.exp(x)])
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
    achieved = bracketed and abs(best["mae"] / target - 1) <= tolerance
    if not bracketed and nominal is not None:
        best_scale = nominal
        best = next((r for x, r in evals if x == nominal), best)
    return {"scale": best_scale, "mae": best["mae"], "key": best["key"], "achieved": achieved,
            "bracketed": bracketed, "evaluations": [(x, r["mae"], r["key"]) for x, r in evals]}


# ============================================================================ scenarios
def updates(kappa_sigma: float, kappa_tau: float) -> dict:
    """The paper's method at the given learning rates (typed scenario changes)."""
    return {**PLAN["updates"], "learning.kappa_sigma": float(kappa_sigma), "learning.kappa_tau": float(kappa_tau)}


def demo_scenario():
    """The README demo: the Panda pick-and-place with updates at the learning rates the
    last full ``reproduce`` chose (the plan's ``chosen``)."""
    from drake_aic.config import load_scenario
    from drake_aic.config import apply

    chosen = PLAN["chosen"]
    return apply(load_scenario("panda"), updates(chosen["kappa_sigma"], chosen["kappa_tau"]))


def tuned_scenario(name: str):
    """Table III's controller ``name`` (baseline, pid, pd, pid3, idc) at the scale the last full
    ``reproduce`` tuned (the plan's ``tuned_scales``), no payload."""
    from drake_aic.config import load_scenario
    from drake_aic.config import apply

    base = load_scenario("panda")
    tuning = {t.name: t for t in tunings(base, _mass_diagonal(base))}
    if name not in tuning:
        raise ValueError(f"tuned controller: '{name}' is unknown; allowed: {list(tuning)}")
    return apply(base, tuning[name].changes(PLAN["tuned_scales"][name]))


def _cases():
    """Table I/II cases: (table, label, changes)."""
    cases = [("I", f"Σ_μ⁻¹ = {s:g} I", {"aic.sigma_mu_inv": s}) for s in PAPER_TABLE_I]
    cases += [("II", f"τ⁻¹ = {t:g} I", {"aic.tau_inv": t}) for t in PAPER_TABLE_II]
    return cases


def run_all(*, workers: int | None = None, scheduler: str | None = None, quick: bool = False,
            store: str | None = None) -> dict:
    """Every simulation of the report; returns the results and what chose them. ``store``: a
    folder that keeps every run as it finishes (:class:`RunStore`), so that a stopped or
    repeated ``reproduce`` simulates only what it does not hold."""
    from drake_aic.config import load_scenario
    from drake_aic.runs.sweep import Runner
    from drake_aic.runs.targets import PANDA_GOALS

    wall_start = time.perf_counter()
    q = PLAN["quick"] if quick else {}
    base = load_scenario("panda")
    sigma_grid = tuple(q.get("kappa_sigma_grid", PLAN["kappa_sigma_grid"]))
    tau_grid = tuple(q.get("kappa_tau_grid", PLAN["kappa_tau_grid"]))
    kappa_tau_first = PLAN["kappa_tau_first"]
    max_steps = q.get("max_search_steps", MAX_SEARCH_STEPS)
    m_diag = _mass_diagonal(base)
    all_tunings = tunings(base, m_diag)
    state: dict = {"tuning": {}}
    cases = _cases()

    with Runner(scheduler, workers) as runner:
        jobs = Jobs(runner, base, {"run.duration": q["duration"]} if quick else {}, store=store)
        J = jobs.job
        print(f"Panda experiments on {runner.address}", flush=True)

        def payload(m):
            return {"robot.payload_mass": m}

        no_update = {label: J(changes) for _, label, changes in cases}
        reference_job = no_update[cases[0][1]]
        sweep: dict = {}

        def sweep_jobs(pairs):
            for ks, kt in pairs:
                sweep.setdefault((ks, kt), {label: J({**changes, **updates(ks, kt)}, keep=(label == cases[0][1]))
                                            for _, label, changes in cases})
            return [j for pair in pairs for j in sweep[pair].values()]

        fig7 = {"task.kind": "step", "run.duration": q.get("fig7_duration", FIG7_DURATION),
                "aic.sigma_mu_inv": FIG7_SIGMA_MU_INV, "task.target": _floats(PANDA_GOALS[FIG7_GOAL])}
        fig7_without = J(fig7, keep=True, common=False)
        aic_payload = {m: J(payload(m)) for m in PAYLOADS}
        baseline_published = {m: J({**BASELINE, **payload(m)}) for m in (0.0,) + PAYLOADS}
        baseline_gazebo = J({**BASELINE, "aic.kappa_a": BASELINE_KAPPA_A_GAZEBO})
        stage_1 = [(ks, kappa_tau_first) for ks in sigma_grid]

        def learning_rates():
            def mean_mae(pair):
                return float(np.mean([jobs.results[j["key"]]["mae"] for j in sweep[pair].values()]))

            jobs.run(sweep_jobs(stage_1), priority=1)
            best_sigma = min(stage_1, key=lambda pair: (mean_mae(pair), pair))[0]
            jobs.run(sweep_jobs([(best_sigma, kt) for kt in tau_grid]), priority=1)
            means = {pair: mean_mae(pair) for pair in sweep}
            chosen = min(means, key=lambda r: (means[r], r))
            state.update(best_sigma_stage_1=best_sigma, sweep_means=means, sweep_stage_1=stage_1,
                         sigma_grid=sigma_grid, tau_grid=tau_grid, chosen=chosen)
            state["fig7_with"] = J({**fig7, **updates(*chosen)}, keep=True, common=False)
            state["updates_payload"] = {m: J({**payload(m), **updates(*chosen)}) for m in PAYLOADS}
            jobs.run([state["fig7_with"], *state["updates_payload"].values()], priority=1)

        def tune(tuning, target):
            def evaluate(scales):
                return jobs.run([J(tuning.changes(x)) for x in scales], priority=0)

            found = gain_search(evaluate, tuning.lo, tuning.hi, target, nominal=tuning.nominal, max_steps=max_steps)
            found["name"] = tuning.name
            found["payload_jobs"] = {m: J({**tuning.changes(found["scale"]), **payload(m)}) for m in PAYLOADS}
            state["tuning"][tuning.name] = found
            jobs.run(found["payload_jobs"].values(), priority=1)

        def table_iii():
            (reference,) = jobs.run([reference_job], priority=0)
            state["target_mae"] = reference["mae"]
            _in_threads([lambda t=t: tune(t, reference["mae"]) for t in all_tunings])

        independent = [*no_update.values(), fig7_without, *aic_payload.values(), *baseline_published.values(),
                       baseline_gazebo]
        _in_threads([learning_rates, table_iii, lambda: jobs.run(independent, priority=3)])
        workers = len(runner.client.scheduler_info().get("workers", {}))

    return dict(base=base, m_diag=m_diag, cases=cases, no_update=no_update, sweep=sweep, state=state,
                R=jobs.results, aic_payload=aic_payload, baseline_published=baseline_published,
                baseline_gazebo=baseline_gazebo, fig7_without=fig7_without, wall=time.perf_counter() - wall_start,
                cpu=jobs.cpu_seconds, workers=workers, quick=quick, tunings=all_tunings, reused=jobs.reused)


def _in_threads(functions) -> None:
    """Runs the functions concurrently (each blocks on the runner's futures); re-raises the first error."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(len(functions)) as pool:
        for future in [pool.submit(f) for f in functions]:
            future.result()
