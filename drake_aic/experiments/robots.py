"""The AIC on every shipped arm: do the Panda's gains transfer? ``drake-aic reproduce robots``.

The plan ``drake_aic/experiments/plans/robots.yaml`` names the arms (each a shipped
scenario of the generic arm plant, :mod:`drake_aic.plants.arm`, starting at the Panda's
gains), a step and a two-goal schedule per arm, and one free scale per controller:

* **AIC, Panda's gains**: the arm's scenario as shipped (c = 1), the reference row;
* **AIC, no learning**: κ_a = c × the Panda's κ_a (the one gain that meets the arm's
  inertia; the belief's κ_μ, Σ_μ⁻¹, τ⁻¹ and the precisions stay the Panda's);
* **AIC, learning** τ⁻¹, Σ_o⁻¹ and Σ_o'⁻¹ at the rates ``reproduce panda`` chose, the same c;
* **u-AIC** and **MRAC** (``controller: uaic``, ``mrac``): every gain of the published
  preset × c, as in Table III of ``reproduce panda``;
* **Drake's PidController**, kp = 3 M_jj ω², ki = M_jj ω³, kd = 3 M_jj ω (all three poles
  of M_jj s³ + kd s² + kp s + ki at −ω, M the arm's mass matrix at its home pose);
* **Drake's InverseDynamicsController**, kp = 3ω², ki = ω³, kd = 3ω (accelerations).

Each scale is found by :func:`drake_aic.experiments.panda.gain_search` so that the step's
MAE equals the plan's ``target_ratio`` × the step's mean initial error; each controller
then runs the two-goal schedule at the scale it found. Every run goes to the sweep runner
(:class:`~drake_aic.runs.sweep.Runner`) through :class:`Store`, which writes each run's
numbers to ``<out>/runs/<id>.json`` as it finishes: a study stopped and started again runs
only what is missing. The AIC, u-AIC and MRAC rows also get the spectral radius of the closed loop at
their goals (the MRAC's with its adaptation frozen) (:func:`drake_aic.analysis.stability.linearize_scenario`; Drake's PID and
computed-torque loops have continuous state, outside that analysis).
The screenshots (one per arm, :func:`screenshot`) and the linearizations are made in this
process while the workers run the searches; :mod:`drake_aic.experiments.robots_report` writes the report.
"""

import math
import os
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from drake_aic.experiments.plans import load_plan

PLAN = load_plan("robots")
CONTROLLERS = ("panda_gains", "aic", "aic_learn", "uaic", "mrac", "pid", "idc")
LABELS = {
    "panda_gains": "AIC, the Panda's gains",
    "aic": "AIC, no learning",
    "aic_learn": "AIC, learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹",
    "uaic": "u-AIC (Baioumy et al.)",
    "mrac": "MRAC (Pezzato et al.)",
    "pid": "Drake PidController",
    "idc": "Drake InverseDynamicsController",
}
SUMMARY = ("mae", "settling_time", "effort_limited_steps", "rate_limited_steps", "clipped_steps", "final_error")


def measure(run) -> dict:
    """The mean absolute error over the joints against time, every ``decimate``-th step (the figures)."""
    d, k = run.data, int(PLAN["decimate"])
    err = np.abs(d["target"] - d["q"]).mean(axis=0)
    return {"t_trace": d["t"][::k].tolist(), "err_trace": err[::k].tolist()}


# ---------------------------------------------------------------------------- the runs
class Store:
    """Runs scenarios on a :class:`~drake_aic.runs.sweep.Runner`, each one once: its row is
    kept in ``folder/<run id>.json`` (:class:`drake_aic.runs.store.RunStore`, written
    atomically as it finishes; a row that cannot be read back is run again) and read back
    instead of running again."""

    def __init__(self, runner, folder: str):
        from drake_aic.runs.store import RunStore

        self.runner, self.folder = runner, folder
        self._store = RunStore(folder, required=("id", "status", "message", "wall_time", "metrics"))
        self._lock = threading.Lock()
        self._seen: set = set()
        self.ran = self.reused = 0  # runs simulated now; runs an earlier start of the study left in the folder
        self.cpu = 0.0

    def run(self, scenarios, priority: int = 0) -> list[dict]:
        """The rows (``id``, ``status``, ``message``, ``metrics``, ``wall_time``) of ``scenarios``, in order."""
        from drake_aic.runs.sweep import run_id

        keys = [run_id(s) for s in scenarios]
        rows, todo = {}, {}
        for key, s in zip(keys, scenarios):
            if key in rows or key in todo:
                continue
            row = self._store.get(key)
            if row is not None:
                rows[key] = row
                with self._lock:
                    if key in self._store.earlier and key not in self._seen:
                        self.reused += 1
                    self._seen.add(key)
            else:
                todo[key] = s
        futures = [(key, self.runner.submit(s, measure=measure, priority=priority)) for key, s in todo.items()]
        for key, future in futures:
            row = future.result()
            record = {k: row[k] for k in ("id", "status", "message", "wall_time", "metrics")}
            self._store.put(key, record)
            with self._lock:
                if key not in self._seen:
                    self.ran += 1
                    self.cpu += row["wall_time"]
                self._seen.add(key)
            rows[key] = record
        return [rows[key] for key in keys]


def _mae(row) -> float:
    return row["metrics"].get("mae", math.inf) if row["status"] == "complete" else math.inf


# ---------------------------------------------------------------------------- controllers
@dataclass(frozen=True)
class Tuning:
    """One controller's free scale and the rule turning it into typed scenario changes."""

    name: str
    parameter: str  # the free scale, as printed
    rule: str  # how the gains follow from it, as printed
    lo: float
    hi: float
    changes: Callable[[float], dict]


def mass_diagonal(scenario) -> np.ndarray:
    """The diagonal of the arm's mass matrix at its initial pose (kg·m²)."""
    from drake_aic.plants.arm import make_arm_plant

    plant = make_arm_plant(scenario.robot.arm, time_step=scenario.run.time_step)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, scenario.per_joint("robot.initial_position"))
    return np.diag(plant.CalcMassMatrix(context)).copy()


def learning_changes() -> dict:
    """The paper's updates at the learning rates ``reproduce panda`` chose (plans/panda.yaml)."""
    from drake_aic.experiments import panda

    chosen = panda.PLAN["chosen"]
    return panda.updates(chosen["kappa_sigma"], chosen["kappa_tau"])


def tunings(base, m_diag) -> dict:
    """The searched controllers of one arm, by name."""
    kappa_a = base.per_joint("aic.kappa_a")
    search = PLAN["search"]

    def floats(v):
        return [float(x) for x in v]

    from drake_aic.experiments.panda import MRAC_GAIN_FIELDS, _g

    uaic, mrac = base.uaic.resolved(), base.mrac.resolved()
    mrac_gains = [name for name in MRAC_GAIN_FIELDS if name not in ("omega", "zeta", "l1", "l2")]

    def scaled(group, params, names, c):
        def gain(name):
            values = np.asarray(getattr(params, name), float)
            if group == "mrac" and values.size not in (1, base.num_joints):  # the Panda's per-joint gains
                values = np.median(values, keepdims=True)
            return floats(c * values)

        return {f"{group}.{name}": gain(name) for name in names}

    rules = {
        "aic": ("c", "κ_a = c × the Panda's κ_a; the belief's gains and the precisions the Panda's",
                lambda c: {"aic.kappa_a": floats(c * kappa_a)}),
        "aic_learn": ("c", "as the AIC without learning, learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹",
                      lambda c: {"aic.kappa_a": floats(c * kappa_a), **learning_changes()}),
        "uaic": ("c", f"K_p = c·{_g(uaic.kp)}, K_d = c·{_g(uaic.kd)}, K_i = c·{_g(uaic.ki)}, the published "
                 f"preset {uaic.preset} (its estimator as published)",
                 lambda c: {"controller": "uaic", **scaled("uaic", uaic, ("kp", "kd", "ki"), c)}),
        "mrac": ("c", f"α1, α2 and every adaptation gain × c, the published preset {mrac.preset} (ω, ζ as published; "
                 f"on an arm without 7 joints each gain is the median of the preset's 7)",
                 lambda c: {"controller": "mrac", **scaled("mrac", mrac, mrac_gains, c)}),
        "pid": ("ω (rad/s)", "kp = 3 M_jj ω², ki = M_jj ω³, kd = 3 M_jj ω (M at the home pose)",
                lambda w: {"controller": "pid", "gains.kp": floats(3 * m_diag * w**2),
                           "gains.ki": floats(m_diag * w**3), "gains.kd": floats(3 * m_diag * w)}),
        "idc": ("ω (rad/s)", "kp = 3ω², ki = ω³, kd = 3ω (accelerations), on the payload-free model",
                lambda w: {"controller": "inverse_dynamics", "gains.kp": [float(3 * w**2)],
                           "gains.ki": [float(w**3)], "gains.kd": [float(3 * w)]}),
    }
    return {name: Tuning(name, p, rule, float(search[name]["lo"]), float(search[name]["hi"]), f)
            for name, (p, rule, f) in rules.items()}


def tasks(base, arm: str, quick: bool) -> dict:
    """The step and the two-goal schedule of ``arm`` as typed changes of its scenario."""
    q = PLAN["quick"] if quick else {}
    spec = PLAN["arms"][arm]
    goals = {name: [float(v) for v in np.broadcast_to(base.robot.arm.goals[name], (base.num_joints,))]
             for name in spec["schedule"]}
    target = [float(v) for v in np.broadcast_to(base.robot.arm.goals[spec["step"]], (base.num_joints,))]
    step = {"task.kind": "step", "task.target": target,
            "run.duration": float(q.get("step_duration", PLAN["step_duration"]))}
    schedule = {"task.kind": "goals", "robot.arm.goals": goals,
                "run.duration": float(q.get("schedule_duration", PLAN["schedule_duration"]))}
    return {"step": step, "schedule": schedule}


# ---------------------------------------------------------------------------- the study
def run_all(out_dir: str, *, workers=None, scheduler=None, quick: bool = False) -> dict:
    """Every run of the study; returns, per arm, its target, searches, rows, spectral radii and
    (unless quick) its screenshot."""
    from drake_aic.config import load_scenario
    from drake_aic.experiments.panda import _in_threads, gain_search
    from drake_aic.config import apply
    from drake_aic.runs.sweep import Runner

    start = time.perf_counter()
    q = PLAN["quick"] if quick else {}
    arms = list(q.get("arms", PLAN["arms"]))
    max_steps = int(q.get("max_search_steps", PLAN["max_search_steps"]))
    tolerance = float(PLAN["match_tolerance"])
    screenshots = not quick or bool(q.get("screenshots", False))
    study: dict = {}
    with Runner(scheduler, workers) as runner:
        store = Store(runner, os.path.join(out_dir, "runs"))
        print(f"robots study on {runner.address}: {', '.join(arms)}", flush=True)

        def one_arm(arm):
            base = load_scenario(arm)
            t = tasks(base, arm, quick)
            step, schedule = apply(base, t["step"]), apply(base, t["schedule"])
            e0 = float(np.mean(np.abs(step.per_joint("task.target") - step.per_joint("robot.initial_position"))))
            target = float(PLAN["target_ratio"]) * e0
            m_diag = mass_diagonal(base)
            found = {}

            def search(name, tuning):
                def evaluate(scales):
                    rows = store.run([apply(step, tuning.changes(x)) for x in scales], priority=1)
                    return [{"mae": _mae(r), "key": r["id"]} for r in rows]

                found[name] = gain_search(evaluate, tuning.lo, tuning.hi, target, max_steps=max_steps,
                                          tolerance=tolerance)

            all_tunings = tunings(base, m_diag)
            reference = store.run([step, schedule], priority=2)
            if screenshots:  # drawn in this process while the workers run the searches
                shots[arm] = screenshot(step, arm, out_dir)
            _in_threads([lambda n=n, tu=tu: search(n, tu) for n, tu in all_tunings.items()])
            scenarios = {"panda_gains": {"step": step, "schedule": schedule}}
            for name, tu in all_tunings.items():
                changes = tu.changes(found[name]["scale"])
                scenarios[name] = {"step": apply(step, changes), "schedule": apply(schedule, changes)}
            rows = {"panda_gains": dict(zip(("step", "schedule"), reference))}
            for name in all_tunings:
                rows[name] = dict(zip(("step", "schedule"), store.run(
                    [scenarios[name]["step"], scenarios[name]["schedule"]], priority=1)))
            study[arm] = dict(base=base, e0=e0, target=target, m_diag=m_diag.tolist(), found=found,
                              tunings=all_tunings, scenarios=scenarios, rows=rows,
                              radius=spectral_radii(scenarios))  # while the workers run the other arms

        shots: dict = {}
        _in_threads([lambda a=a: one_arm(a) for a in arms])
        workers_used = len(runner.client.scheduler_info().get("workers", {}))
    return dict(arms=arms, study=study, quick=quick, ran=store.ran, reused=store.reused, cpu=store.cpu,
                workers=workers_used, wall=time.perf_counter() - start, shots=shots)


def screenshot(scenario, arm: str, out_dir: str) -> str:
    """The last frame of ``scenario`` cut to ``screenshot_duration``, drawn by Meshcat with the
    belief and goal ghosts, as ``<out_dir>/<arm>.png`` (headless Chromium,
    :func:`drake_aic.viewer.browser.screenshot`); returns the file name."""
    from drake_aic.runs.outputs import write_atomic
    from drake_aic.runs.simulate import simulate_watched
    from drake_aic.runs.sweep import run_id

    name = f"{arm}.png"
    drawn = scenario.replace({"run.duration": float(PLAN["screenshot_duration"])})
    # Like the runs, a screenshot an earlier start took of the same scenario is kept.
    stamp = os.path.join(out_dir, "runs", f"screenshot-{arm}.id")
    if os.path.isfile(os.path.join(out_dir, name)) and os.path.isfile(stamp):
        with open(stamp) as f:
            if f.read().strip() == run_id(drawn):
                return name
    simulate_watched(drawn, screenshot=os.path.join(out_dir, name))

    def write(tmp):
        with open(tmp, "w") as f:
            f.write(run_id(drawn) + "\n")

    write_atomic(stamp, write)
    return name


def spectral_radii(scenarios: dict) -> dict:
    """(controller, task) → the largest spectral radius over the task's goals, for the AIC rows."""
    import warnings

    from drake_aic.analysis.stability import linearize_scenario
    from drake_aic.config import ScenarioWarning

    out = {}
    for name in ("panda_gains", "aic", "aic_learn", "uaic", "mrac"):
        for task, s in scenarios[name].items():
            with warnings.catch_warnings():  # the frozen learner leaves the learning rates unused, as it should
                warnings.simplefilter("ignore", ScenarioWarning)
                _, _, radii = linearize_scenario(s)
            out[(name, task)] = max(radii.values())
    return out


def transfers(rows: dict, target: float) -> dict:
    """Whether the Panda's gains transfer to an arm, and why not (the plan's rule), from its table
    rows ``rows[(controller, task)]`` (records of :func:`drake_aic.experiments.robots_report.table`)."""
    mine = {task: r for (name, task), r in rows.items() if name == "panda_gains"}
    reasons = [f"the {task} run {r['status']}" for task, r in mine.items() if r["status"] != "complete"]
    if any(not r["spectral_radius"] < 1 for r in mine.values()):
        reasons.append("unstable at a goal (spectral radius ≥ 1)")
    if any(r["effort_limited_steps"] > 0 for r in mine.values()):
        reasons.append("it reaches an effort limit")
    step = mine["step"]
    if step["status"] != "complete" or step["mae"] > target * (1 + float(PLAN["match_tolerance"])):
        reasons.append("its step is slower than the target")
    return {"transfers": not reasons, "reasons": reasons}
