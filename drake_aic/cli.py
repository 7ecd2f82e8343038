"""The ``drake-aic`` command line: simulate, diagram, sweep, reproduce, demo, bench, drive, sim-driver.

Exit codes: 0 a complete run (or a command that did its work), 1 an internal error (with
its traceback), 2 a user mistake (one line on stderr naming the file, field or option and
what is allowed; no traceback), 3 a diagram written only as .dot (Graphviz missing),
4 a run that diverged, 5 a run stopped by a fault, 130 / 143 a run interrupted by
SIGINT / SIGTERM (its logs saved). See docs/reference.md, "Runs, statuses and exit codes".
"""

import argparse
import os
import shutil
import signal
import sys
import tempfile
import warnings

from drake_aic.config import ScenarioWarning, load_scenario, shipped_scenarios
from drake_aic.runs.status import excerpt

REPO_DIAGRAMS = "diagrams"
QUICK_DEMO_SECONDS = 3.0  # demo --quick: the first seconds of the pick-and-place
EXIT_CODES = {"complete": 0, "diverged": 4, "fault_stopped": 5}
DEMO_FILES = (
    "trajectory.npz", "scenario.yaml", "summary.json", "pick_and_place.png", "panda_diagram.svg", "panda_diagram.dot", "pick_and_place.html"
)


#: How long ``bench --quick`` takes (the README says the same).
BENCH_QUICK_MINUTES = "a few minutes on a quiet 2-core machine, far longer on a loaded one"


def _version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("drake-aic")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


class UserError(Exception):
    """A mistake in what the user asked for: reported in one line, exit code 2."""


def _as_user_error(function, *args, **kwargs):
    """``function(...)``, its ValueError (the project's "bad input" error) made a UserError."""
    try:
        return function(*args, **kwargs)
    except ValueError as e:
        raise UserError(str(e)) from None


def _scenario(args):
    if args.scenario not in shipped_scenarios() and not os.path.isfile(args.scenario):
        raise UserError(f"scenario: '{args.scenario}' is neither a shipped scenario nor a YAML file; allowed: "
                        f"{', '.join(shipped_scenarios())} or the path of a YAML file")
    return _as_user_error(load_scenario, args.scenario, args.set, config_file=args.config)


def _scenario_name(scenario_arg: str) -> str:
    """``msd`` for ``msd``, ``my_arm`` for ``configs/my_arm.yaml``: the default output folder's name."""
    return os.path.splitext(os.path.basename(scenario_arg))[0]


def _print_summary(summary, out_dir):
    """Two lines: the status and the headline metrics (every number is in summary.json)."""
    s = summary
    over = next((f" ({s[k]:.4g} {k.split('_')[-1]})" for k in ("overshoot_rad", "overshoot_m") if k in s), "")
    print(f"{s['status']}: {s['message']}")
    print(f"MAE {s['mae']:.4g}, overshoot {s['overshoot']:.4g}{over}, settling time {s['settling_time']:.4g} s, "
          f"final error {s['final_error']:.4g} (every number: {os.path.join(out_dir, 'summary.json')})")


def _exit_code(status: str, signum) -> int:
    """The exit code of a finished run; a signal that arrived while saving is reported too."""
    if status == "interrupted":
        return 128 + (signum or signal.SIGINT)
    if signum is not None:
        print(f"drake-aic: {signal.Signals(signum).name} received while saving; the run was saved first", file=sys.stderr)
        return 128 + signum
    return EXIT_CODES[status]


def _report_status(run):
    if run.status != "complete":
        print(f"drake-aic: run {run.status}: {run.summary['message']}", file=sys.stderr)


def _simulate(scenario, quiet: bool, save=None, **watch):
    """simulate(), or simulate_watched() when ``watch`` (live/html/screenshot/config) is
    given; ``save(run)`` is called as soon as the run is simulated (before the screenshot
    and the replay, which may fail)."""
    from drake_aic.runs.simulate import RunTooLarge, simulate

    try:
        if watch:
            from drake_aic.runs.simulate import simulate_watched

            return simulate_watched(scenario, progress=not quiet, save=save, **watch)[0]
        run = simulate(scenario, progress=not quiet)
    except RunTooLarge as e:
        raise UserError(str(e)) from None
    if save is not None:
        save(run)
    return run


def _watch_options(args) -> dict:
    """The Meshcat options of ``simulate`` (empty when the run is not watched)."""
    if args.fast and not args.meshcat:
        raise UserError("--fast: only with --meshcat (it lifts the live view's real-time pace; runs not watched live "
                        "are never paced)")
    if not (args.meshcat or args.html or args.screenshot):
        return {}
    from drake_aic.runs.outputs import check_out_file
    from drake_aic.viewer.scene import ViewerConfig

    for option, path, extensions in (("--html", args.html, (".html",)), ("--screenshot", args.screenshot, (".png",))):
        if path is not None:
            _as_user_error(check_out_file, path, option, extensions)
    config = ViewerConfig(realtime_rate=0.0 if args.fast else 1.0)
    return dict(live=args.meshcat, html=args.html, screenshot=args.screenshot, config=config)


def cmd_simulate(args):
    from drake_aic.runs.outputs import check_out_dir, lock_folder
    from drake_aic.runs.simulate import stop_on_signals

    scenario = _scenario(args)
    args.out = args.out or os.path.join("out", _scenario_name(args.scenario))
    _as_user_error(check_out_dir, args.out)
    watch = _watch_options(args)
    saved = []

    def save(run):
        run.save(args.out)
        saved.append(run)

    # The folder is locked before the run, so a second writer is refused before it simulates.
    with lock_folder(args.out), stop_on_signals() as received:
        try:
            run = _simulate(scenario, args.quiet, save=save, **watch)
        except (OSError, RuntimeError) as e:
            if not saved:
                raise
            # The screenshot or the replay failed after the run was saved.
            option = "--screenshot" if args.screenshot else "--html"
            print(f"drake-aic: {option}: {str(e).splitlines()[0]}; the run was saved in {args.out}", file=sys.stderr)
            return 3
    _print_summary(run.summary, args.out)
    written = [os.path.join(args.out, name) for name in ("trajectory.npz", "scenario.yaml", "summary.json")]
    written += [p for p in (args.html, args.screenshot) if p]
    print(f"wrote {', '.join(written)} (status {run.status})")
    _report_status(run)
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat keeps serving the replay; press Enter to quit. ")
    return _exit_code(run.status, received())


def cmd_diagram(args):
    from drake_aic.runs.diagram import build_diagram
    from drake_aic.analysis.export import export_diagram
    from drake_aic.runs.outputs import check_out_file

    scenario = _scenario(args)
    _as_user_error(check_out_file, args.out)
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".dot", ".svg", ".png"):
        raise UserError(f"--out: {excerpt(args.out, 60)} has {'no extension' if not ext else f'the extension {ext!r}, which is not supported'}; "
                        "allowed: a file ending in .dot, .svg or .png")
    aic = build_diagram(scenario, loggers=False)
    try:
        written = _as_user_error(export_diagram, aic.diagram, args.out, max_depth=args.max_depth)
    except RuntimeError as e:
        print(f"wrote {os.path.splitext(args.out)[0]}.dot; {e}", file=sys.stderr)
        return 3
    print("wrote " + ", ".join(written))
    return 0


def cmd_reproduce(args):
    from drake_aic.runs.outputs import check_out_dir

    _as_user_error(check_out_dir, args.out)
    protocol_only = [o for o, given in (("--profile", args.profile), ("--report-only", args.report_only),
                                         ("--collect", args.collect)) if given]
    if protocol_only and args.study != "protocol":
        raise UserError(f"reproduce {args.study}: {' and '.join(protocol_only)} only with reproduce protocol")

    if args.study in ("stability", "faults"):
        # These two studies have no quick mode; the stability maps run on local processes.
        unsupported = [o for o, given in (("--quick", args.quick), ("--scheduler", args.scheduler and args.study == "stability"))
                       if given]
        if unsupported:
            raise UserError(f"reproduce {args.study}: {' and '.join(unsupported)} not supported; allowed: --workers N"
                            + ("" if args.study == "stability" else " and --scheduler"))
    if args.study == "stability":
        from drake_aic.experiments.stability import reproduce

        markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), "stability.md")
        reproduce(args.out, markdown, workers=args.workers or 2)
        print(f"wrote figures and tables into {args.out} and {markdown}")
        return
    if args.study == "robots":
        from drake_aic.experiments.robots_report import reproduce as reproduce_robots

        markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), "robots.md")
        reproduce_robots(args.out, markdown, workers=args.workers, scheduler=args.scheduler, quick=args.quick)
        print(f"wrote figures into {args.out} and {markdown}")
        return
    if args.study == "controllers":
        from drake_aic.experiments.controllers import reproduce as reproduce_controllers

        markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), "controllers.md")
        reproduce_controllers(args.out, markdown, workers=args.workers or 2, quick=args.quick)
        print(f"wrote figures and tables into {args.out} and {markdown}")
        return
    if args.study == "protocol":
        from drake_aic.experiments.protocol import main as protocol_main

        argv = ["--out", args.out] + (["--quick"] if args.quick else []) + (["--report-only"] if args.report_only else [])
        argv += (["--workers", str(args.workers)] if args.workers else []) + (["--profile", args.profile] if args.profile else [])
        argv += (["--collect"] if args.collect else []) + (["--scheduler", args.scheduler] if args.scheduler else [])
        protocol_main(argv)
        return
    if args.study == "faults":
        from drake_aic.experiments.faults import reproduce as reproduce_faults

        markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), "faults.md")
        _as_user_error(reproduce_faults, args.out, markdown, workers=args.workers or 2, scheduler=args.scheduler)
        print(f"wrote figures into {args.out} and {markdown}")
        return
    report = {"msd": "msd.md", "panda": "results.md", "fidelity": "fidelity.md", "tau": "tau.md"}[args.study]
    markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), report)
    if args.study == "msd":
        from drake_aic.experiments.msd import reproduce
    elif args.study == "fidelity":
        from drake_aic.experiments.fidelity import reproduce
    elif args.study == "tau":
        from drake_aic.experiments.tau import reproduce
    else:
        from drake_aic.experiments.panda_report import reproduce
    reproduce(args.out, markdown, workers=args.workers, scheduler=args.scheduler, quick=args.quick)
    print(f"wrote figures into {args.out} and {markdown}")


def cmd_demo(args):
    """The README's main demo: the Panda pick-and-place with updates (the paper's method)."""
    from drake_aic.runs.diagram import build_diagram
    from drake_aic.experiments.figures import plot_pick_and_place
    from drake_aic.experiments.panda import demo_scenario
    from drake_aic.analysis.export import export_diagram
    from drake_aic.runs.metrics import mae
    from drake_aic.runs import outputs
    from drake_aic.runs.simulate import stop_on_signals

    _as_user_error(outputs.check_out_dir, args.out, files=DEMO_FILES)
    scenario = demo_scenario()
    if args.quick:
        scenario = scenario.replace({"run.duration": QUICK_DEMO_SECONDS})
    print(f"Simulating {scenario.run.duration:g} s of Panda pick-and-place with the AIC learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹ ...")
    figure = os.path.join(args.out, "pick_and_place.png")
    replay = os.path.join(args.out, "pick_and_place.html")
    failed = []
    with outputs.lock_folder(args.out), stop_on_signals() as received, \
            tempfile.TemporaryDirectory(prefix="drake-aic-demo-") as staging:
        # The replay is recorded during the run, staged, and moved in with the other files.
        staged_replay = os.path.join(staging, "pick_and_place.html")
        run = _simulate(scenario, args.quiet, html=staged_replay)
        # One commit: the whole demo replaces the previous one (summary.json moves in last).
        with outputs.run_folder(args.out, legacy=DEMO_FILES) as stage:
            shutil.move(staged_replay, os.path.join(stage, "pick_and_place.html"))
            run.save_trajectory(os.path.join(stage, "trajectory.npz"))
            try:  # a figure that fails does not lose the run: it is saved without it
                outputs.write_atomic(os.path.join(stage, "pick_and_place.png"), lambda tmp: plot_pick_and_place(run, tmp))
            except Exception as e:
                failed.append(f"the figure failed ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})")
            try:
                diagram_files = export_diagram(build_diagram(scenario, loggers=False).diagram,
                                               os.path.join(stage, "panda_diagram.svg"))
            except RuntimeError as e:
                diagram_files = [os.path.join(stage, "panda_diagram.dot")]
                print(e, file=sys.stderr)
            diagram_files = [os.path.join(args.out, os.path.basename(p)) for p in diagram_files]
            run.write_scenario(stage)
            outputs.write_json(os.path.join(stage, outputs.SUMMARY), run.summary_for_file())
    q, target = run.data["q"], run.data["target"]
    print("\n| joint | MAE (rad) |\n|---|---|")
    for j in range(q.shape[0]):
        print(f"| {j + 1} | {mae(q[j], target[j]):.4f} |")
    print(f"| all | {run.summary['mae']:.4f} |")
    print(
        f"\novershoot {run.summary['overshoot']:.3f}, settling time {run.summary['settling_time']:.2f} s, "
        f"final error {run.summary['final_error']:.4f} rad, effort-limited steps {sum(run.summary.get('effort_limited_steps', [0]))}"
    )
    print(
        f"\nwrote {os.path.join(args.out, 'trajectory.npz')}, {os.path.join(args.out, 'summary.json')}, {figure}, "
        + ", ".join(diagram_files)
        + f", {replay} (the run in Meshcat: open it in a browser; magenta ghost = belief μ, green = goal μ_d; the page has a legend)"
    )
    _report_status(run)
    if failed:
        print(f"drake-aic: {'; '.join(failed)}; the run was saved without it", file=sys.stderr)
        return 1
    return _exit_code(run.status, received())


def cmd_sweep(args):
    from drake_aic.runs.outputs import check_out_dir
    from drake_aic.runs.sweep import check_scheduler_address, grid, parse_grid_axis, run_sweep

    axes = dict(_as_user_error(parse_grid_axis, g) for g in args.grid)
    if len(axes) != len(args.grid):
        raise UserError("--grid: each key may be given once")
    base = _scenario(args)
    points = _as_user_error(grid, base, axes, zip_axes=args.zip, seeds=args.seeds, max_runs=args.max_runs)
    _as_user_error(check_out_dir, args.out, files=("results.csv", "results.parquet"))
    if args.scheduler is not None:
        _as_user_error(check_scheduler_address, args.scheduler)
    result = _as_user_error(run_sweep, points, args.out, scheduler=args.scheduler, workers=args.workers,
                            keep_trajectory="trajectory" in args.keep, force=args.force,
                            worker_timeout=args.worker_timeout, progress=not args.quiet)
    counts = result["status"].value_counts().to_dict() if len(result) else {}
    print(f"{len(result)} of {result.attrs['planned']} runs ({', '.join(f'{v} {k}' for k, v in counts.items()) or 'none'}): "
          f"{result.attrs.get('reused', 0)} reused from {os.path.join(args.out, 'runs')}, {result.attrs.get('ran', 0)} ran; "
          f"wrote {os.path.join(args.out, 'results.parquet')} and {os.path.join(args.out, 'results.csv')}")
    if result.attrs["signal"] is not None:
        print(f"drake-aic: sweep interrupted ({signal.Signals(result.attrs['signal']).name}); the same command "
              "resumes it", file=sys.stderr)
        return 128 + result.attrs["signal"]
    if result.attrs["stopped"] is not None:
        print(f"drake-aic: sweep stopped: {result.attrs['stopped']}; the rows done are written, and the same command "
              "resumes it", file=sys.stderr)
        return 1
    return 0 if counts.get("complete", 0) == len(result) else 1


def cmd_bench(args):
    from drake_aic.bench.run import main as bench_main
    from drake_aic.runs.outputs import check_out_dir

    if args.render is not None:
        from drake_aic.bench.report import render_saved

        if args.quick or args.out is not None or args.check or args.redo is not None:
            raise UserError("bench --render: only --report goes with it (it measures nothing and writes growth.png "
                            "beside the file)")
        if not os.path.isfile(args.render):
            raise UserError(f"bench --render: no file {args.render}")
        print(f"wrote {_as_user_error(render_saved, args.render, args.report)}")
        return 0
    if args.redo is not None:
        from drake_aic.bench.run import redo

        if args.quick or args.check:
            raise UserError("bench --redo: only --out and --report go with it (it measures with the saved run's settings)")
        items = [i.strip() for i in args.redo.split(",") if i.strip()]
        print(f"wrote {_as_user_error(redo, args.out or os.path.join('out', 'bench'), items, args.report)}")
        return 0
    if args.out is not None:
        _as_user_error(check_out_dir, args.out)
    return bench_main(out_dir=args.out, report=args.report, quick=args.quick, check=args.check)


def cmd_stability(args):
    """The closed loop linearized at the goal over a grid: table, eigenvalues, heatmaps."""
    from drake_aic.analysis import stability as st
    from drake_aic.runs.outputs import check_out_dir
    from drake_aic.analysis.stability_maps import write_maps

    base = _scenario(args)
    grid = _as_user_error(st.parse_grid, args.grid)
    _as_user_error(check_out_dir, args.out)
    workers = args.workers or os.cpu_count() or 1
    rows, eigen = _as_user_error(st.stability_map, base, grid, workers=workers, eigenvalues=True, max_runs=args.max_runs)
    written = st.write_table(rows, args.out) + st.write_table(eigen, args.out, "eigenvalues")
    maps = write_maps(rows, grid, args.out, title=_scenario_name(args.scenario))
    written += maps
    if not args.quiet:
        print(f"{st.LEARNER_NOTE}; {st.LIMITS_NOTE}")
        for r in rows[:20]:
            varied = ", ".join(f"{k} = {r[k]:g}" for k in grid)
            print(
                f"{varied or args.scenario}: ρ = {r['spectral_radius']:.6f} ({'stable' if r['stable'] else 'UNSTABLE'}), "
                f"slowest mode {r['slowest_rate']:+.3f} 1/s at {r['slowest_frequency_hz']:.2f} Hz (joint {r['slowest_dominant_joint']})"
            )
        if len(rows) > 20:
            print(f"... {len(rows) - 20} more rows")
    if not maps:
        print(f"no heatmap: it needs two --grid axes (its x and y), and {len(grid)} "
              f"{'was' if len(grid) == 1 else 'were'} given; the spectral radius of each point is in stability.csv")
    print("wrote " + ", ".join(written))


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive(text: str) -> int:
    """A worker count: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{excerpt(text)} is not a whole number; allowed: 1, 2, ...") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; allowed: a whole number >= 1")
    return value


def _seconds(text: str) -> float:
    """A timeout: a number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{excerpt(text)} is not a number; allowed: seconds > 0") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"{value:g} is not allowed; allowed: 0 < seconds < inf")
    return value


def _depth(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not an integer; allowed: 0, 1, 2, ...") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; allowed: 0 (the diagram alone), 1, 2, ...")
    return value


def build_parser():
    parser = _Parser(prog="drake-aic", description="Active inference controllers as Drake systems.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def scenario_args(p):
        p.add_argument("scenario", metavar="SCENARIO",
                       help=f"a shipped scenario ({', '.join(shipped_scenarios())}) or the path of a YAML scenario file")
        p.add_argument("--config", help="YAML file whose fields override the scenario")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one field (YAML value)")

    def quiet_arg(p, what="no progress bar on stderr"):
        p.add_argument("--quiet", action="store_true", help=what)

    def workers_arg(p, what="worker processes", default="one per core"):
        p.add_argument("--workers", type=_positive, default=None, help=f"{what} (default: {default})")

    p = sub.add_parser("simulate", help="run a scenario; write trajectory.npz and summary.json")
    scenario_args(p)
    p.add_argument("--out", default=None, help="output folder (default out/SCENARIO, e.g. out/msd; a previous run "
                   "in it is replaced)")
    quiet_arg(p)
    p.add_argument("--meshcat", action="store_true", help="watch the run live in Meshcat (prints its URL)")
    p.add_argument("--fast", action="store_true", help="with --meshcat: do not pace the run to real time")
    p.add_argument("--html", metavar="FILE", help="write a standalone Meshcat replay (one HTML file)")
    p.add_argument("--screenshot", metavar="PNG", help="write a picture of the scene at the end (headless Chromium)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("diagram", help="export the scenario's diagram (.dot always; .svg/.png with Graphviz)")
    scenario_args(p)
    p.add_argument("--out", required=True, help="file: .dot, .svg or .png")
    p.add_argument("--max-depth", type=_depth, default=2,
                   help="subdiagram depth to expand (default 2: the AIC's blocks inside AicController)")
    p.set_defaults(func=cmd_diagram)

    p = sub.add_parser("reproduce", help="regenerate the paper's figures (msd), tables (panda), the robot-fidelity study, "
                       "the τ⁻¹ study, the stability maps, the fault study, the controller comparison or the protocol study")
    p.add_argument("study", choices=["msd", "panda", "fidelity", "tau", "stability", "faults", "robots", "controllers",
                                     "protocol"],
                   help="msd: the paper's mass-spring-damper figures; panda: Tables I-III and Fig. 6; fidelity: those "
                   "tables under the real robot's imperfections; tau: the τ⁻¹ learning study; stability: the maps of "
                   "the linearized loop; faults: the sensor-fault study; robots: the AIC on other arms; controllers: "
                   "the AIC, the u-AIC and the MRAC compared; protocol: the paper's protocol tested (time base, controls "
                   "for learning, seeds, held-out rates, reflected inertia)")
    p.add_argument("--out", required=True, help="figure folder; the report goes beside it (msd.md / results.md / "
                   "fidelity.md / tau.md / stability.md / faults.md / controllers.md / protocol.md)")
    p.add_argument("--quick", action="store_true", help="short runs and small grids to check the pipeline (not the results)")
    workers_arg(p, "worker processes of the embedded cluster", "one per core; 2 for stability, faults and controllers")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default $DASK_SCHEDULER_ADDRESS, else an embedded LocalCluster)")
    p.add_argument("--profile", choices=["core", "reduced"], default=None,
                   help="protocol only: a smaller run of its plan (default: the full plan)")
    p.add_argument("--report-only", action="store_true", help="protocol only: re-render the report from --out's table")
    p.add_argument("--collect", action="store_true",
                   help="protocol only: run nothing, the report from the runs already under --out/sweep")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("stability", help="the closed loop linearized at the goal: spectral radius over a grid")
    scenario_args(p)
    p.add_argument(
        "--grid", action="append", default=[], metavar="KEY=V1,V2,...",
        help="values of one scenario field (repeat for more axes; the first two are the heatmap's)",
    )
    workers_arg(p, "processes for the linearizations")
    p.add_argument("--max-runs", type=_positive, default=None, metavar="N",
                   help="refuse a grid of more points than this (default 10000); the plan is sized before it is built")
    p.add_argument("--out", required=True, help="folder for stability.csv, eigenvalues.csv and the heatmaps")
    quiet_arg(p, "print only the files written (not the spectral radius of each point)")
    p.set_defaults(func=cmd_stability)

    p = sub.add_parser("demo", help="Panda pick-and-place with hyperparameter updates: MAE table, figure, diagram")
    p.add_argument("--out", default="out/demo", help="output folder (default %(default)s; a previous demo in it is "
                   "replaced)")
    quiet_arg(p)
    p.add_argument("--quick", action="store_true", help=f"only the first {QUICK_DEMO_SECONDS:g} s (a check, not the demo)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("sweep", help="run a grid of scenarios on Dask; write DIR/results.parquet and results.csv")
    scenario_args(p)
    p.add_argument("--grid", action="append", default=[], required=True, metavar="KEY=V1,V2,...",
                   help="an axis of the sweep (values as YAML: 1,2,.inf or [1,2],[3,4]); several multiply")
    p.add_argument("--zip", action="store_true", help="take the i-th value of every --grid together instead of all combinations")
    p.add_argument("--seeds", type=_positive, default=None, metavar="N", help="repeat every point with seed 0 ... N-1")
    p.add_argument("--max-runs", type=_positive, default=None, metavar="N",
                   help="refuse a plan of more runs than this (default 10000); the plan is sized before it is built")
    p.add_argument("--worker-timeout", type=_seconds, default=30.0, metavar="S",
                   help="stop (writing the rows done) after the cluster has had no worker for S seconds (default 30)")
    p.add_argument("--out", required=True, help="output folder (runs/, results.parquet, results.csv)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default $DASK_SCHEDULER_ADDRESS, else an embedded LocalCluster)")
    workers_arg(p, "worker processes of the embedded cluster")
    quiet_arg(p)
    p.add_argument("--keep", action="append", default=[], choices=["trajectory"], help="also write runs/<id>.npz")
    p.add_argument("--force", action="store_true", help="rerun runs already in --out")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("bench", help="speed and memory of the diagrams and blocks, measured against the targets")
    p.add_argument("--quick", action="store_true", help=f"short runs, few repeats (indicative figures; {BENCH_QUICK_MINUTES})")
    p.add_argument("--out", default=None, help="folder for bench.json (default out/bench)")
    p.add_argument("--report", default=None, help="Markdown report (default OUT/benchmarks.md); its plot is OUT/growth.png")
    p.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    p.add_argument("--render", default=None, metavar="BENCH_JSON",
                   help="measure nothing: re-render the report (default beside the file) and growth.png from a saved bench.json")
    p.add_argument("--redo", default=None, metavar="ITEMS",
                   help="measure these items again (comma-separated: memory, sweep, runner, profile, cold_start, "
                        "stability, geometry, lcm_latency, uaic_blocks, soak) into OUT/bench.json and re-render the report")
    p.set_defaults(func=cmd_bench)

    from drake_aic.hardware.commands import add_parsers

    add_parsers(sub, scenario_args, quiet_arg, sys.modules[__name__])  # drive, sim-driver
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, ScenarioWarning):
        print(f"drake-aic: warning: {message}", file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line), file=sys.stderr, end="")


def main(argv=None):
    from drake_aic.runs.outputs import FolderInUse

    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("default", ScenarioWarning)
        warnings.showwarning = _show_warning
        try:
            return args.func(args) or 0
        except (UserError, FolderInUse) as e:
            print(f"drake-aic: error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:  # outside a run (a run saves its logs and returns its status)
            print("drake-aic: interrupted", file=sys.stderr)
            return 128 + signal.SIGINT


if __name__ == "__main__":
    sys.exit(main())
