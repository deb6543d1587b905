"""`gcs`: ground-station commands.

In-process simulator (no vehicle needed):

    gcs paper [--out DIR] [--json] [--jobs N] [--scheduler ADDRESS]
                                        reproduce Section 4: Table 3, plots, fault sweep
    gcs report [--out DIR]              the same as one self-contained HTML page (DIR/report.html)
    gcs sweep [--scenario S]            the fault sweep of Figure 9
    gcs fly SCENARIO [--controller C]   one flight, its Table 3 row and plots
    gcs tune SCENARIO --controller C    Nelder-Mead on (13)+(14) for the outer gains
    gcs cascade SCENARIO                cascade stability of gain sets against the inner designs

Over MAVLink (a running `sitl up` or `python -m gcs_tools.standalone`; --url, default udpin:127.0.0.1:14550):

    gcs demo                            start a SITL and fly a square mission, with plots
    gcs mission upload FILE | download | clear
    gcs arm | disarm | mode NAME | takeoff ALT | land | rtl | goto N E D | param NAME [VALUE]
    gcs fault additive F TAU_PHI TAU_THETA TAU_PSI [--at T] | motor INSTANCE FRACTION | clear
    gcs telemetry [--seconds S] [--plot FILE]
    gcs offboard position N E D | velocity VN VE VD | trajectory CSV    stream targets, then OFFBOARD
    gcs watch [--once]                  a live terminal view of the vehicle

Files and scenario tests (no vehicle needed):

    gcs plot LOG [--out DIR] [--html]   the paper's figures from a flight log (.ulg, .tlog)
    gcs scenario run NAME|FILE... [--all] | check FILE... | list    scenario tests (SCENARIOS.md)
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from quadwire import cli as qcli

# The parser imports nothing heavy (numba, scipy, the shells): `gcs --help` is fast and each
# subcommand imports its modules when it runs. The preset names are the keys of
# `autopilot.control.outer_loop.PAPER_GAINS` (tests/test_cli_startup.py checks they agree).
PRESETS = ("ekf_lqr_lemniscate", "ekf_lqr_surveillance", "lmi_lemniscate", "lmi_surveillance",
           "lmi_surveillance_gamma100")


def _progress(quiet_stdout: bool):
    stream = sys.stderr if quiet_stdout else sys.stdout
    return lambda line: print(line, file=stream, flush=True)


def _gains(args, scenario, controller):
    from autopilot.control.outer_loop import PAPER_GAINS, OuterGains
    if args.gains:
        return OuterGains(*args.gains)
    if args.preset:
        return PAPER_GAINS[args.preset]
    return scenario.gains(controller)


def cmd_paper(args) -> int:
    from gcs_tools.paper import format_report, json_tables, run_paper
    progress = _progress(args.json)
    t0 = time.perf_counter()
    if args.jobs is not None and args.jobs < 1:
        print(f"gcs {args.command}: --jobs must be at least 1, got {args.jobs}", file=sys.stderr)
        return 2
    run = run_paper(None if args.no_plots else Path(args.out), omega_d_source=args.omega_d,
                    tune_budget=args.budget, sweep=not args.no_sweep, progress=progress,
                    jobs=args.jobs or os.cpu_count() or 1, scheduler=args.scheduler)
    page = None
    if args.command == "report":
        from gcs_tools.report import write_report
        page = write_report(run, Path(args.out) / "report.html")
    if args.json:
        print(json.dumps(json_tables(run), indent=1))
    else:
        print(format_report(run))
        if page is not None:
            print(f"report: {page}")
        print(f"gcs {args.command} done in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_sweep(args) -> int:
    from gcs_tools import plots
    from gcs_tools.paper_flights import load_scenario
    from gcs_tools.sweep import fault_sweep
    scenario = load_scenario(args.scenario)
    results = {}
    for controller in args.controller:
        gains = (_gains(args, scenario, controller) if (args.gains or args.preset)
                 else _retuned(scenario, controller, args))
        print(f"sweep {scenario.name}/{controller} with gains {gains.as_tuple()}")
        results[controller] = fault_sweep(scenario, controller, gains, omega_d_source=args.omega_d,
                                          inner_factory=scenario.inner_factory(controller, args.omega_d))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = plots.plot_sweep(results, out / f"fault_sweep_{scenario.name}.png",
                            f"Fault sweep, {scenario.name} (omega_d: {args.omega_d})")
    print(f"plot: {path}")
    return 0


def _retuned(scenario, controller, args):
    from gcs_tools.paper import retuned_gains
    return retuned_gains(scenario, controller, omega_d_source=args.omega_d)


def cmd_fly(args) -> int:
    from autopilot.control.cascade import check_cascade
    from gcs_tools import plots
    from gcs_tools.metrics import table3
    from gcs_tools.paper_flights import load_scenario
    from gcs_tools.simulate import simulate
    scenario = load_scenario(args.scenario)
    logs = {}
    for controller in args.controller:
        gains = (_gains(args, scenario, controller) if (args.gains or args.preset)
                 else _retuned(scenario, controller, args))
        fc = scenario.flight_controller(controller, gains=gains, omega_d_source=args.omega_d)
        report = check_cascade(fc.inner.linearization(), fc.inner.K, gains)
        print(f"{controller}: gains {gains.as_tuple()}; {report.describe()}")
        t0 = time.perf_counter()
        log = simulate(scenario.plant(seed=args.seed, with_fault=not args.no_fault, omega_d_source=args.omega_d),
                       fc, scenario.n_steps())
        dt = time.perf_counter() - t0
        row = table3(log, scenario.trajectory())
        print(f"{controller}: {json.dumps(row)}  ({scenario.duration / dt:.0f}x real time)")
        logs[controller] = log
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    traj = scenario.trajectory()
    title = f"{scenario.name}{'' if args.no_fault else ' with fault'} (omega_d: {args.omega_d})"
    for fn, suffix in ((plots.plot_positions, "positions"), (plots.plot_path_3d, "path3d")):
        print(f"plot: {fn(logs, traj, out / f'{scenario.name}_{suffix}.png', title)}")
    print(f"plot: {plots.plot_attitude(logs, out / f'{scenario.name}_attitude.png', title)}")
    print(f"plot: {plots.plot_inputs(logs, out / f'{scenario.name}_inputs.png', title)}")
    return 0


def cmd_tune(args) -> int:
    from gcs_tools.paper import inner_key
    from gcs_tools.paper_flights import load_scenario
    from gcs_tools.tuning import TuningSpec, tune
    scenario = load_scenario(args.scenario)
    controller = args.controller[0]
    start = tuple(args.start) if args.start else TuningSpec(scenario.name, controller).start
    spec = TuningSpec(scenario.name, controller, start=start, max_evaluations=args.budget,
                      with_fault=not args.fault_free, variant=args.variant,
                      gamma=scenario.gamma if args.gamma is None else args.gamma, omega_d_source=args.omega_d)
    factory = scenario.inner_factory(controller, args.omega_d)
    result = tune(scenario, spec, factory)
    print(f"best gains k_p1={result.gains.k_p1:.4f} k_p2={result.gains.k_p2:.4f} k_i2={result.gains.k_i2:.4f} "
          f"J={result.cost:.6g} after {result.evaluations} flights in {result.seconds:.1f} s "
          f"(inner design {inner_key(factory())})")
    return 0


def cmd_cascade(args) -> int:
    from autopilot.control.cascade import check_cascade
    from autopilot.control.outer_loop import PAPER_GAINS
    from gcs_tools.paper_flights import load_scenario
    scenario = load_scenario(args.scenario)
    unstable = 0
    for controller in args.controller:
        inner = scenario.inner_factory(controller, args.omega_d)()
        sets = {"given": _gains(args, scenario, controller)} if (args.gains or args.preset) else dict(PAPER_GAINS)
        for name, gains in sets.items():
            report = check_cascade(inner.linearization(), inner.K, gains)
            unstable += not report.stable
            print(f"{controller:7s} {name:26s} {gains.as_tuple()}: {report.describe()}")
    return 0


def cmd_warmup(args) -> int:
    from gcs_tools.warmup import main as warmup_main
    return warmup_main([] if args.jobs is None else ["--jobs", str(args.jobs)])


def build_parser() -> argparse.ArgumentParser:
    parser = qcli.ArgumentParser(prog="gcs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, scenario=True):
        if scenario:
            p.add_argument("scenario", nargs="?", default="surveillance")
        p.add_argument("--controller", nargs="+", default=["lmi", "ekf_lqr"], choices=["lmi", "ekf_lqr"])
        p.add_argument("--gains", nargs=3, type=float, metavar=("K_P1", "K_P2", "K_I2"))
        p.add_argument("--preset", choices=PRESETS, help="one of the paper's published gain sets")
        p.add_argument("--omega-d", dest="omega_d", choices=["acting", "command"], default="acting",
                       help="gyroscopic term from the wrench acting on the plant (faults included) "
                            "or from the commands")
        p.add_argument("--out", default="out", help="folder for the PNG plots")

    for name, what, out in (("paper", "reproduce the paper's Table 3, figures and fault sweep", "out/paper"),
                            ("report", "the paper reproduction as one self-contained HTML page "
                             "(OUT/report.html: Table 3 beside the paper's, cascade checks, the certificate, "
                             "Figure 9, the plots)", "out/report")):
        p = sub.add_parser(name, help=what)
        p.add_argument("--out", default=out, help=f"folder for the PNG plots (default {out})")
        p.add_argument("--json", action="store_true",
                       help="print the whole report as JSON (tables, gain sets, cascade checks, sweeps)")
        p.add_argument("--omega-d", dest="omega_d", choices=["acting", "command"], default="acting")
        p.add_argument("--budget", type=int, default=80, help="Nelder-Mead flights per tuned gain set (if not cached)")
        p.add_argument("--no-sweep", action="store_true")
        p.add_argument("--no-plots", action="store_true")
        p.add_argument("--jobs", "-j", type=int, default=None,
                       help="fly the independent flights in this many processes (default: the cores; 1: in this one)")
        p.add_argument("--scheduler", metavar="ADDRESS",
                       help="fly them on a Dask distributed scheduler instead (tcp://host:8786)")
        p.set_defaults(func=cmd_paper)

    p = sub.add_parser("sweep", help="fault sweep of Figure 9")
    common(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("fly", help="fly one scenario in process")
    common(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-fault", action="store_true")
    p.set_defaults(func=cmd_fly)

    p = sub.add_parser("tune", help="tune the outer gains (Nelder-Mead on (13)+(14))")
    common(p)
    p.add_argument("--start", nargs=3, type=float)
    p.add_argument("--budget", type=int, default=80)
    p.add_argument("--fault-free", action="store_true", help="tune on the flight without the fault")
    p.add_argument("--variant", choices=["paper", "position"], default="position",
                   help="cost (13) as written, or its position-error form (default)")
    p.add_argument("--gamma", type=float)
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("cascade", help="cascade stability of gain sets")
    common(p)
    p.set_defaults(func=cmd_cascade)

    p = sub.add_parser("warmup", help="compile the flight code's kernels once, on every core (a fresh clone: "
                       "about 2 min of work; the first flight would pay it)")
    p.add_argument("--jobs", "-j", type=int, default=None, help="processes (default: the cores)")
    p.set_defaults(func=cmd_warmup)

    from gcs_tools.mavlink_cli import add_subcommands
    add_subcommands(sub)  # demo and the MAVLink scripts (mission, arm, mode, goto, fault, telemetry, ...)
    from gcs_tools.scenario_tests.cli import add_subcommand as add_scenario
    add_scenario(sub)  # gcs scenario run|check|list: automated scenario tests (SCENARIOS.md)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # Before numba is imported: numba formats a message, coloured by colorama, for every
    # typing template it tries and rejects while it compiles; uncoloured they cost less (3-5 %
    # of a fresh clone's compilation), and an error shown to a user reads the same.
    os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"gcs: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
