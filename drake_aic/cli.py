"""The ``drake-aic`` command line: simulate, diagram, reproduce, demo, bench."""

import argparse
import json
import os
import sys

from drake_aic.config import PLANTS, load_scenario

REPO_DIAGRAMS = "diagrams"


def _scenario(args):
    return load_scenario(args.plant, args.set, config_file=args.config)


def _print_summary(summary):
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))


def cmd_simulate(args):
    from drake_aic.simulate import simulate

    run = simulate(_scenario(args))
    run.save(args.out)
    _print_summary(run.summary)
    print(f"wrote {os.path.join(args.out, 'trajectory.npz')} and {os.path.join(args.out, 'summary.json')}")


def cmd_diagram(args):
    from drake_aic.diagram import build_diagram
    from drake_aic.export import export_diagram

    aic = build_diagram(_scenario(args), loggers=False)
    try:
        written = export_diagram(aic.diagram, args.out, max_depth=args.max_depth)
    except RuntimeError as e:
        print(f"wrote {os.path.splitext(args.out)[0]}.dot; {e}", file=sys.stderr)
        return 3
    print("wrote " + ", ".join(written))
    return 0


def cmd_reproduce(args):
    if args.plant == "faults":
        from drake_aic.experiments.faults import reproduce as reproduce_faults

        markdown = os.path.join(os.path.dirname(os.path.abspath(args.out)), "faults.md")
        reproduce_faults(args.out, markdown)
        print(f"wrote figures into {args.out} and {markdown}")
        return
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
    from drake_aic.simulate import simulate

    scenario = demo_scenario()
    print("Simulating 30 s of Panda pick-and-place with the AIC learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹ ...")
    run = simulate(scenario)
    run.save(args.out)
    q, target = run.data["q"], run.data["target"]
    print("\n| joint | MAE (rad) |\n|---|---|")
    for j in range(q.shape[0]):
        print(f"| {j + 1} | {mae(q[j], target[j]):.4f} |")
    print(f"| all | {run.summary['mae']:.4f} |")
    print(
        f"\novershoot {run.summary['overshoot']:.3f}, settling time {run.summary['settling_time']:.2f} s, "
        f"final error {run.summary['final_error']:.4f} rad, effort-limited steps {sum(run.summary.get('effort_limited_steps', [0]))}"
    )
    figure = os.path.join(args.out, "pick_and_place.png")
    plot_pick_and_place(run, figure)
    diagram_files = []
    try:
        diagram_files = export_diagram(build_diagram(scenario, loggers=False).diagram, os.path.join(args.out, "panda_diagram.svg"))
    except RuntimeError as e:
        diagram_files = [os.path.join(args.out, "panda_diagram.dot")]
        print(e, file=sys.stderr)
    print(f"\nwrote {os.path.join(args.out, 'trajectory.npz')}, {os.path.join(args.out, 'summary.json')}, {figure}, " + ", ".join(diagram_files))


def cmd_bench(args):
    from drake_aic.bench import main as bench_main

    return bench_main(out_dir=args.out, report=args.report, quick=args.quick, check=args.check)


def build_parser():
    parser = argparse.ArgumentParser(prog="drake-aic", description="Active inference controllers as Drake systems.")
    sub = parser.add_subparsers(dest="command", required=True)

    def scenario_args(p):
        p.add_argument("plant", choices=list(PLANTS), help="which shipped scenario to start from")
        p.add_argument("--config", help="YAML file whose fields override the shipped scenario")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one field (YAML value)")

    p = sub.add_parser("simulate", help="run a scenario; write trajectory.npz and summary.json")
    scenario_args(p)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("diagram", help="export the scenario's diagram (.dot always; .svg/.png with Graphviz)")
    scenario_args(p)
    p.add_argument("--out", required=True, help="file: .dot, .svg or .png")
    p.add_argument("--max-depth", type=int, default=1, help="subdiagram depth to expand (default 1)")
    p.set_defaults(func=cmd_diagram)

    p = sub.add_parser("reproduce", help="regenerate the paper's figures (msd), tables (panda) or the fault study (faults)")
    p.add_argument("plant", choices=list(PLANTS) + ["faults"])
    p.add_argument("--out", required=True, help="figure folder; the report goes beside it (msd.md / results.md / faults.md)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("demo", help="Panda pick-and-place with hyperparameter updates: MAE table, figure, diagram")
    p.add_argument("--out", default="out/demo")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="speed and memory of the diagrams and blocks, measured against the targets")
    p.add_argument("--quick", action="store_true", help="short runs, few repeats (indicative figures, under a minute)")
    p.add_argument("--out", default=None, help="folder for bench.json (default out/bench)")
    p.add_argument("--report", default=None, help="Markdown report (default OUT/benchmarks.md); its plot is OUT/growth.png")
    p.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args) or 0
    except ValueError as e:
        print(f"drake-aic: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
