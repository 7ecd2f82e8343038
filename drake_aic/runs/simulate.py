"""Run a scenario through Drake's Simulator and collect what every port logged.

Column k of every logged signal is its value at t_k = k·h (k·log_period when the
log is decimated with ``log_period``): for a block's
input, the value the block saw at step k; for a block's state, the value
before the step-k update (loggers publish at t_k, before the discrete updates
scheduled at t_k are applied). ``actuation`` column k is the command sent at
step k (the controller's action after its step-k update).

Every run ends in one of :data:`STATUSES`, written to ``summary.json`` with a message:

* ``complete``: ``duration`` seconds were simulated.
* ``diverged``: a value went non-finite (NaN or ±inf). Either a guarded signal refused
  it (:class:`~drake_aic.faults.finite_guard.NonFiniteSignal`: the observation the controllers
  read), or a state of the diagram went non-finite (checked after every step), or a block
  refused a non-finite input (the AIC controller, the Panda's torque limiter, the
  MultibodyPlant's actuation input) while some logged signal or state was non-finite. The
  message names the signal, the joint and the time.
* ``interrupted``: SIGINT (Ctrl-C) or SIGTERM arrived; the run stops after the current step.
* ``fault_stopped``: the diagram asked to stop (see ``AicDiagram.stop_checks`` below).

In every case the logs up to the last simulated step are kept (all arrays truncated to the
same number of samples). Any other exception is an internal error and propagates.

The stop hook: ``AicDiagram.stop_checks`` is a list of callables ``check(root_context)``
that return ``None`` to go on or a :class:`~drake_aic.runs.status.StopRequest` (``status``,
``message``) to end the run after the current step; :func:`simulate` calls them from its Simulator monitor
after every step. A fault monitor that decides on a safe stop appends one, e.g.
``aic.stop_checks.append(lambda c: StopRequest("fault_stopped", "...") if port.Eval(...)[0] else None)``.

The monitor (``Simulator.set_monitor``) costs about 4 µs per step with no stop checks,
and the observation guard about 6 µs (measured on the msd, whose step costs about 125 µs,
and on the Panda, about 210 µs; docs/reference.md, "Runs, statuses and exit codes").
"""

import logging
import math
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_aic.runs import metrics
from drake_aic.config import Scenario
from drake_aic.runs.channels import describe_arrays, labelled_arrays, row_labels
from drake_aic.runs.diagram import build_diagram
from drake_aic.runs import signals
from drake_aic.runs.signals import stop_on_signals
from drake_aic.runs.status import STATUSES, StopRequest
from drake_aic.viewer.scene import ViewerConfig, record, write_replay
from drake_aic.faults.finite_guard import NonFiniteSignal

__all__ = ["STATUSES", "Run", "simulate_watched", "RunTooLarge", "StopRequest", "check_run_size", "collect", "log_bytes",
           "progress_bar", "simulate", "stop_on_signals", "summarize"]
RUN_FILES = ("trajectory.npz", "scenario.yaml", "summary.json")
GIB = 2**30


#: Drake's error-controlled integrator's message when it cannot take a small enough step.
INTEGRATOR_FAILURE = "Error control wants to select step smaller than minimum allowed"


class RunTooLarge(ValueError):
    """The run's logs would exceed ``Scenario.max_log_gib``; the message gives the numbers and the fix."""
from drake_aic.faults.fault_monitor import fault_summary, late_flag_window


@dataclass
class Run:
    """A simulation (complete or not): arrays keyed as in trajectory.npz, and its summary."""

    scenario: Scenario
    data: dict
    summary: dict

    @property
    def status(self) -> str:
        return self.summary["status"]

    def save(self, out_dir: str, *, legacy=RUN_FILES) -> None:
        """Writes ``trajectory.npz``, ``scenario.yaml`` (the scenario it ran, which
        :func:`~drake_aic.config.load_scenario` reads back unchanged) and ``summary.json``
        into ``out_dir`` as one commit: the new run is staged whole, then replaces the
        previous one (whose files, listed in its summary, or ``legacy`` for a summary without
        that list, are removed), so the folder never holds neither run nor a mix (see
        :mod:`drake_aic.runs.outputs`). The folder is locked while it is written."""
        from drake_aic.runs import outputs

        with outputs.run_folder(out_dir, legacy=legacy) as stage:
            self.save_trajectory(os.path.join(stage, outputs.TRAJECTORY))
            self.write_scenario(stage)
            outputs.write_json(os.path.join(stage, outputs.SUMMARY), self.summary_for_file())

    def save_trajectory(self, path: str) -> None:
        """Writes the arrays with their names (every signal's row names and the list of
        signals: :func:`drake_aic.runs.channels.labelled_arrays`) to ``path``, atomically."""
        from drake_aic.runs.outputs import save_npz

        save_npz(path, labelled_arrays(self.data, self.scenario.num_joints))

    def summary_for_file(self) -> dict:
        """The summary as summary.json holds it: with a ``trajectory`` entry (before
        ``config``) that says how to read trajectory.npz."""
        summary = {k: v for k, v in self.summary.items() if k != "config"}
        summary["trajectory"] = describe_arrays(self.data)
        summary["config"] = self.summary.get("config")
        return summary

    def write_scenario(self, folder: str) -> None:
        """Writes ``scenario.yaml`` (Drake's ``yaml_dump_typed`` of the scenario) into ``folder``."""
        from drake_aic.config import save_scenario

        save_scenario(self.scenario, os.path.join(folder, "scenario.yaml"))


# ----------------------------------------------------------------------
# Run size
def log_bytes(aic, log_every: int | None = None) -> int:
    """Bytes the run's logs take at one sample every ``log_every`` steps (default: the
    scenario's): the one logger's buffer (reserved up front: every channel and the sample
    times) and the copy :func:`collect` returns, for every sample of the run."""
    s = aic.scenario
    samples = s.num_steps // (log_every or s.log_every) + 2
    rows = aic.channels.rows if aic.channels is not None else 0
    return 8 * samples * 2 * (rows + 1)


def check_run_size(aic) -> int:
    """Raises :class:`RunTooLarge` (with the numbers and the fix) if the logs would exceed
    ``max_log_gib``; returns the bytes otherwise."""
    s = aic.scenario
    need, limit = log_bytes(aic), s.run.max_log_gib * GIB
    if need <= limit:
        return need
    # The smallest decimation (a whole number of steps) that fits.
    every = max(s.log_every + 1, math.floor(need / limit * s.log_every))
    while log_bytes(aic, every) > limit and every < s.num_steps:
        every += 1
    raise RunTooLarge(
        f"run size: {s.run.duration:g} s logged every {s.run.time_step * s.log_every:g} s is "
        f"{s.num_steps // s.log_every + 2:,} samples of {len(aic.channels)} signals, "
        f"{need / GIB:.1f} GiB of logs, above run.max_log_gib = {s.run.max_log_gib:g}; allowed: at most "
        f"run.max_log_gib, e.g. --set run.log_period={every * s.run.time_step:.6g} ({log_bytes(aic, every) / GIB:.2f} "
        f"GiB), a shorter run.duration, or --set run.max_log_gib={math.ceil(need / GIB)}"
    )


# ----------------------------------------------------------------------
# Progress
def progress_bar(total_s: float, *, desc: str, enabled: bool = True, file=None, delay: float = 1.0):
    """A tqdm bar on stderr in simulated seconds, with the real-time factor and an ETA;
    ``update_to(t)`` moves it. Shown only for runs that last longer than ``delay`` seconds
    of wall time (and never when ``enabled`` is False)."""
    from tqdm import tqdm

    bar = tqdm(
        total=total_s,
        desc=desc,
        unit="s",
        file=file if file is not None else sys.stderr,
        disable=not enabled,
        delay=delay,
        mininterval=0.5,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated [{elapsed}<{remaining}{postfix}]",
    )
    start = time.perf_counter()

    def update_to(t: float) -> None:
        wall = time.perf_counter() - start
        if wall > 0:
            bar.set_postfix_str(f"{t / wall:.2f}× real time", refresh=False)
        bar.update(t - bar.n)

    bar.update_to = update_to
    return bar


# ----------------------------------------------------------------------
# Collecting
def collect(aic, context) -> dict:
    """Logged arrays of a simulated diagram, keyed as in trajectory.npz (read through its
    one named-channel log, :class:`~drake_aic.runs.channels.ChannelLog`): every array has
    the same number of samples."""
    return aic.channels.arrays(context)


def _went_non_finite(rows: np.ndarray) -> np.ndarray:
    """Where ``rows`` (entries × samples) is NaN, or ±inf in an entry that started finite
    (an entry that starts infinite, such as τ⁻¹ = ∞ in the PID limit, may stay so)."""
    return np.isnan(rows) | (np.isinf(rows) & np.isfinite(rows[:, :1]))


def first_non_finite(data: dict, n: int):
    """(time, description) of the earliest logged value that went non-finite, or None."""
    earliest = None
    for name, values in data.items():
        if name == "t" or np.size(values) == 0:
            continue
        rows = np.atleast_2d(values)
        bad = _went_non_finite(rows)
        if not bad.any():
            continue
        k = int(np.flatnonzero(bad.any(axis=0))[0])
        if earliest is None or k < earliest[0]:
            names = row_labels(name, rows.shape[0], n)
            labels = [names[r] for r in np.flatnonzero(bad[:, k])]
            earliest = (k, name if labels == [name] else f"{name} ({', '.join(labels)})")
    if earliest is None:
        return None
    return float(data["t"][earliest[0]]), earliest[1]


def _leaf_states(aic, context) -> dict:
    """Every leaf system's state in ``context`` (discrete groups and continuous), by name."""
    states = {}

    def visit(system):
        if hasattr(system, "GetSystems"):
            for child in system.GetSystems():
                visit(child)
            return
        sub = system.GetMyContextFromRoot(context)
        values = [sub.get_discrete_state(i).value() for i in range(sub.num_discrete_state_groups())]
        if sub.num_continuous_states():
            values.append(sub.get_continuous_state_vector().CopyToVector())
        if values:
            states[system.get_name()] = np.concatenate(values)

    visit(aic.diagram)
    return states


def _non_finite_states(aic, context, initial: dict) -> list[str]:
    """Names of the leaf systems whose state went non-finite since ``initial``."""
    now = _leaf_states(aic, context)
    return [name for name, values in now.items()
            if _went_non_finite(np.stack([initial.get(name, np.zeros_like(values)), values], axis=1)).any()]


class _Monitor:
    """The Simulator monitor: signals, non-finite state, the diagram's stop checks, progress."""

    def __init__(self, aic, context, bar):
        self.aic, self.bar, self.stop = aic, bar, None
        discrete = context.get_discrete_state()
        # Views into the context's discrete state (the Simulator updates it in place).
        self.views = [discrete.get_vector(i).get_value() for i in range(discrete.num_groups())]
        self.continuous = context.get_continuous_state_vector() if context.num_continuous_states() else None
        self.initial = _leaf_states(aic, context)
        # Entries that start infinite (τ⁻¹ = ∞ in the PID limit) may stay so; none may become NaN.
        start = self._values()
        self.finite_at_start = None if np.isfinite(start).all() else np.isfinite(start)
        self.checks = list(getattr(aic, "stop_checks", ()))
        self.every = max(1, int(round(0.1 / aic.scenario.run.time_step)))  # progress every 0.1 s simulated
        self.steps = 0
        self.ok = EventStatus.Succeeded()

    def _values(self):
        values = np.concatenate(self.views) if self.views else np.zeros(0)
        if self.continuous is not None:
            values = np.concatenate([values, self.continuous.CopyToVector()])
        return values

    def _diverged(self, values) -> bool:
        if self.finite_at_start is None:
            return not np.isfinite(values).all()
        return bool(np.isnan(values).any() or not np.isfinite(values[self.finite_at_start]).all())

    def __call__(self, context):
        if signals.stop_requested():
            name = signal.Signals(signals.received()).name if signals.received() else "a signal"
            return self._end(StopRequest("interrupted", f"{name} received at t = {context.get_time():.6g} s"))
        if self._diverged(self._values()):
            where = ", ".join(_non_finite_states(self.aic, context, self.initial)) or "the diagram"
            return self._end(
                StopRequest("diverged", f"the state of {where} is non-finite at t = {context.get_time():.6g} s")
            )
        for check in self.checks:
            request = check(context)
            if request is not None:
                return self._end(request)
        self.steps += 1
        if self.bar is not None and self.steps % self.every == 0:
            self.bar.update_to(context.get_time())
        return self.ok

    def _end(self, request: StopRequest):
        self.stop = request
        return EventStatus.ReachedTermination(self.aic.diagram, request.message)


def summarize(scenario: Scenario, data: dict, status: str = "complete", message: str = "") -> dict:
    if status not in STATUSES:
        raise ValueError(f"status: '{status}' is unknown; allowed: {list(STATUSES)}")
    summary = {"status": status, "message": message or f"simulated {scenario.run.duration:g} s"}
    summary["simulated_time"] = float(data["t"][-1]) if len(data["t"]) else 0.0
    unit = "m" if scenario.robot.plant == "msd" else "rad"  # the msd's q is the slider's position
    summary.update(metrics.summarize(data["t"], data["q"], data["target"], unit=unit))
    clipped = data.get("clipped_steps")
    if clipped is None:
        summary["clipped_steps"] = 0
    elif scenario.log_every == 1:
        # Steps at which at least one joint's action hit its limit.
        summary["clipped_steps"] = int(np.count_nonzero(np.any(np.diff(clipped, axis=1) > 0, axis=0)))
    else:
        # Decimated log: the largest per-joint count, a lower bound of the exact number.
        summary["clipped_steps"] = int(np.nan_to_num(clipped[:, -1]).max())
    for name in ("torque_limit_counts",):
        if name in data:
            n = scenario.num_joints
            counts = np.nan_to_num(data[name][:, -1])
            summary["effort_limited_steps"] = counts[:n].astype(int).tolist()
            summary["rate_limited_steps"] = counts[n:].astype(int).tolist()
    summary["torque_finite"] = bool(np.all(np.isfinite(data["actuation"])))
    if "sensor_health" in data:
        summary["faults"] = fault_summary(
            data["t"], data["fault_active"], data["sensor_health"], late=late_flag_window(scenario),
            kinematic_alarm=data.get("kinematic_alarm"),
        )
    summary["config"] = scenario.resolved()
    return summary


def first_run_note(scenario: Scenario) -> str | None:
    """What a first run does once before it starts to simulate, or None when there is
    nothing: numba compiling the fast blocks' kernels (10–30 s; docs/benchmarks.md,
    "Cold start") and converting the Panda's meshes (about 5 s). Shown before the progress
    bar, which otherwise seems to hang meanwhile."""
    from drake_aic.aic.fast import compiled
    from drake_aic.plants import meshes

    work = []
    if scenario.aic.blocks == "fast" and not compiled.kernels_cached():
        work.append("numba compiles the fast blocks' kernels (10–30 s)")
    if scenario.robot.plant == "panda" and not meshes.is_converted():
        work.append("the Panda's meshes are converted for Drake (about 5 s, before the run)")
    if not work:
        return None
    return f"first run: {' and '.join(work)}, once; later runs reuse them"


def simulate(scenario: Scenario, *, progress: bool = False, meshcat=None, viewer=None) -> Run:
    """Builds the scenario's diagram, simulates ``duration`` seconds (or until it stops:
    see the module docstring) and returns the Run with its status in ``run.summary``.

    Raises :class:`RunTooLarge` before simulating if the logs would exceed
    ``max_log_gib``. ``progress`` shows a bar on stderr for runs longer than a second.
    SIGINT and SIGTERM end the run with status ``interrupted`` (when called from the main
    thread; see :func:`stop_on_signals`). With a ``meshcat`` the run is drawn into it
    (see :mod:`drake_aic.viewer.scene`), paced by ``viewer.realtime_rate`` (a
    :class:`~drake_aic.viewer.scene.ViewerConfig`)."""
    from drake_aic.config.loading import check_scenario, load_scenario

    # The one validation (a name is a shipped scenario; a Scenario changed in place is checked again).
    scenario = load_scenario(scenario) if isinstance(scenario, str) else check_scenario(scenario, quiet=True)
    note = first_run_note(scenario) if progress else None  # before the build converts the meshes
    aic = build_diagram(scenario, meshcat=meshcat, viewer=viewer)
    check_run_size(aic)
    if note:  # a run refused for its size says only why (one line)
        print(f"drake-aic: {note}", file=sys.stderr, flush=True)
    context = aic.create_context()
    # Room for every sample up front: a growing log would reallocate (and briefly double).
    samples = scenario.num_steps // scenario.log_every + 2
    try:
        aic.channels.reserve(context, samples)
    except MemoryError:
        raise RunTooLarge(
            f"run size: this machine (or process limit) cannot hold {log_bytes(aic) / GIB:.2f} GiB of logs "
            f"({samples:,} samples of {len(aic.channels)} signals); allowed: less, e.g. a larger --set log_period "
            "or a shorter duration"
        ) from None
    end = scenario.num_steps * scenario.run.time_step
    with stop_on_signals(), progress_bar(end, desc=f"simulate {scenario.robot.plant}", enabled=progress) as bar:
        monitor = _Monitor(aic, context, bar)
        simulator = Simulator(aic.diagram, context)
        simulator.set_monitor(monitor)
        if meshcat is not None and viewer is not None:
            simulator.set_target_realtime_rate(viewer.realtime_rate)
        stop = None
        try:
            # Overflow on the way to a divergence is reported by the run's status, not by numpy.
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"), signals.abortable():
                simulator.Initialize()
                simulator.AdvanceTo(end)
            stop = monitor.stop
        except KeyboardInterrupt:  # a second Ctrl-C while the simulator advances: stop at once, keep the logs
            stop = StopRequest("interrupted", f"SIGINT received twice; stopped at once at t = {context.get_time():.6g} s")
        except NonFiniteSignal as e:
            stop = StopRequest("diverged", str(e))
        except RuntimeError as e:
            stop = _diverged_or_raise(aic, context, monitor.initial, e)
        if stop is None:
            bar.update_to(end)
    data = collect(aic, context)
    if stop is None:
        # A run is complete only if every logged value is finite (a NaN that no block reads,
        # e.g. the observation with controller: none, still makes the run diverged).
        first = first_non_finite(data, scenario.num_joints)
        if first is not None:
            stop = StopRequest("diverged", f"{first[1]} is non-finite at t = {first[0]:.6g} s")
    summary = summarize(scenario, data, *(("complete", "") if stop is None else (stop.status, stop.message)))
    return Run(scenario=scenario, data=data, summary=summary)


def _diverged_or_raise(aic, context, initial: dict, error: RuntimeError) -> StopRequest:
    """A block refused a value: status ``diverged`` if something in the run went non-finite
    (named from the logs or the state), else the error is internal and is raised again."""
    data = collect(aic, context)
    first = first_non_finite(data, aic.scenario.num_joints)
    states = _non_finite_states(aic, context, initial)
    reason = str(error).splitlines()[0] if str(error) else type(error).__name__
    if first is None and not states:
        if INTEGRATOR_FAILURE in str(error):
            # Drake's error-controlled integrator (the continuous state of Drake's PID) gave
            # up: a state is growing without bound faster than any step can follow.
            return StopRequest("diverged", f"the integrator failed at t = {context.get_time():.6g} s: {reason}")
        raise error
    where = f"{first[1]} is non-finite at t = {first[0]:.6g} s" if first else f"the state of {', '.join(states)} is non-finite"
    return StopRequest("diverged", f"{where}; then {reason}")


def simulate_watched(scenario, *, live: bool = False, html: str | None = None, screenshot: str | None = None,
                     config: ViewerConfig = ViewerConfig(), progress: bool = False, save=None):
    """Simulates ``scenario`` drawn into a local Meshcat; returns ``(run, meshcat)``.

    Args:
        scenario: the experiment.
        live: serve the run to browsers while it simulates (the URL goes to stderr),
            paced by ``config.realtime_rate``; otherwise it runs as fast as it goes.
        html: write the standalone replay there.
        screenshot: write a PNG of the scene at the end of the run there (headless
            Chromium, :func:`drake_aic.viewer.browser.screenshot`).
        config: frame period and pace.
        progress: a progress bar on stderr (see :func:`drake_aic.runs.simulate.simulate`).
        save: called with the run as soon as it is simulated, before the screenshot and
            the replay are written (``drake-aic simulate`` saves the run there, so a
            screenshot that fails does not lose it).
    """
    import sys
    from dataclasses import replace

    from drake_aic.network import local_meshcat

    # Drake's own "Meshcat listening ..." line is left out: a recorded run's server dies
    # with it, and a live run's URL is printed once, below.
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(max(level, logging.WARNING))
    try:
        meshcat = local_meshcat()
    finally:
        drake_log.setLevel(level)
    if live:
        print(f"Meshcat is serving the run at {meshcat.web_url()}", file=sys.stderr)
    else:  # only recorded: as fast as it goes, drawn once a replay frame
        config = replace(config, realtime_rate=0.0, publish_period=config.replay_period)
    record(meshcat, config=config, live=live or screenshot is not None)
    run = simulate(scenario, meshcat=meshcat, viewer=config, progress=progress)
    if save is not None:
        save(run)
    if screenshot is not None:
        from drake_aic.viewer.browser import screenshot as take
        from drake_aic.viewer.scene import write_page

        with tempfile.TemporaryDirectory(prefix="drake-aic-frame-") as folder:
            take(write_page(meshcat, os.path.join(folder, "last_frame.html")), screenshot)
    if html is not None:
        write_replay(meshcat, html)
    else:
        meshcat.PublishRecording()
    return run, meshcat
