"""The ``drake-aic`` command line: simulate, diagram, reproduce, demo, bench.

Exit codes: 0 a complete run (or a command that did its work), 1 an internal error (with
its traceback), 2 a user mistake (one line on stderr naming the file, field or option and
what is allowed; no traceback), 3 a diagram written only as .dot (Graphviz missing),
4 a run that diverged, 5 a run stopped by a fault, 130 / 143 a run interrupted by
SIGINT / SIGTERM (its logs saved). See the README, "Runs, statuses and exit codes".
"""

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
import warnings

from drake_aic.config import PLANTS, ScenarioWarning, json_safe, load_scenario

REPO_DIAGRAMS = "diagrams"
EXIT_CODES = {"complete": 0, "diverged": 4, "fault_stopped": 5}
DEMO_FILES = (
    "trajectory.npz", "summary.json", "pick_and_place.png", "panda_diagram.svg", "panda_diagram.dot", "pick_and_place.html"
)


class UserError(Exception):
    """A mistake in what the user asked for: reported in one line, exit code 2."""


def _as_user_error(function, *args, **kwargs):
    """``function(...)``, its ValueError (the project's "bad input" error) made a UserError."""
    try:
        return function(*args, **kwargs)
    except ValueError as e:
        raise UserError(str(e)) from None


def _scenario(args):
    return _as_user_error(load_scenario, args.plant, args.set, config_file=args.config)


def _print_summary(summary):
    print(json.dumps(json_safe({k: v for k, v in summary.items() if k != "config"}), indent=2, allow_nan=False))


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


def _simulate(scenario, quiet: bool, **watch):
    """simulate(), or viewer.simulate_watched() when ``watch`` (live/html/screenshot/config) is given."""
    from drake_aic.simulate import RunTooLarge, simulate

    try:
        if watch:
            from drake_aic.viewer import simulate_watched

            return simulate_watched(scenario, progress=not quiet, **watch)[0]
        return simulate(scenario, progress=not quiet)
    except RunTooLarge as e:
        raise UserError(str(e)) from None


def _watch_options(args) -> dict:
    """The Meshcat options of ``simulate`` (empty when the run is not watched)."""
    if not (args.meshcat or args.html or args.screenshot):
        return {}
    from drake_aic.outputs import check_out_file
    from drake_aic.viewer import ViewerConfig

    for option, path in (("--html", args.html), ("--screenshot", args.screenshot)):
        if path is not None:
            _as_user_error(check_out_file, path, option)
    config = ViewerConfig(realtime_rate=0.0 if args.fast else 1.0)
    return dict(live=args.meshcat, html=args.html, screenshot=args.screenshot, config=config)


def cmd_simulate(args):
    from drake_aic.outputs import check_out_dir
    from drake_aic.simulate import stop_on_signals

    scenario = _scenario(args)
    _as_user_error(check_out_dir, args.out)
    watch = _watch_options(args)
    with stop_on_signals() as received:
        run = _simulate(scenario, args.quiet, **watch)
        run.save(args.out)
    _print_summary(run.summary)
    written = [os.path.join(args.out, "trajectory.npz"), os.path.join(args.out, "summary.json")]
    written += [p for p in (args.html, args.screenshot) if p]
    print(f"wrote {', '.join(written)} (status {run.status})")
    _report_status(run)
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat keeps serving the replay; press Enter to quit. ")
    return _exit_code(run.status, received())


def cmd_diagram(args):
    from drake_aic.diagram import build_diagram
    from drake_aic.export import export_diagram
    from drake_aic.outputs import check_out_file

    scenario = _scenario(args)
    _as_user_error(check_out_file, args.out)
    aic = build_diagram(scenario, loggers=False)
    try:
        written = _as_user_error(export_diagram, aic.diagram, args.out, max_depth=args.max_depth)
    except RuntimeError as e:
        print(f"wrote {os.path.splitext(args.out)[0]}.dot; {e}", file=sys.stderr)
        return 3
    print("wrote " + ", ".join(written))
    return 0


def cmd_reproduce(args):
    from drake_aic.outputs import check_out_dir

    _as_user_error(check_out_dir, args.out)
    markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), "msd.md" if args.plant == "msd" else "results.md")
    if args.plant == "msd":
        from drake_aic.experiments.msd import reproduce
    else:
        from drake_aic.experiments.panda import reproduce
    reproduce(args.out, markdown)
    print(f"wrote figures into {args.out} and {markdown}")


def cmd_demo(args):
    """The README's main demo: the Panda pick-and-place with updates (the paper's method)."""
    from drake_aic.diagram import build_diagram
    from drake_aic.experiments.panda import demo_scenario, plot_pick_and_place
    from drake_aic.export import export_diagram
    from drake_aic.metrics import mae
    from drake_aic.outputs import check_out_dir, save_npz, start_run_folder, write_atomic
    from drake_aic.simulate import stop_on_signals

    _as_user_error(check_out_dir, args.out)
    scenario = demo_scenario()
    print("Simulating 30 s of Panda pick-and-place with the AIC learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹ ...")
    figure = os.path.join(args.out, "pick_and_place.png")
    replay = os.path.join(args.out, "pick_and_place.html")
    with stop_on_signals() as received, tempfile.TemporaryDirectory(prefix="drake-aic-demo-") as staging:
        # The replay is recorded during the run, staged, and moved in with the other files.
        staged_replay = os.path.join(staging, "pick_and_place.html")
        run = _simulate(scenario, args.quiet, html=staged_replay)
        # One run in the folder: the previous demo's files go first, summary.json is written last.
        start_run_folder(args.out, DEMO_FILES)
        shutil.move(staged_replay, replay)
        save_npz(os.path.join(args.out, "trajectory.npz"), run.data)
        write_atomic(figure, lambda tmp: plot_pick_and_place(run, tmp))
        try:
            diagram_files = export_diagram(build_diagram(scenario, loggers=False).diagram, os.path.join(args.out, "panda_diagram.svg"))
        except RuntimeError as e:
            diagram_files = [os.path.join(args.out, "panda_diagram.dot")]
            print(e, file=sys.stderr)
        run.write_summary(args.out)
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
        + f", {replay} (the run in Meshcat: open it in a browser; blue ghost = belief μ, green = goal μ_d)"
    )
    _report_status(run)
    return _exit_code(run.status, received())


def cmd_bench(args):
    from drake_aic.bench import main as bench_main
    from drake_aic.outputs import check_out_dir

    if args.out is not None:
        _as_user_error(check_out_dir, args.out)
    return bench_main(out_dir=args.out, report=args.report, quick=args.quick, check=args.check)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
    sub = parser.add_subparsers(dest="command", required=True)

    def scenario_args(p):
        p.add_argument("plant", choices=list(PLANTS), help="which shipped scenario to start from")
        p.add_argument("--config", help="YAML file whose fields override the shipped scenario")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one field (YAML value)")

    def quiet_arg(p):
        p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")

    p = sub.add_parser("simulate", help="run a scenario; write trajectory.npz and summary.json")
    scenario_args(p)
    p.add_argument("--out", required=True, help="output folder (a previous run in it is replaced)")
    quiet_arg(p)
    p.add_argument("--meshcat", action="store_true", help="watch the run live in Meshcat (prints its URL)")
    p.add_argument("--fast", action="store_true", help="with --meshcat: do not pace the run to real time")
    p.add_argument("--html", metavar="FILE", help="write a standalone Meshcat replay (one HTML file)")
    p.add_argument("--screenshot", metavar="PNG", help="write a picture of the scene at the end (headless Chromium)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("diagram", help="export the scenario's diagram (.dot always; .svg/.png with Graphviz)")
    scenario_args(p)
    p.add_argument("--out", required=True, help="file: .dot, .svg or .png")
    p.add_argument("--max-depth", type=_depth, default=1, help="subdiagram depth to expand (default 1)")
    p.set_defaults(func=cmd_diagram)

    p = sub.add_parser("reproduce", help="regenerate the paper's figures (msd) or tables (panda)")
    p.add_argument("plant", choices=list(PLANTS))
    p.add_argument("--out", required=True, help="figure folder; the report goes beside it (msd.md / results.md)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("demo", help="Panda pick-and-place with hyperparameter updates: MAE table, figure, diagram")
    p.add_argument("--out", default="out/demo", help="output folder (a previous demo in it is replaced)")
    quiet_arg(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="speed and memory of the diagrams and blocks, measured against the targets")
    p.add_argument("--quick", action="store_true", help="short runs, few repeats (indicative figures, under a minute)")
    p.add_argument("--out", default=None, help="folder for bench.json (default out/bench)")
    p.add_argument("--report", default=None, help="Markdown report (default OUT/benchmarks.md); its plot is OUT/growth.png")
    p.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    p.set_defaults(func=cmd_bench)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, ScenarioWarning):
        print(f"drake-aic: warning: {message}", file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line), file=sys.stderr, end="")


def main(argv=None):
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("default", ScenarioWarning)
        warnings.showwarning = _show_warning
        try:
            return args.func(args) or 0
        except UserError as e:
            print(f"drake-aic: error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:  # outside a run (a run saves its logs and returns its status)
            print("drake-aic: interrupted", file=sys.stderr)
            return 128 + signal.SIGINT


if __name__ == "__main__":
    sys.exit(main())
