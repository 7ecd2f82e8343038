"""Sweeps: a plan of typed Scenarios run on Dask distributed, results in one tidy table.

A sweep is a list of :class:`Point` (a validated :class:`~drake_aic.config.Scenario` and
the fields that vary across the sweep). :func:`grid` builds one from a base scenario and
typed axes (``{"aic.tau_inv": [1.0, 2.0], "robot.msd.mass": [1.0, 2.0]}``), every point through
the typed loader (:func:`apply`), so a wrong key or value is an error naming the field.

:class:`Runner` submits the points to a Dask cluster: by default an embedded
``LocalCluster`` with one single-threaded worker process per core (shut down after),
or an existing cluster at ``scheduler`` (``tcp://HOST:PORT``, default
``$DASK_SCHEDULER_ADDRESS``) started with ``dask scheduler`` and ``dask worker``.
Workers receive scenarios and return numbers (and, when asked, arrays); they build
their own Drake diagrams. A run that raises or diverges comes back as a row with its
``status`` and ``message``; it never ends the sweep.

:func:`run_sweep` names each run by :func:`run_id` (a content hash of its resolved
scenario and the package version) and writes ``DIR/runs/<id>.json`` as each run
finishes, so a sweep stopped with Ctrl-C and started again runs only what is missing
(``force=True`` reruns everything). The table ``DIR/results.parquet`` and
``DIR/results.csv`` has one row a run: every varied field, the seed, every metric,
status, message, wall time and versions.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import itertools
import json
import math
import os
import platform
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from drake_aic.config import Scenario, apply, json_safe

from drake_aic.runs.outputs import save_npz, write_atomic, write_table
from drake_aic.runs.status import excerpt

STATUSES = ("complete", "diverged", "error")


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


VERSION = _version("drake-aic")


# ---------------------------------------------------------------------------- plans
@dataclass(frozen=True)
class Point:
    """One run of a sweep: its scenario and the fields varied to reach it (key → value)."""

    scenario: Scenario
    varied: Mapping[str, Any] = field(default_factory=dict)


def parse_grid_axis(text: str):
    """``key=v1,v2,...`` (a command line's ``--grid``) → (key, [typed values]); the values are
    read once, as a YAML flow list (``.inf``, names and lists allowed)."""
    import yaml
    from pydrake.common.yaml import yaml_load

    from drake_aic.config.bounded import check_value_text, check_yaml_text, yaml_problem

    if not isinstance(text, str) or "=" not in text:
        raise ValueError(f"--grid: expected key=v1,v2,..., got {excerpt(text, 60)}")
    key, values = text.split("=", 1)
    key = key.strip()
    check_value_text(values, f"--grid {excerpt(key, 40)[1:-1]}")
    check_yaml_text(f"value: [{values}]", f"--grid {excerpt(key, 40)[1:-1]}", root_underscore=False, syntax=False)
    try:
        parsed = yaml_load(data=f"value: [{values}]")["value"]
    except (RuntimeError, yaml.YAMLError) as e:
        raise ValueError(f"--grid {key}: {excerpt(values, 60)} is not a comma-separated list of values "
                         f"({yaml_problem(e)})") from None
    return key, parsed


MAX_RUNS = 10_000  # runs a plan may have unless max_runs says more (--max-runs)


def plan_size(axes: Mapping[str, Sequence], *, zip_axes: bool = False, seeds: int | None = None) -> int:
    """How many runs :func:`grid` would build (computed from the axes' lengths alone)."""
    lengths = [len(v) for v in axes.values()]
    count = (lengths[0] if lengths else 1) if zip_axes else math.prod(lengths)
    return count * (seeds or 1)


def check_plan_size(count: int, max_runs: int | None, what: str, option: str = "--max-runs") -> None:
    """ValueError with the numbers and the fix when ``count`` runs exceed ``max_runs``
    (default :data:`MAX_RUNS`)."""
    limit = MAX_RUNS if max_runs is None else max_runs
    if count > limit:
        raise ValueError(f"plan size: {what} is {count:,} runs, above {option} {limit:,}; allowed: fewer values "
                         f"(or seeds), or {option} {count}")


def grid(base: Scenario, axes: Mapping[str, Sequence], *, zip_axes: bool = False, seeds: int | None = None,
         max_runs: int | None = None) -> list[Point]:
    """The points of a sweep over ``axes`` (field → values): their Cartesian product, or
    with ``zip_axes`` the i-th value of every axis together (all axes equally long).
    ``seeds`` N repeats every point with ``run.seed`` 0 … N−1 (a ``run.seed`` axis is then an error).

    The plan is sized before it is built: more than ``max_runs`` (default
    :data:`MAX_RUNS`) is refused with the numbers. A ``robot.plant`` axis is refused (the base
    scenario's gains, limits and initial state belong to its plant), and so are two
    points that are the same run (a value given twice, or ``1`` and ``1.0``)."""
    if not isinstance(axes, Mapping):
        raise ValueError(f"--grid: {excerpt(axes)} is not a mapping of fields to lists of values")
    keys = list(axes)
    for k in keys:
        if isinstance(axes[k], (str, bytes, Mapping)) or not hasattr(axes[k], "__iter__"):
            raise ValueError(f"--grid {excerpt(k, 40)}: {excerpt(axes[k])} is not a list of values; allowed: e.g. "
                             f"{{'{k}': [1.0, 2.0]}}")
    values = [list(axes[k]) for k in keys]
    for k, v in zip(keys, values):
        if len(v) == 0:
            raise ValueError(f"--grid {k}: no values given")
    if "robot.plant" in keys:
        raise ValueError(f"--grid robot.plant: a sweep runs one plant ({base.robot.plant}: its gains, limits and initial state); "
                         "allowed: one sweep per plant, each from its own shipped scenario")
    if zip_axes:
        lengths = {len(v) for v in values}
        if len(lengths) > 1:
            raise ValueError(f"--zip: every --grid needs as many values; got {dict(zip(keys, map(len, values)))}")
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
            raise ValueError(f"--seeds: {excerpt(seeds)} is not allowed; allowed: an integer >= 1")
        if "run.seed" in keys:
            raise ValueError("--seeds: 'run.seed' is also a --grid axis; use one of them")
    count = plan_size(dict(zip(keys, values)), zip_axes=zip_axes, seeds=seeds)
    sizes = " × ".join(str(len(v)) for v in values) if not zip_axes else str(len(values[0]) if values else 1)
    check_plan_size(count, max_runs, f"{sizes}{f' × {seeds} seeds' if seeds else ''}")
    combos = list(zip(*values)) if zip_axes else list(itertools.product(*values))
    if seeds is not None:
        keys = keys + ["run.seed"]
        combos = [c + (s,) for c in combos for s in range(int(seeds))]
    points, seen = [], {}
    for combo in combos:
        changes = dict(zip(keys, combo))
        scenario = apply(base, changes)
        rid = run_id(scenario)
        if rid in seen:
            raise ValueError(f"--grid: {excerpt(seen[rid])} and {excerpt(changes)} are the same run; allowed: "
                             "distinct values on every axis")
        seen[rid] = changes
        # The varied values as the scenario holds them (typed), not as they were given.
        points.append(Point(scenario, {k: _field(scenario, k) for k in keys}))
    return points


def _field(scenario: Scenario, key: str):
    value = scenario.field(key)
    return list(value) if isinstance(value, list) else value


def run_id(scenario: Scenario) -> str:
    """Content hash of the resolved scenario and the package version (16 hex digits)."""
    text = json.dumps(scenario.resolved(), sort_keys=True) + "|drake-aic " + VERSION
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------- one run (on a worker)
def metrics_of(summary: dict) -> dict:
    """The scalar metrics of a summary (per-joint counts summed over joints)."""
    out = {}
    for key, value in summary.items():
        if key == "config":
            continue
        out[key] = int(sum(value)) if isinstance(value, list) else value
    return out


def _status(summary: dict) -> tuple[str, str]:
    # simulate() may report its own status; until it does, a finished run is complete
    # unless its torque or tracking error stopped being finite.
    if "status" in summary:
        return summary["status"], summary.get("message", "")
    if not summary.get("torque_finite", True) or not math.isfinite(summary.get("mae", 0.0)):
        return "diverged", "the torque or the tracking error is not finite"
    return "complete", ""


def run_one(scenario: Scenario, keep: Sequence[str] | None = None, measure: Callable | None = None) -> dict:
    """Worker side: simulates ``scenario`` and returns ``{id, status, message, wall_time,
    metrics, data}``; ``data`` holds the arrays named in ``keep`` (``("*",)``: all,
    ``None``: none) and ``metrics`` the summary's scalars plus ``measure(run)`` if given."""
    from drake_aic.runs.simulate import simulate  # imported before the clock starts: wall_time is the run

    start = time.perf_counter()
    row = {"id": run_id(scenario), "status": "error", "message": "", "metrics": {}, "data": None, "summary": None}
    try:
        run = simulate(scenario)
        row["status"], row["message"] = _status(run.summary)
        row["summary"] = run.summary
        row["metrics"] = metrics_of(run.summary)
        if measure is not None:
            row["metrics"].update(measure(run))
        if keep is not None:
            row["data"] = run.data if tuple(keep) == ("*",) else {k: run.data[k] for k in keep if k in run.data}
    except Exception as e:  # a failed run is a row, never the end of the sweep
        row["status"], row["message"] = "error", f"{type(e).__name__}: {e}"
    row["wall_time"] = time.perf_counter() - start
    return row


# ---------------------------------------------------------------------------- the cluster
SCHEME = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$")
CONNECT_TIMEOUT = 10.0  # s to reach a scheduler before giving up
WORKER_TIMEOUT = 30.0  # s a cluster may have no worker (none joined yet, or the last one died)


class ClusterError(ValueError):
    """The cluster cannot run the sweep (unreachable, invalid address, no workers): one line."""


def check_scheduler_address(address: str, option: str = "--scheduler") -> str:
    """``address`` if it reads as a Dask scheduler address (``tcp://HOST:PORT``); ClusterError otherwise."""
    match = SCHEME.match(address.strip()) if isinstance(address, str) else None
    if match is None or not 0 < int(match.group(3)) < 65536:
        raise ClusterError(f"{option}: {excerpt(address)} is not a scheduler address; allowed: tcp://HOST:PORT "
                           "(e.g. tcp://127.0.0.1:8786, as `dask scheduler` prints it)")
    return address.strip()


def check_workers(workers, option: str = "--workers"):
    """``workers`` (None: one per core) if it is a whole number >= 1; ValueError otherwise."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"{option}: {excerpt(workers)} is not allowed; allowed: a whole number >= 1")
    return int(workers)


class Runner:
    """A Dask client on an embedded LocalCluster (default) or an existing scheduler.

    Use as a context manager; ``submit`` returns a Dask future of :func:`run_one`'s dict.
    Identical submissions (same scenario, keep and measure) share one future. An address
    that does not parse, or a scheduler that does not answer within ``connect_timeout``
    seconds, is a :class:`ClusterError` (one line)."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, *,
                 connect_timeout: float = CONNECT_TIMEOUT, worker_timeout: float = WORKER_TIMEOUT):
        from distributed import Client, LocalCluster

        workers = check_workers(workers)
        scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
        self.worker_timeout = float(worker_timeout)
        self._cluster = None
        if scheduler is None:
            n = workers or os.cpu_count() or 1
            self._cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0", memory_limit=0
            )
            self.client = Client(self._cluster)
        else:
            address = check_scheduler_address(scheduler)
            try:
                self.client = Client(address, timeout=connect_timeout)
            except (OSError, TimeoutError) as e:
                reason = str(e).splitlines()[0] if str(e) else type(e).__name__
                raise ClusterError(f"--scheduler: cannot reach {address} within {connect_timeout:g} s ({excerpt(reason)}); "
                                   "allowed: the address of a running scheduler (dask scheduler --host HOST --port PORT)"
                                   ) from None
        self.address = self.client.scheduler.address

    @property
    def embedded(self) -> bool:
        return self._cluster is not None

    def workers(self) -> int:
        """How many workers the scheduler has now (0 also when it cannot be asked)."""
        try:
            return len(self.client.nthreads())
        except Exception:  # a scheduler that went away answers nothing
            return 0

    def wait(self, futures, on_done, *, stop=None, poll: float = 0.2) -> list:
        """Calls ``on_done(future)`` for each future as it finishes, until all are done, or
        ``stop()`` returns true, or the cluster has had no worker for ``worker_timeout``
        seconds. Returns the futures not done (empty when all finished); ``self.why``
        says why it stopped early (None when all finished)."""
        from distributed import as_completed

        self.why = None
        unique = list({f.key: f for f in futures}.values())
        pending = {f.key for f in unique}
        queue = as_completed(unique)
        without_workers = None
        last_check = 0.0
        while pending:
            if stop is not None and stop():
                self.why = "interrupted"
                break
            batch = queue.next_batch(block=False) if queue.has_ready() else []
            for future in batch:
                pending.discard(future.key)
                on_done(future)
            if batch:
                continue
            now = time.monotonic()
            if now - last_check >= 1.0:
                last_check = now
                if self.workers() == 0:
                    without_workers = without_workers or now
                    if now - without_workers >= self.worker_timeout:
                        self.why = (f"the cluster at {self.address} has had no worker for {self.worker_timeout:g} s "
                                    "(none joined, or the last one died)")
                        break
                else:
                    without_workers = None
            time.sleep(poll)
        return [f for f in unique if f.key in pending]

    @staticmethod
    def key(scenario: Scenario, *, keep=None, measure=None) -> str:
        """The task's key: the run id and a tag of what it brings back (``keep``, ``measure``)."""
        tag = hashlib.sha256(repr((tuple(keep) if keep is not None else None, getattr(measure, "__qualname__", None))).encode())
        return f"run-{run_id(scenario)}-{tag.hexdigest()[:8]}"

    def submit(self, scenario: Scenario, *, keep=None, measure=None, priority: int = 0, key: str | None = None):
        """The future of one run; ``key``: :meth:`key` of the same arguments, if the caller has it."""
        key = key or self.key(scenario, keep=keep, measure=measure)
        return self.client.submit(run_one, scenario, keep, measure, key=key, priority=priority, pure=False)

    def map(self, scenarios, *, keep=None, measure=None, progress: str | None = None, store=None) -> list[dict]:
        """Runs every scenario; returns their rows in order (a progress bar if ``progress``
        names it). ClusterError if the cluster loses every worker before they are done.
        With ``store`` (a :class:`drake_aic.runs.store.RunStore`) a run it holds is read back
        instead of run, and every finished run that did not fail is kept there as it finishes,
        so a study stopped and started again runs only what is missing."""
        scenarios = list(scenarios)
        keys = [self.key(s, keep=keep, measure=measure) for s in scenarios]
        rows, todo = {}, {}
        for key, s in zip(keys, scenarios):
            if key in rows:
                continue
            rows[key] = store.get(key, arrays=True) if store is not None else None
            if rows[key] is None:
                todo[key] = s
        futures = [self.submit(s, keep=keep, measure=measure, key=key) for key, s in todo.items()]
        with _Progress(len(rows), progress, initial=len(rows) - len(futures)) as bar:
            def done(future):
                row = rows[future.key] = row_of(future)
                if store is not None and row["status"] != "error":
                    store.put(future.key, {k: v for k, v in row.items() if k != "data"}, row.get("data"))
                bar.update(row["status"])

            left = self.wait(futures, done)
        if left:
            raise ClusterError(f"{len(left)} of {len(futures)} runs not done: {self.why}")
        return [rows[key] for key in keys]

    def close(self):
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def row_of(future) -> dict:
    """The row of a finished future: :func:`run_one`'s dict, or an ``error`` row when the
    task itself failed (its worker died too often: KilledWorker; or it was cancelled)."""
    try:
        return future.result()
    except Exception as e:
        rid = future.key.split("-")[1] if future.key.count("-") >= 2 else future.key
        reason = str(e).splitlines()[0] if str(e) else ""
        return {"id": rid, "status": "error", "message": excerpt(f"{type(e).__name__}: {reason}", 300),
                "metrics": {}, "data": None, "summary": None, "wall_time": float("nan")}


class _Progress:
    """tqdm bar of runs done (failed ones counted in the postfix) with the ETA; off if desc is None."""

    def __init__(self, total: int, desc: str | None, initial: int = 0):
        self.failed = 0
        self.bar = None
        if desc is not None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="run", dynamic_ncols=True)
            self.bar.set_postfix(failed=0)

    def update(self, status: str):
        self.failed += status != "complete"
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, refresh=False)
            self.bar.update(1)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()


def simulate_many(scenarios, max_workers: int | None = None, *, keep=None, runner: Runner | None = None,
                  store=None) -> list:
    """simulate() over many scenarios on the sweep runner (an embedded cluster of
    ``max_workers`` processes, default one per core, or ``runner``); the Runs in the order
    given. ``keep`` names the arrays each Run brings back (default: all); summaries are
    always complete. A run that fails raises RuntimeError naming it (use :func:`run_sweep`
    to keep going past failures). ``store``: a :class:`drake_aic.runs.store.RunStore` that
    keeps each run as it finishes and gives back those an earlier start left (see
    :meth:`Runner.map`)."""
    from drake_aic.runs.simulate import Run

    scenarios = list(scenarios)
    if not scenarios:
        return []
    own = runner is None
    runner = runner or Runner(workers=min(max_workers or os.cpu_count() or 1, len(scenarios)))
    try:
        rows = runner.map(scenarios, keep=("*",) if keep is None else tuple(keep), store=store)
    finally:
        if own:
            runner.close()
    for scenario, row in zip(scenarios, rows):
        if row["status"] == "error":
            raise RuntimeError(f"run {row['id']} ({scenario.robot.plant}) failed: {row['message']}")
    return [Run(scenario=s, data=row["data"], summary=row["summary"]) for s, row in zip(scenarios, rows)]


# ---------------------------------------------------------------------------- sweeps on disk
def _save_row(out_dir: str, point: Point, row: dict) -> None:
    runs = os.path.join(out_dir, "runs")
    if row["data"] is not None:
        save_npz(os.path.join(runs, f"{row['id']}.npz"), row["data"])
    record = {k: row[k] for k in ("id", "status", "message", "wall_time", "metrics")}
    record["varied"] = dict(point.varied)
    record["scenario"] = point.scenario.resolved()
    record["versions"] = versions()

    def write(p):
        with open(p, "w") as f:
            json.dump(json_safe(record), f, indent=1)

    write_atomic(os.path.join(runs, f"{row['id']}.json"), write)


def versions() -> dict:
    return {"drake_aic": VERSION, "drake": _version("drake"), "python": platform.python_version()}


def _done(out_dir: str, rid: str, trajectory: bool) -> dict | None:
    path = os.path.join(out_dir, "runs", f"{rid}.json")
    if not os.path.isfile(path) or (trajectory and not os.path.isfile(path[:-5] + ".npz")):
        return None
    try:
        with open(path) as f:
            record = json.load(f)
    except (OSError, ValueError):
        record = None
    # A record that cannot be read (truncated by hand, another program's file) is run again.
    if not isinstance(record, dict) or not _RECORD_KEYS <= set(record) or record.get("id") != rid:
        return None
    return record


_RECORD_KEYS = {"id", "status", "message", "wall_time", "metrics", "varied", "scenario", "versions"}


def _cell(value):
    """A table cell: a one-element list is its element; ``"inf"`` strings become floats."""
    if isinstance(value, list) and len(value) == 1:
        value = value[0]
    if isinstance(value, str) and value in ("inf", "-inf", "nan"):
        return float(value)
    if isinstance(value, list):
        return json.dumps(value)
    return value


def table(records: list[dict], varied: Sequence[str]):
    """The tidy pandas table of run records (one row a run)."""
    import pandas as pd

    rows = []
    for r in records:
        row = {"run_id": r["id"]}
        for key in varied:
            row[key] = _cell(r["varied"][key])
        row["seed"] = r["scenario"]["run"]["seed"]
        row.update({k: _cell(v) for k, v in r["metrics"].items()})
        row.update(status=r["status"], message=r["message"], wall_time=r["wall_time"])
        row.update({f"version_{k}": v for k, v in r["versions"].items()})
        rows.append(row)
    if not rows:  # the header alone, so an empty table reads back (pandas cannot read a 1-byte CSV)
        return pd.DataFrame(columns=["run_id", *varied, "seed", "status", "message", "wall_time"])
    return pd.DataFrame(rows)


def run_sweep(points: Sequence[Point], out_dir: str, *, runner: Runner | None = None, scheduler: str | None = None,
              workers: int | None = None, keep_trajectory: bool = False, force: bool = False,
              progress: bool | str = True, worker_timeout: float = WORKER_TIMEOUT, measure: Callable | None = None):
    """Runs ``points`` (skipping runs already in ``out_dir`` unless ``force``), writes
    ``results.parquet`` and ``results.csv`` and returns the table. ``measure(run)`` (a
    module-level function, run on the worker) adds its metrics to each run's record;
    ``progress`` a string names the progress bar.

    ``out_dir`` is locked for the sweep (a second writer is refused). SIGINT or SIGTERM
    stop it: the runs not started are cancelled and the tables are written with the rows
    done (also when the cluster has had no worker for ``worker_timeout`` seconds). The
    table's ``attrs`` say why it stopped early (``"stopped"``: None when every run
    finished), which signal arrived (``"signal"``), and how many runs were ``"reused"``
    (found in ``out_dir``) and how many ``"ran"`` now. The CSV and the parquet file come
    from the one DataFrame and are committed together (:func:`drake_aic.runs.outputs.write_table`)."""
    from drake_aic.runs import signals
    from drake_aic.runs.outputs import lock_folder, recover

    runs_dir = os.path.join(out_dir, "runs")
    os.makedirs(runs_dir, exist_ok=True)
    varied = list(dict.fromkeys(k for p in points for k in p.varied if k != "run.seed"))
    ids = [run_id(p.scenario) for p in points]
    why = None
    with lock_folder(out_dir), signals.stop_on_signals() as received:
        recover(runs_dir, locked=True)
        records = {} if force else {i: r for i in ids if (r := _done(out_dir, i, keep_trajectory)) is not None}
        todo = {i: p for i, p in zip(ids, points) if i not in records}
        reused = len(records)
        own = runner is None and todo
        try:
            if todo and not signals.stop_requested():
                runner = runner or Runner(scheduler, workers, worker_timeout=worker_timeout)
                keep = ("*",) if keep_trajectory else None
                futures = [runner.submit(p.scenario, keep=keep, measure=measure) for p in todo.values()]
                desc = progress if isinstance(progress, str) else ("sweep" if progress else None)
                with _Progress(len(set(ids)), desc, initial=len(records)) as bar:
                    def done(future):
                        row = row_of(future)
                        _save_row(out_dir, todo[row["id"]], row)
                        records[row["id"]] = _done(out_dir, row["id"], False)
                        bar.update(row["status"])

                    left = runner.wait(futures, done, stop=signals.stop_requested)
                    why = runner.why
                    for future in left:
                        future.cancel()
            elif todo:
                why = "interrupted"
        finally:
            if own and runner is not None:
                runner.close()
            # The varied values of this sweep's points (a record made by another sweep may name others).
            with signals.deferred_signals():
                point_of = dict(zip(ids, points))
                result = table([dict(records[i], varied=dict(point_of[i].varied)) for i in dict.fromkeys(ids)
                                if records.get(i) is not None], varied)
                write_table(result, out_dir, "results")
        result.attrs.update(stopped=why, signal=received(), planned=len(set(ids)), reused=reused,
                            ran=sum(r is not None for r in records.values()) - reused)
    return result
