"""``drake-aic drive`` and ``drake-aic sim-driver``: their options and what they do.

Both save their run as ``simulate`` does (``--out``: ``trajectory.npz``, then
``summary.json``) and exit with the same codes (0 complete, 5 fault_stopped, 130/143
interrupted; 2 a user mistake, such as ``drive`` refusing to start).
"""

import os
import sys

from drake_aic.hardware.lcm_client import LOOPS, ClientConfig
from drake_aic.hardware.sim_driver import DriverConfig

_DEFAULTS_C, _DEFAULTS_D = ClientConfig(), DriverConfig()


_CLI = None  # the running drake_aic.cli module (``python -m drake_aic.cli`` runs it as __main__)


def add_parsers(sub, scenario_args, quiet_arg, cli) -> None:
    """Adds the two subcommands to the ``drake-aic`` parser's subparsers; ``cli`` is the
    command-line module whose helpers (UserError, _scenario, ...) they use."""
    global _CLI
    _CLI = cli
    p = sub.add_parser("drive", help="the scenario's controller as a torque client of a Panda LCM driver "
                       "(drake-franka-driver or drake-aic sim-driver)")
    scenario_args(p)
    p.add_argument("--lcm", required=True, metavar="URL", help="the driver's LCM (udpm://239.255.76.67:7667?ttl=0 "
                   "on the robot's network; memq:// exists only within one process)")
    p.add_argument("--loop", choices=list(LOOPS), default=_DEFAULTS_C.loop,
                   help="status_driven: one control step per status, stamped with its time (default); "
                   "free_running: a real-time 1 kHz loop on the wall clock using the newest status")
    p.add_argument("--start-timeout", type=float, default=_DEFAULTS_C.start_timeout, metavar="S",
                   help=f"refuse to start without a status within S seconds (default {_DEFAULTS_C.start_timeout:g})")
    p.add_argument("--stale-after", type=float, default=_DEFAULTS_C.stale_after, metavar="S",
                   help=f"stop (fault_stopped) when the newest status is older than S (default {_DEFAULTS_C.stale_after:g})")
    p.add_argument("--out", required=True, help="output folder (a previous run in it is replaced)")
    quiet_arg(p)
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("sim-driver", help="a simulated Panda speaking drake-franka-driver's torque protocol on LCM")
    scenario_args(p)
    p.add_argument("--lcm", required=True, metavar="URL", help="the LCM to serve (as drake-franka-driver's --lcm_url)")
    p.add_argument("--expire-sec", type=float, default=_DEFAULTS_D.expire_sec, metavar="S",
                   help=f"drop commands older than S by the wall clock and hold (default {_DEFAULTS_D.expire_sec:g}, "
                   "as drake-franka-driver's --expire_sec=0.05 in its README)")
    p.add_argument("--meshcat", action="store_true", help="draw the arm live in Meshcat (prints its URL)")
    p.add_argument("--out", required=True, help="output folder for the driver's own log")
    quiet_arg(p)
    p.set_defaults(func=cmd_sim_driver)


def _lcm(args):
    from drake_aic.hardware.protocol import check_lcm_url
    from drake_aic.network import lcm_bus

    return lcm_bus(_CLI._as_user_error(check_lcm_url, args.lcm))


def _finish(run, args, received) -> int:
    summary = run.summary
    if "mae" in summary:  # drive: the controller's run
        _CLI._print_summary(summary, args.out)
    else:  # sim-driver: the plant's log, no controller metrics
        print(f"{summary['status']}: {summary.get('message', '')}")
    print(f"wrote {os.path.join(args.out, 'trajectory.npz')}, {os.path.join(args.out, 'summary.json')} "
          f"(status {run.status})")
    _CLI._report_status(run)
    return _CLI._exit_code(run.status, received())


def cmd_drive(args) -> int:
    from drake_aic.hardware.lcm_client import StartRefused, drive
    from drake_aic.runs.outputs import check_out_dir
    from drake_aic.runs.simulate import stop_on_signals

    scenario = _CLI._scenario(args)
    config = _CLI._as_user_error(ClientConfig, loop=args.loop, start_timeout=args.start_timeout, stale_after=args.stale_after)
    _CLI._as_user_error(check_out_dir, args.out)
    if scenario.robot.plant != "panda":
        raise _CLI.UserError(f"plant: drive speaks the Panda protocol; allowed: panda, got '{scenario.robot.plant}'")
    lcm = _lcm(args)
    with stop_on_signals() as received:
        try:
            run = drive(scenario, lcm, config)
        except StartRefused as e:
            raise _CLI.UserError(f"drive: {e}") from None
        run.save(args.out)
    return _finish(run, args, received)


def cmd_sim_driver(args) -> int:
    from drake_aic.hardware.sim_driver import run_sim_driver
    from drake_aic.runs.outputs import check_out_dir
    from drake_aic.runs.simulate import stop_on_signals

    scenario = _CLI._scenario(args)
    config = _CLI._as_user_error(DriverConfig, expire_sec=args.expire_sec)
    _CLI._as_user_error(check_out_dir, args.out)
    if scenario.robot.plant != "panda":
        raise _CLI.UserError(f"plant: the simulated driver is a Panda's; allowed: panda, got '{scenario.robot.plant}'")
    lcm = _lcm(args)
    meshcat = None
    if args.meshcat:
        from drake_aic.network import local_meshcat

        meshcat = local_meshcat()
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    print(f"sim-driver: serving {config.status_channel} / {config.command_channel} on {lcm.get_lcm_url()} "
          f"for {scenario.run.duration:g} s (Ctrl-C stops)", file=sys.stderr)
    with stop_on_signals() as received:
        run = run_sim_driver(scenario, lcm, config, meshcat=meshcat, progress=not args.quiet)
        run.save(args.out)
    return _finish(run, args, received)
