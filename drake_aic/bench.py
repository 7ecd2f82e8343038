"""``drake-aic bench``: what the active inference controller costs, measured in one run.

Every figure comes from the same process run, so the ratios between them are what count
on a noisy machine, not the absolute times. Each timed figure is the median of the
repeats, reported with its spread (min, max); the repeats are interleaved across the
variants of an item (a, b, c, a, b, c, ...) so machine noise hits every variant alike.
Closed-loop runs time only ``Simulator.AdvanceTo``: the diagram, its context and
``Simulator.Initialize()`` are built outside the timer (the build time is reported once),
and the runs of one repeat take turns 1 s of simulated time at a time, so that the
ratios between variants hold even while the machine's speed drifts.

1. Diagram cost on the Panda pick-and-place (``loggers=False``): (a) plant + gravity
   compensation with zero controller torque, (b) the same with Drake's C++
   ``PidController`` (the tuned full PID of the last ``reproduce``), (c) the AIC without
   updates, (d) the AIC with updates; the ratios c/b, d/b, d/a; and (d) with every port
   logged at every step.
2. Per-tick cost of the estimator, controller and learner, alone and wired together as
   in :func:`drake_aic.diagram.add_active_inference`, with fixed inputs
   (``ConstantVectorSource``). Every output that the loop would consume goes into a C++
   ``ZeroOrderHold``, so it is evaluated once per tick; an empty diagram (``none``) is the
   framework floor, and ``net`` = raw − floor of the same repeat.
3. Peak RSS of fresh child processes running (d): build only (the baseline), full
   logging, and decimated logging (``log_period`` = 0.01 s) for growing durations. The
   figure is the child's VmHWM: its ``ru_maxrss`` (kept in the JSON) starts at the
   parent's RSS, because Linux carries the high-water mark across ``exec``.
4. Growth: wall time of one long (d) run at each growth duration (a line fit), that run
   against fresh short runs of the same total length taking turns with it (the linearity
   figure), and µs per tick of the wired blocks against the number of joints n.
5. Table I's sweep through ``simulate_many`` on 1 worker and on every core, wall time
   including process start-up.

Targets are evaluated into ``targets``; ``--check`` turns a missed one into exit code 1. The
report (Markdown, targets table, growth plot) is written by :mod:`drake_aic.bench_report`.
``--quick`` measures the same figures on short runs with fewer repeats (indicative only).
"""

import concurrent.futures
import datetime
import importlib.metadata
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold

from drake_aic import free_energy as fe
from drake_aic._systems import at_least, clip
from drake_aic.config import load_scenario

H = 1e-3  # s, the control period of every benchmark
SLICE_S = 1.0  # s of simulated time per slice when closed-loop runs take turns
DEFAULT_OUT = os.path.join("out", "bench")
LOG_PERIOD = 0.01  # s, the decimated logging of item 3
MIB = 2.0**20
BLOCKS = ("none", "estimator", "controller", "learner", "all", "all_reference", "fused")
JOINTS = (1, 7, 21, 63)
# The block that produces each signal a block reads, as wired in add_active_inference.
PRODUCER = {"belief": "estimator", "prior_precision": "estimator", "sensory_precision": "learner",
            "tau_inverse": "learner", "actuation": "controller"}
SWEEP_KEEP = ("t", "q", "target")  # the arrays each sweep run brings back
# Item 1's ratios of wall times, taken per repeat: {key: (numerator, denominator)}; the
# logged run's ratio (logged_over_d_ratio) is taken against (d) of the same length.
RATIOS = {"c_over_b_ratio": ("c_aic", "b_drake_pid"), "d_over_b_ratio": ("d_aic_learning", "b_drake_pid"),
          "d_over_a_ratio": ("d_aic_learning", "a_none"),
          "d_reference_over_d_ratio": ("d_aic_learning_reference", "d_aic_learning")}


@dataclass(frozen=True)
class Settings:
    repeats: int
    duration_s: float  # item 1; also a point of the duration growth
    growth_durations_s: tuple
    msd_duration_s: float
    block_ticks: int
    warmup_ticks: int
    memory_durations_s: tuple  # decimated runs; the middle one is item 3's main figure
    sweep_duration_s: float
    sweep_runs: int
    sweep_repeats: int


# The sweep alone takes 1.5–2 min per repeat here (6 + 6 runs of 30 s); 3 of them keep the full
# run within 15 minutes, every other figure has 5.
FULL = Settings(5, 30.0, (10.0, 30.0, 100.0), 10.0, 3000, 100, (10.0, 30.0, 100.0), 30.0, 6, 3)
QUICK = Settings(2, 2.0, (1.0, 2.0, 4.0), 2.0, 1000, 100, (1.0, 2.0, 4.0), 1.0, 2, 2)


# ---------------------------------------------------------------------------- helpers
def _stats(values) -> dict:
    v = np.asarray(values, float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "values": v.tolist()}


def _interleaved(trials: dict, repeats: int) -> dict:
    """{name: [result of each round]}: every trial is called once per round, in the given
    order on even rounds and in reverse on odd ones (a slow drift of the machine's speed
    then biases no variant)."""
    results = {name: [] for name in trials}
    for round_ in range(repeats):
        names = list(trials) if round_ % 2 == 0 else list(reversed(trials))
        for name in names:
            results[name].append(trials[name]())
    return results


def _timed(f, *args, **kwargs) -> float:
    start = time.perf_counter()
    f(*args, **kwargs)
    return time.perf_counter() - start


def _fit(x, y) -> tuple:
    """Slope, intercept and relative residuals of the least-squares line through (x, y)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    slope, intercept = np.polyfit(x, y, 1)
    return float(slope), float(intercept), (np.abs(y - (slope * x + intercept)) / y).tolist()


def machine() -> dict:
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        cpu = platform.processor()
    return {"nproc": os.cpu_count(), "platform": platform.platform(), "cpu_model": cpu,
            "python": platform.python_version(), "numpy": np.__version__,
            "drake": importlib.metadata.version("drake"), "load_average_at_start": list(os.getloadavg()),
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}


# ---------------------------------------------------------------------------- scenarios
def pid_overrides() -> tuple:
    """The tuned full PID scenario (the shipped plan's ``tuned_scales.pid3``), and its source."""
    from drake_aic.experiments.panda import tuned_scenario

    return tuned_scenario("pid3"), "drake_aic/experiments/plans/panda.yaml: tuned_scales.pid3"


def panda_variants(duration: float, pid, logged_duration: float) -> dict:
    """Item 1: {name: (what, scenario, loggers)}; the logged run is ``logged_duration`` long
    (the shortest growth run, so logging's cost costs the benchmark little time)."""
    from drake_aic.experiments.panda import demo_scenario

    d = demo_scenario().replace(duration=duration)
    return {
        "a_none": ("plant + gravity compensation, zero controller torque",
                   load_scenario("panda", ["controller=none"]).replace(duration=duration), False),
        "b_drake_pid": ("plant + gravity compensation + Drake's C++ PidController",
                        pid.replace(duration=duration), False),
        "c_aic": ("the AIC without updates", load_scenario("panda").replace(duration=duration), False),
        "d_aic_learning": ("the AIC with updates (τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹)", d, False),
        "d_aic_learning_reference": ("(d) with the reference blocks (blocks: reference)",
                                     d.replace(blocks="reference"), False),
        "d_aic_learning_logged": (f"(d) with the default logging, every port at every step ({logged_duration:g} s "
                                  "simulated)", d.replace(duration=logged_duration), True),
    }


def table_i_scenarios(duration: float, runs: int) -> list:
    """Table I's runs (each Σ_μ⁻¹ without, then with updates), the first ``runs`` of them."""
    from drake_aic.experiments.panda import PAPER_TABLE_I, demo_scenario

    learning = demo_scenario()
    pairs = [(load_scenario("panda", sigma_mu_inv=[s]), learning.replace(sigma_mu_inv=[s]))
             for s in PAPER_TABLE_I]
    return [s.replace(duration=duration) for pair in pairs for s in pair][:runs]


# ---------------------------------------------------------------------------- closed loop
def _initialized(scenario, loggers: bool):
    from drake_aic.diagram import build_diagram

    aic = build_diagram(scenario, loggers=loggers)
    simulator = Simulator(aic.diagram, aic.create_context())
    simulator.Initialize()
    return simulator


def _build_once(scenario, loggers: bool) -> float:
    """Seconds to build the diagram, create the context and initialize; an untimed warm-up follows."""
    start = time.perf_counter()
    simulator = _initialized(scenario, loggers)
    build = time.perf_counter() - start
    simulator.AdvanceTo(50 * scenario.time_step)
    return build


def _time_sliced(runs: dict, repeats: int, slice_s: float, *, checkpoints=None, chain=None) -> tuple:
    """Wall seconds of ``runs`` ({name: (scenario, loggers)}), taking turns.

    Each repeat builds every run's simulator, then advances them in turn by ``slice_s`` of
    simulated time (in the given order on even repeats, reversed on odd ones) until each
    has reached its duration, and sums each run's slices. A change in the machine's speed
    then hits every variant alike, to within one slice, which whole-run interleaving on a
    noisy machine does not give. ``checkpoints`` ({name: [simulated s]}) also records the
    wall time a run had spent when it reached each of those times. ``chain`` = (name,
    total s): that run is rebuilt (outside the timer) each time it finishes, until the
    runs have simulated ``total`` seconds in all, so that fresh runs keep pace with a
    long one.

    Returns ({name: [s per repeat]}, {name: {t: [s per repeat]}}, [chain's s per repeat]).
    """
    checkpoints = checkpoints or {}
    chain_name, chain_total = chain or (None, 0.0)
    totals = {name: [] for name in runs}
    marks = {name: {t: [] for t in ts} for name, ts in checkpoints.items()}
    chained = []
    for repeat in range(repeats):
        simulators = {name: _initialized(s, logged) for name, (s, logged) in runs.items()}
        ends = {name: s.duration for name, (s, _) in runs.items()}
        spent = dict.fromkeys(runs, 0.0)
        chain_spent, chain_left = 0.0, chain_total
        order = list(runs) if repeat % 2 == 0 else list(reversed(runs))
        active = set(runs)
        while active:
            for name in order:
                if name not in active:
                    continue
                simulator = simulators[name]
                target = min(simulator.get_context().get_time() + slice_s, ends[name])
                spent[name] += _timed(simulator.AdvanceTo, target)
                for t in checkpoints.get(name, ()):
                    if abs(target - t) < 1e-9:
                        marks[name][t].append(spent[name])
                if target < ends[name] - 1e-9:
                    continue
                if name != chain_name:
                    active.discard(name)
                    continue
                if chain_left == chain_total:
                    totals[name].append(spent[name])  # the chain's first run is a run like any other
                chain_spent, chain_left = chain_spent + spent[name], chain_left - ends[name]
                spent[name] = 0.0
                if chain_left > 1e-9:
                    simulators[name] = _initialized(*runs[name])
                    ends[name] = min(runs[name][0].duration, chain_left)
                else:
                    active.discard(name)
        for name in runs:
            if name != chain_name:
                totals[name].append(spent[name])
        chained.append(chain_spent)
    return totals, marks, chained


def _closed_loop_figures(scenario, seconds) -> dict:
    return {"simulated_s": scenario.duration, "wall_s": _stats(seconds), "realtime_factor_ratio": _stats([scenario.duration / t for t in seconds]),
            "us_per_step": _stats([1e6 * t / scenario.num_steps for t in seconds])}


def measure_closed_loop(settings: Settings) -> tuple:
    """Item 1, and item 4's duration growth and closed-loop n, in one set of time-sliced rounds.

    (d) runs once per repeat for the longest growth duration; its wall time at each growth
    duration (the first 30 s of it are item 1's (d): the same work) is read at checkpoints.
    A chain of fresh runs of the shortest duration keeps pace with it, so the linearity
    figure compares the long run with fresh runs under the same machine speed.
    """
    pid, pid_source = pid_overrides()
    durations = sorted(settings.growth_durations_s)
    shortest, longest = durations[0], durations[-1]
    variants = panda_variants(settings.duration_s, pid, shortest)
    d = variants["d_aic_learning"][1]
    runs = {name: (s, logged) for name, (_, s, logged) in variants.items() if name != "d_aic_learning"}
    runs["d_long"] = (d.replace(duration=longest), False)
    runs["d_fresh"] = (d.replace(duration=shortest), False)
    runs["msd_aic"] = (load_scenario("msd").replace(duration=settings.msd_duration_s), False)
    builds = {name: _build_once(*run) for name, run in runs.items()}
    builds["d_aic_learning"] = _build_once(d, False)
    checkpoints = {"d_long": sorted(set(durations) | {settings.duration_s})}
    times, marks, chained = _time_sliced(runs, settings.repeats, SLICE_S, checkpoints=checkpoints,
                                         chain=("d_fresh", longest))
    times["d_aic_learning"] = marks["d_long"][settings.duration_s]
    at = marks["d_long"]

    cost = {"simulated_s": settings.duration_s, "time_step_s": d.time_step, "repeats": settings.repeats,
            "pid_gains_source": pid_source, "variants": {}}
    for name, (what, s, logged) in variants.items():
        cost["variants"][name] = {"what": what, "loggers": logged, "build_s": builds[name],
                                  **_closed_loop_figures(s, times[name])}
    for key, (num, den) in RATIOS.items():
        cost[key] = _stats(np.divide(times[num], times[den]))
    # What the AIC blocks add to a step of the plant's diagram, per repeat.
    steps = d.num_steps
    cost["d_minus_a_us_per_step"] = _stats(1e6 * np.subtract(times["d_aic_learning"], times["a_none"]) / steps)
    # The logged run is as long as the shortest growth run: compare it with (d) at that time.
    cost["logged_over_d_ratio"] = _stats(np.divide(times["d_aic_learning_logged"], at[shortest]))

    walls = [at[t] for t in durations]
    slope, intercept, residuals = _fit(durations, [np.median(w) for w in walls])
    by_duration = {"simulated_s": durations, "wall_s": [_stats(w) for w in walls], "slope_s_per_s": slope,
                   "intercept_s": intercept, "rel_residuals_ratio": residuals, "max_rel_residual_ratio": max(residuals),
                   "fresh_chain_wall_s": _stats(chained),
                   "long_over_fresh_ratio": _stats(np.divide(times["d_long"], chained))}
    msd = runs["msd_aic"][0]
    closed = {"n": [1, 7], "scenario": [f"msd, AIC without updates ({msd.duration:g} s)", "Panda (c)"],
              "us_per_step": [_closed_loop_figures(msd, times["msd_aic"])["us_per_step"],
                              cost["variants"]["c_aic"]["us_per_step"]]}
    return cost, by_duration, closed


# ---------------------------------------------------------------------------- blocks
def _fixed_value(name: str, n: int) -> np.ndarray:
    values = {"observation": np.r_[np.full(n, 0.1), np.full(n, 0.01)], "target": np.full(n, 0.5),
              "belief": np.r_[np.full(n, 0.2), np.full(n, 0.1), np.zeros(n)], "tau_inverse": np.ones(n),
              "sensory_precision": np.ones(2 * n), "prior_precision": np.ones(2 * n)}
    return values[name]


def _make_block(name: str, n: int, reference: bool = False):
    """The library's block (the fast one when numba loads) or, with ``reference``, the TemplateSystem."""
    from drake_aic.diagram import aic_block_classes

    scenario = load_scenario("msd", ["blocks=reference"] * reference)
    FreeEnergyEstimator, ActiveInferenceController, HyperparameterLearner = aic_block_classes(scenario)

    if name == "estimator":
        return FreeEnergyEstimator(num_joints=n, time_step=H, kappa_mu=11.67)
    if name == "controller":
        return ActiveInferenceController(num_joints=n, time_step=H, kappa_a=200.0)
    return HyperparameterLearner(num_joints=n, time_step=H, learn=("tau", "sensory_precision"),
                                 kappa_sigma=1.0, kappa_tau=0.01)


class FusedReference(LeafSystem):
    """Not part of the library: estimator, controller and learner fused into one float-only
    block with constant parameters, to measure what the three-block shape costs. Same math
    (drake_aic.free_energy), same timing: every update reads the step-k values; the
    actuation output is the action after the step-k update."""

    def __init__(self, n: int, *, kappa_mu=11.67, kappa_a=200.0, kappa_sigma=1.0, kappa_tau=0.01,
                 sigma_mu_inv=1.0, sigma_mu_prime_inv=1.0, precision_min=0.01, precision_max=np.inf,
                 tau_inv_min=0.5):
        super().__init__()
        self._n, self._k = n, dict(mu=kappa_mu, a=kappa_a, sigma=kappa_sigma, tau=kappa_tau)
        self._p_mu, self._p_mu_prime = np.full(n, sigma_mu_inv), np.full(n, sigma_mu_prime_inv)
        self._bounds = (np.full(2 * n, precision_min), np.full(2 * n, precision_max), np.full(n, tau_inv_min))
        self._limit = np.full(n, np.inf)  # the controller's default action_limit
        self._obs = self.DeclareVectorInputPort("observation", 2 * n)
        self._target = self.DeclareVectorInputPort("target", n)
        # One state group: [μ; μ'; μ''; a; Σ_o⁻¹; Σ_o'⁻¹; τ⁻¹] (7n), the initial values of block_diagram's blocks.
        self.DeclareDiscreteState(np.concatenate([np.zeros(4 * n), np.ones(3 * n)]))
        self.DeclareVectorOutputPort("actuation", n, self._calc_actuation, prerequisites_of_calc={
            self.xd_ticket(), self._obs.ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(H, 0.0, self._update)

    def _split(self, context):
        n = self._n
        x = context.get_discrete_state(0).CopyToVector()
        belief = fe.Belief.from_vector(x, n)
        return x, belief, x[3 * n : 4 * n], fe.Precisions(x[4 * n : 5 * n], x[5 * n : 6 * n], self._p_mu,
                                                          self._p_mu_prime), x[6 * n :]

    def _action(self, a, errors, precisions):
        return clip(a + H * fe.action_rate(errors, precisions, self._k["a"]), -self._limit, self._limit)

    def _calc_actuation(self, context, output):
        n = self._n
        _, belief, a, precisions, _ = self._split(context)
        obs = self._obs.Eval(context)
        output.SetFromVector(self._action(a, fe.sensory_prediction_errors(obs[:n], obs[n:], belief), precisions))

    def _update(self, context, discrete_state):
        n, k = self._n, self._k
        x, belief, a, precisions, tau_inv = self._split(context)
        obs, mu_d = self._obs.Eval(context), self._target.Eval(context)
        errors = fe.prediction_errors(obs[:n], obs[n:], belief, mu_d, tau_inv)
        new_belief = x[: 3 * n] + H * np.concatenate(fe.belief_rate(errors, precisions, belief, tau_inv, k["mu"]))
        lo, hi, tau_lo = self._bounds
        new_p = clip(x[4 * n : 6 * n] + H * np.concatenate(fe.sensory_precision_rate(errors, precisions, k["sigma"])),
                     lo, hi)
        new_tau = at_least(tau_inv + H * fe.tau_inv_rate(errors, precisions, belief, mu_d, k["tau"]), tau_lo)
        discrete_state.get_mutable_vector(0).SetFromVector(
            np.concatenate([new_belief, self._action(a, errors, precisions), new_p, new_tau]))


def block_diagram(n: int, which: str):
    """The block(s) ``which`` with fixed inputs; each output the loop would consume ends in a ZOH."""
    builder = DiagramBuilder()

    def hold(port):
        builder.Connect(port, builder.AddSystem(ZeroOrderHold(H, port.size())).get_input_port())

    def fixed(name):
        return builder.AddSystem(ConstantVectorSource(_fixed_value(name, n))).get_output_port()

    if which == "fused":
        block = builder.AddSystem(FusedReference(n))
        for name in ("observation", "target"):
            builder.Connect(fixed(name), block.GetInputPort(name))
        hold(block.GetOutputPort("actuation"))
        return builder.Build()
    three = ("estimator", "controller", "learner")
    names = {"all": three, "all_reference": three, "none": ()}.get(which, (which,))
    blocks = {name: builder.AddSystem(_make_block(name, n, which == "all_reference")) for name in names}
    for block in blocks.values():
        for port in (block.get_input_port(i) for i in range(block.num_input_ports())):
            producer = blocks.get(PRODUCER.get(port.get_name()))
            builder.Connect(producer.GetOutputPort(port.get_name()) if producer else fixed(port.get_name()), port)
    for signal, producer in PRODUCER.items():
        if producer in blocks and not any(b.HasInputPort(signal) for b in blocks.values()):
            hold(blocks[producer].GetOutputPort(signal))
    if not blocks:
        hold(fixed("observation"))
    return builder.Build()


def _block_trial(n: int, which: str, settings: Settings):
    def trial():
        simulator = Simulator(block_diagram(n, which))
        simulator.Initialize()
        simulator.AdvanceTo(settings.warmup_ticks * H)
        seconds = _timed(simulator.AdvanceTo, (settings.warmup_ticks + settings.block_ticks) * H)
        return 1e6 * seconds / settings.block_ticks

    return trial


def measure_blocks(settings: Settings) -> tuple:
    """Item 2, and item 4's growth in n: µs per 1 ms tick, raw and net of the empty-diagram floor."""
    cases = [(n, w) for n in (1, 7) for w in BLOCKS]
    cases += [(n, w) for n in JOINTS if n not in (1, 7) for w in ("none", "all")]
    us = _interleaved({case: _block_trial(*case, settings) for case in cases}, settings.repeats)
    tick_us = H * 1e6
    cost = {"ticks": settings.block_ticks, "warmup_ticks": settings.warmup_ticks, "repeats": settings.repeats,
            "tick_us": tick_us}
    for n, which in cases:
        raw, net = _stats(us[(n, which)]), _stats(np.subtract(us[(n, which)], us[(n, "none")]))
        cost.setdefault(f"n{n}", {})[which] = {"raw_us_per_tick": raw, "net_us_per_tick": net,
                                               "raw_tick_fraction": raw["median"] / tick_us,
                                               "net_tick_fraction": net["median"] / tick_us}
    # The price of the shape: three blocks over the fused reference, per repeat.
    cost["three_blocks_over_fused_ratio"] = {f"n{n}": _stats(np.divide(us[(n, "all")], us[(n, "fused")]))
                                             for n in (1, 7)}
    cost["reference_over_fast_ratio"] = {f"n{n}": _stats(np.divide(us[(n, "all_reference")], us[(n, "all")]))
                                         for n in (1, 7)}
    wired = [cost[f"n{n}"]["all"]["raw_us_per_tick"] for n in JOINTS]
    slope, intercept, _ = _fit(JOINTS, [w["median"] for w in wired])
    return cost, {"n": list(JOINTS), "us_per_tick": wired, "slope_us_per_joint": slope, "intercept_us": intercept}


# ---------------------------------------------------------------------------- memory
def memory_child(duration: float, log_period: float, run: bool) -> None:
    """Runs in a fresh process: builds (and with ``run`` simulates) (d); prints its peak RSS and log bytes."""
    import resource

    from drake_aic.experiments.panda import demo_scenario

    scenario = demo_scenario().replace(duration=duration, log_period=log_period)
    log_bytes = 0
    if run:
        from drake_aic.simulate import simulate

        log_bytes = sum(a.nbytes for a in simulate(scenario).data.values())
    else:
        from drake_aic.diagram import build_diagram

        build_diagram(scenario).create_context()
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    try:
        with open("/proc/self/status") as f:
            hwm = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    except (OSError, StopIteration):
        hwm = maxrss
    print(json.dumps({"vmhwm_kib": hwm, "ru_maxrss_kib": maxrss, "log_bytes": log_bytes}))


def _children(code: str, count: int = 1, env=None) -> list:
    """Runs ``count`` fresh Python processes of ``code`` at once; the JSON each printed last."""
    children = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, env=env) for _ in range(count)]
    outputs = []
    for child in children:
        stdout, stderr = child.communicate()
        if child.returncode != 0:
            raise RuntimeError(f"bench child failed ({code}): {stderr.strip()}")
        outputs.append(json.loads(stdout.strip().splitlines()[-1]))
    return outputs


def _child_rss(duration: float, log_period: float, run: bool) -> dict:
    (out,) = _children(f"from drake_aic.bench import memory_child; memory_child({duration!r}, {log_period!r}, {run!r})")
    return {"peak_rss_mib": out["vmhwm_kib"] / 1024, "ru_maxrss_mib": out["ru_maxrss_kib"] / 1024,
            "log_bytes": out["log_bytes"]}


def measure_memory(settings: Settings) -> dict:
    """Item 3: one fresh child per figure (children run side by side: RSS is per process)."""
    durations = list(settings.memory_durations_s)
    middle = durations[len(durations) // 2]
    jobs = {"baseline": (middle, 0.0, False), "full_log": (middle, 0.0, True)}
    jobs |= {t: (t, LOG_PERIOD, True) for t in durations}
    with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        rss = dict(zip(jobs, pool.map(lambda job: _child_rss(*job), jobs.values())))
    peaks, logs = [rss[t]["peak_rss_mib"] for t in durations], [rss[t]["log_bytes"] for t in durations]
    rss_slope = 100 * _fit(durations, peaks)[0]
    log_slope = 100 * _fit(durations, np.divide(logs, MIB))[0]
    return {"simulated_s": middle, "log_period_s": LOG_PERIOD, "peak_rss_source": "VmHWM of the child process",
            "ru_maxrss_mib": {str(k): v["ru_maxrss_mib"] for k, v in rss.items()},
            "baseline_rss_mib": rss["baseline"]["peak_rss_mib"],
            "full_log_rss_mib": rss["full_log"]["peak_rss_mib"], "full_log_bytes": rss["full_log"]["log_bytes"],
            "decimated_rss_mib": rss[middle]["peak_rss_mib"], "decimated_log_bytes": rss[middle]["log_bytes"],
            "growth": {"simulated_s": durations, "peak_rss_mib": peaks, "log_bytes": logs,
                       "rss_slope_mib_per_100s": rss_slope, "log_slope_mib_per_100s": log_slope,
                       # simulate() holds every log twice: in the loggers and in the arrays it returns.
                       "rss_slope_beyond_logs_mib_per_100s": rss_slope - 2 * log_slope}}


# ---------------------------------------------------------------------------- sweep
def measure_sweep(settings: Settings) -> dict:
    """Item 5: Table I through simulate_many on 1 worker and on every core."""
    from drake_aic.sweep import simulate_many

    scenarios = table_i_scenarios(settings.sweep_duration_s, settings.sweep_runs)
    cores = os.cpu_count() or 1
    # Like `reproduce`, bring back only what Table I's metrics need (the summaries come whole).
    trials = {k: lambda k=k: _timed(simulate_many, scenarios, max_workers=k, keep=SWEEP_KEEP) for k in (1, cores)}
    times = _interleaved(trials, settings.sweep_repeats)

    def figures(k):
        per_min = [60 * len(scenarios) / t for t in times[k]]
        return {"workers": k, "wall_s": _stats(times[k]), "runs_per_min": _stats(per_min)}

    speedup = np.divide(times[1], times[cores])
    # A whole number of 1 ms steps (a duration that is not is refused).
    ceiling = _parallel_ceiling(round(settings.sweep_duration_s / 3, 3), settings.sweep_repeats, cores)
    return {"runs": len(scenarios), "simulated_s": settings.sweep_duration_s, "repeats": settings.sweep_repeats,
            "quick": settings == QUICK,
            "cores": cores, "one_worker": figures(1), "all_cores": figures(cores),
            "speedup_ratio": _stats(speedup), "machine_ceiling": ceiling,
            # Per repeat: the sweep's speed-up over the ceiling measured in the same repeat.
            "speedup_over_ceiling_ratio": _stats(speedup / np.asarray(ceiling["ceiling_ratio"]["values"]))}


def scaling_child(duration: float) -> None:
    """Runs in a fresh process: prints the wall time of one (d) run (imports and build excluded)."""
    from drake_aic.experiments.panda import demo_scenario

    scenario = demo_scenario().replace(duration=duration)
    simulator = _initialized(scenario, True)
    print(json.dumps({"wall_s": _timed(simulator.AdvanceTo, scenario.num_steps * scenario.time_step)}))


def _parallel_ceiling(duration: float, repeats: int, cores: int) -> dict:
    """The speed-up this machine allows for this work: one (d) run alone in a fresh process,
    then ``cores`` identical runs in ``cores`` processes at once; ceiling = cores × alone /
    slowest of the simultaneous runs (cores when running side by side costs nothing)."""
    code = f"from drake_aic.bench import scaling_child; scaling_child({duration!r})"

    def walls(count):
        return [out["wall_s"] for out in _children(code, count)]

    alone, together = [], []
    for _ in range(repeats):
        alone.append(walls(1)[0])
        together.append(max(walls(cores)))
    return {"simulated_s": duration, "alone_wall_s": _stats(alone), "side_by_side_wall_s": _stats(together),
            "ceiling_ratio": _stats(cores * np.divide(alone, together))}


# ---------------------------------------------------------------------------- cold start
def cold_start_child(duration: float) -> None:
    """Runs in a fresh process: import, build and simulate (d) for ``duration`` s; prints the times."""
    start = time.perf_counter()
    from drake_aic.experiments.panda import demo_scenario
    from drake_aic.simulate import simulate

    imported = time.perf_counter()
    simulate(demo_scenario().replace(duration=duration))
    print(json.dumps({"import_s": imported - start, "simulate_s": time.perf_counter() - imported}))


def measure_cold_start(settings: Settings) -> dict:
    """Item 7: the first run in a fresh process with an empty numba cache, then the second one
    (the cache filled by the first), each in its own child: what compiling the kernels costs once."""
    import tempfile

    duration = settings.msd_duration_s / 10
    code = f"from drake_aic.bench import cold_start_child; cold_start_child({duration!r})"
    with tempfile.TemporaryDirectory(prefix="drake-aic-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        first = _children(code, env=env)[0]
        second = _children(code, env=env)[0]
    return {"simulated_s": duration, "first": first, "second": second,
            "first_minus_second_s": first["import_s"] + first["simulate_s"] - second["import_s"] - second["simulate_s"]}


# ---------------------------------------------------------------------------- profile
class _EmptyUpdate(LeafSystem):
    """One periodic discrete update whose Python handler does nothing: the callback's cost."""

    def __init__(self):
        super().__init__()
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(H, 0.0, lambda context, state: None)


def _unit_costs(repeats: int) -> dict:
    """µs of the operations a Python block makes every tick (n = 7), each timed on its own."""
    from drake_aic.estimator import FreeEnergyEstimator

    block = FreeEnergyEstimator(num_joints=7, time_step=H)
    context = block.CreateDefaultContext()
    for i in range(block.num_input_ports()):
        block.get_input_port(i).FixValue(context, np.ones(block.get_input_port(i).size()))
    port, update = block.GetInputPort("observation"), block.AllocateDiscreteVariables()
    x, y = np.ones(7), np.full(7, 2.0)
    from drake_aic.fast.compiled import estimator_step as kernel

    u, belief, pid = np.ones(63), np.ones(21), np.zeros(7, bool)
    ops = {
        "input port Eval (14)": lambda: port.Eval(context),
        "discrete state read (21)": lambda: context.get_discrete_state(0).CopyToVector(),
        "discrete state write (21)": lambda: update.get_mutable_vector(0).SetFromVector(np.ones(21)),
        "parameter rows from the cache": lambda: block._parameters(context),
        "one numpy ufunc on 7-vectors (x * y)": lambda: x * y,
        "namedtuple of 3 arrays (fe.Belief)": lambda: fe.Belief(x, x, x),
        "discrete state read, get_value() (21)": lambda: context.get_discrete_state(0).get_value(),
        "numba kernel call (estimator step, n = 7)": lambda: kernel(u, belief, H, 7, pid, False),
    }
    for f in ops.values():
        f()  # the kernel compiles (or loads from numba's cache) on its first call: not timed
    costs = {name: _stats([1e6 * _timed(_loop, f, 20000) / 20000 for _ in range(repeats)]) for name, f in ops.items()}

    def tick_us(system):
        builder = DiagramBuilder()
        if system is not None:
            builder.AddSystem(system)
        hold = builder.AddSystem(ZeroOrderHold(H, 1))  # a C++ discrete update: the framework floor
        builder.Connect(builder.AddSystem(ConstantVectorSource([0.0])).get_output_port(), hold.get_input_port())
        simulator = Simulator(builder.Build())
        simulator.Initialize()
        simulator.AdvanceTo(0.1)
        return 1e6 * _timed(simulator.AdvanceTo, 3.1) / 3000

    callback = [tick_us(_EmptyUpdate()) - tick_us(None) for _ in range(repeats)]
    costs["Python discrete-update callback (empty handler)"] = _stats(callback)
    return costs


def _loop(f, count: int) -> None:
    for _ in range(count):
        f()


def _profile_blocks(ticks: int) -> dict:
    """cProfile of the three wired blocks (n = 7, fixed inputs): the top functions, per tick."""
    import cProfile
    import pstats

    simulator = Simulator(block_diagram(7, "all"))
    simulator.Initialize()
    simulator.AdvanceTo(0.1)
    profiler = cProfile.Profile()
    profiler.enable()
    simulator.AdvanceTo(0.1 + ticks * H)
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = sum(tottime for _, _, tottime, _, _ in stats.values())
    rows = []
    for (path, line, name), (_, calls, tottime, cumtime, _) in stats.items():
        where = f"{os.path.basename(path)}:{line}({name})" if path != "~" else name
        rows.append({"function": where, "calls_per_tick": calls / ticks, "own_us_per_tick": 1e6 * tottime / ticks,
                     "cumulative_us_per_tick": 1e6 * cumtime / ticks, "own_share": tottime / total})
    rows.sort(key=lambda row: -row["own_us_per_tick"])
    return {"ticks": ticks, "profiled_us_per_tick": 1e6 * total / ticks, "top": rows[:15]}


def measure_profile(settings: Settings) -> dict:
    """Item 6 (why): the unit costs of a Python block's operations, and a profile of the blocks."""
    return {"unit_costs_us": _unit_costs(settings.repeats), "blocks_profile": _profile_blocks(settings.block_ticks)}


# ---------------------------------------------------------------------------- targets
def _target(what: str, goal: float, measured: float, at_most: bool = True) -> dict:
    return {"what": what, "goal": f"{'≤' if at_most else '≥'} {goal:g}", "goal_value": goal, "measured": measured,
            "met": bool(measured <= goal if at_most else measured >= goal),
            "margin": (goal - measured) if at_most else (measured - goal)}


def evaluate_targets(r: dict) -> dict:
    """{name: {what, goal, goal_value, measured, met, margin}}; margin ≥ 0 exactly when the target is met."""
    cores = r["sweep"]["cores"]
    dc = r["diagram_cost"]
    logged = dc["variants"]["d_aic_learning_logged"]
    return {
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


# ---------------------------------------------------------------------------- outputs
def measure_geometry(settings: Settings) -> dict:
    """What the Panda's registered meshes cost a step, viewer or not: plant + gravity
    compensation with zero torque and no viewer, with collision meshes, with visual meshes
    only (what a watched run has), and without a SceneGraph (every unwatched run): wall
    time of ``AdvanceTo`` per step, interleaved repeats."""
    from pydrake.systems.framework import DiagramBuilder

    from drake_aic.plants.panda import add_panda

    steps = int(round(settings.duration_s / H))

    def simulator(geometry: str):
        builder = DiagramBuilder()
        ports = add_panda(builder, time_step=H, geometry=geometry)
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(7)))
        builder.Connect(zero.get_output_port(), ports.actuation)
        sim = Simulator(builder.Build())
        sim.Initialize()
        return sim

    sims = {name: simulator(name) for name in ("collision", "visual", "none")}
    trials = {k: (lambda s=s: _timed(s.AdvanceTo, s.get_context().get_time() + steps * H)) for k, s in sims.items()}
    times = _interleaved(trials, settings.repeats)
    out = {k: _stats(np.asarray(v) / steps * 1e6) for k, v in times.items()}
    for name in ("collision", "visual"):
        out[f"{name}_over_none"] = _stats(np.asarray(times[name]) / np.asarray(times["none"]))
    return out


def measure_stability(settings: Settings) -> dict:
    """One linearization of the Panda loop and a 20 × 20 map of it on 2 cores (4 × 4 quick)."""
    from drake_aic.stability import bench_stability

    return bench_stability(workers=2, size=4 if settings is QUICK else 20)


# ---------------------------------------------------------------------------- entry point
def measure(settings: Settings, quick: bool) -> dict:
    r = {"quick": quick, "settings": asdict(settings), "machine": machine(), "phase_wall_s": {}}

    def phase(name, measure_item):
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        start = time.perf_counter()
        result = measure_item(settings)
        r["phase_wall_s"][name] = time.perf_counter() - start
        return result

    r["diagram_cost"], by_duration, closed = phase("closed_loop", measure_closed_loop)
    r["block_cost"], by_joints = phase("blocks", measure_blocks)
    r["growth"] = {"duration": by_duration, "joints": by_joints, "closed_loop": closed}
    r["memory"] = phase("memory", measure_memory)
    r["sweep"] = phase("sweep", measure_sweep)
    r["profile"] = phase("profile", measure_profile)
    r["cold_start"] = phase("cold_start", measure_cold_start)
    r["stability"] = phase("stability", measure_stability)
    r["geometry"] = phase("geometry", measure_geometry)
    r["targets"] = evaluate_targets(r)
    return r


def main(out_dir=None, report=None, quick=False, check=False) -> int:
    """Measures, writes ``out_dir/bench.json`` and ``out_dir/growth.png`` and the report; prints the targets."""
    from drake_aic.bench_report import plot_growth, report_markdown, targets_table

    typed = ["--quick"] * quick + ["--out", out_dir] * bool(out_dir) + ["--report", report] * bool(report)
    command = shlex.join(["drake-aic", "bench", *typed] + ["--check"] * check)
    out_dir = out_dir or DEFAULT_OUT
    report = report or os.path.join(out_dir, "benchmarks.md")
    start = time.perf_counter()
    r = {"command": command, **measure(QUICK if quick else FULL, quick)}
    from drake_aic.soak import soak

    print("bench: soak ...", file=sys.stderr, flush=True)
    r["soak"] = soak(out_dir, minutes=0.25 if quick else 10.0)
    r["bench_wall_s"] = time.perf_counter() - start
    os.makedirs(out_dir, exist_ok=True)
    os.makedirs(os.path.dirname(os.path.abspath(report)), exist_ok=True)
    from drake_aic.outputs import write_json

    write_json(os.path.join(out_dir, "bench.json"), r)  # strict JSON, written atomically
    figure = os.path.join(out_dir, "growth.png")
    plot_growth(r, figure)
    with open(report, "w") as f:
        f.write(report_markdown(r, os.path.relpath(figure, os.path.dirname(os.path.abspath(report)))))
    print(targets_table(r["targets"]))
    if quick:
        print("(quick run: the figures are indicative only)")
    print(f"wrote {os.path.join(out_dir, 'bench.json')}, {report}, {figure} in {r['bench_wall_s']:.0f} s")
    return 1 if check and not all(t["met"] for t in r["targets"].values()) else 0
