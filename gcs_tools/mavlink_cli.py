"""The ``gcs`` subcommands that talk MAVLink to a running vehicle (thin over :mod:`gcs_tools.link`).

    gcs demo [--speed 5] [--controller ekf_lqr|lmi] [--out out/demo]
    gcs mission upload FILE | download [--out FILE] | clear
    gcs arm [--force] | disarm [--force]
    gcs mode NAME                        AUTO.MISSION, AUTO.LOITER (HOLD), AUTO.RTL, AUTO.LAND, OFFBOARD, ...
    gcs takeoff ALT | land | rtl
    gcs goto N E D [--speed V]           local NED [m] (D negative above the ground)
    gcs param NAME [VALUE]
    gcs fault additive THRUST TAU_PHI TAU_THETA TAU_PSI [--at T] | motor INSTANCE FRACTION | clear
    gcs telemetry [--seconds S] [--plot FILE] [--npz FILE]
    gcs plot LOG [--out DIR] [--html]    the paper's figures from a .ulg (or a .tlog); no vehicle needed

Each takes ``--url`` (a pymavlink connection string, default ``udpin:127.0.0.1:14550``, where
PX4 SITL and ``python -m gcs_tools.standalone`` send) and ``--timeout`` for the vehicle's heartbeat.
Exit status: 0 done, 1 the vehicle refused or did not answer (the message says which), 2 usage.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

DEFAULT_URL = "udpin:127.0.0.1:14550"  # = gcs_tools.link.DEFAULT_URL, without importing pymavlink here

__all__ = ["add_subcommands"]


def _run(args, action) -> int:
    """Connect, run ``action(link)``, report errors as one line."""
    from gcs_tools.link import LinkError, MavlinkLink
    name = " ".join(filter(None, [args.command, getattr(args, "sub", None)]))
    try:
        with MavlinkLink(args.url) as link:
            link.connect(args.timeout)
            action(link)
        return 0
    except KeyboardInterrupt:
        print(f"gcs {name}: interrupted", file=sys.stderr)
        return 130
    except (LinkError, ValueError, OSError) as err:
        print(f"gcs {name}: error: {err}", file=sys.stderr)
        return 1


def _say_vehicle_text(link, prefixes, timeout_s: float = 1.0) -> None:
    """Print the vehicle's STATUSTEXT that confirms a command (e.g. "Fault at t=..."), if any."""
    from gcs_tools.link import LinkTimeout
    try:
        m = link.wait_for("STATUSTEXT", lambda m: m.text.startswith(prefixes), timeout_s)
        print(f"vehicle: {m.text}")
    except LinkTimeout:
        pass


# -- handlers ----------------------------------------------------------------------------------
def cmd_mission(args) -> int:
    from gcs_tools.link import format_wpl, read_wpl
    # Parse before connecting: a bad file is a usage error and changes nothing on the vehicle.
    items = read_wpl(args.file) if args.sub == "upload" else None

    def upload(link):
        link.upload_mission(items)
        print(f"mission: {len(items)} items uploaded from {args.file}")

    def download(link):
        text = format_wpl(link.download_mission())
        if args.out:
            Path(args.out).write_text(text)
            print(f"mission: {text.count(chr(10)) - 1} items written to {args.out}")
        else:
            sys.stdout.write(text)

    def clear(link):
        link.clear_mission()
        print("mission: cleared")
    return _run(args, {"upload": upload, "download": download, "clear": clear}[args.sub])


def cmd_arm(args) -> int:
    def action(link):
        (link.arm if args.command == "arm" else link.disarm)(force=args.force)
        print(f"{args.command}ed")
    return _run(args, action)


def cmd_mode(args) -> int:
    from gcs_tools.link import mode_display_name, parse_mode
    mode = parse_mode(args.name)  # a typo is a usage error before connecting

    def action(link):
        link.set_mode(mode)
        print(f"mode: {mode_display_name(mode)}")
    return _run(args, action)


def cmd_takeoff(args) -> int:
    def action(link):
        link.takeoff(args.altitude)
        print(f"takeoff: to {args.altitude:g} m above home")
    return _run(args, action)


def cmd_land(args) -> int:
    def action(link):
        (link.land if args.command == "land" else link.rtl)()
        print(f"{args.command}: accepted")
    return _run(args, action)


def cmd_goto(args) -> int:
    def action(link):
        link.goto_ned(args.north, args.east, args.down, args.speed)
        print(f"goto: N {args.north:g} E {args.east:g} D {args.down:g} m")
    return _run(args, action)


def cmd_param(args) -> int:
    def action(link):
        value = link.param_get(args.name) if args.value is None else link.param_set(args.name, args.value)
        print(f"{args.name} = {value:g}")
    return _run(args, action)


def cmd_fault(args) -> int:
    def action(link):
        if args.sub == "additive":
            t_on = math.nan if args.at is None else args.at
            link.additive_fault(args.thrust, args.tau_phi, args.tau_theta, args.tau_psi, t_on)
            print(f"fault: additive dF = {args.thrust:g} N, tau = ({args.tau_phi:g}, {args.tau_theta:g}, "
                  f"{args.tau_psi:g}) N m, " + ("now" if args.at is None else f"at t = {args.at:g} s"))
            _say_vehicle_text(link, ("Fault",))
        elif args.sub == "motor":
            link.motor_fault(args.instance, args.fraction)
            which = "all motors" if args.instance == 0 else f"motor {args.instance}"
            print(f"fault: {which} at {args.fraction:g} of its thrust")
            _say_vehicle_text(link, ("Failure",))
        else:
            link.additive_fault(0.0, 0.0, 0.0, 0.0)
            link.motor_fault(0, 1.0)
            print("fault: cleared (additive zero, all motors OK)")
    return _run(args, action)


def cmd_telemetry(args) -> int:
    from gcs_tools.demo import ProgressPrinter, plot_flight

    def action(link):
        printer = ProgressPrinter(lambda line: print(line, flush=True), every_s=args.every,
                                  t_start_s=link.t_s - args.every)
        printer(link.heartbeat)  # the mode and arming state from connect(), not blank until the next one
        link.add_listener(printer)
        tel = link.record(args.seconds)
        arrays = tel.arrays()
        pos = arrays["position"]
        span = f"t {pos[0, 0]:.1f} .. {pos[-1, 0]:.1f} s" if len(pos) else "no LOCAL_POSITION_NED"
        print(f"telemetry: {len(pos)} LOCAL_POSITION_NED, {len(arrays['attitude'])} ATTITUDE, "
              f"{len(arrays['reached'])} MISSION_ITEM_REACHED, {len(arrays['statustext'])} STATUSTEXT ({span})")
        if args.npz:
            print(f"telemetry: wrote {tel.save(args.npz)}")
        if args.plot:
            print(f"telemetry: wrote {plot_flight(arrays, Path(args.plot), title=f'telemetry from {args.url}')}")
    return _run(args, action)


def cmd_plot(args) -> int:
    from gcs_tools.logplot import plot_log
    try:
        paths = plot_log(args.log, args.out, with_html=args.html)
    except (ValueError, OSError) as err:
        print(f"gcs plot: error: {err}", file=sys.stderr)
        return 1
    for p in paths:
        print(f"plot: {p}")
    return 0


# -- parsers -----------------------------------------------------------------------------------
def _link_args(p) -> None:
    p.add_argument("--url", default=DEFAULT_URL, help=f"pymavlink connection string (default {DEFAULT_URL})")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle's heartbeat")


def add_subcommands(sub) -> None:
    """Add ``demo`` and the MAVLink subcommands to the ``gcs`` subparsers."""
    from gcs_tools import demo
    demo.add_parser(sub)

    p = sub.add_parser("mission", help="upload / download / clear the vehicle's mission (QGC WPL 110 files)")
    ms = p.add_subparsers(dest="sub", required=True)
    q = ms.add_parser("upload", help="upload a QGC WPL 110 file")
    q.add_argument("file")
    _link_args(q)
    q = ms.add_parser("download", help="print the mission as QGC WPL 110 (or write it with --out)")
    q.add_argument("--out", help="file to write")
    _link_args(q)
    q = ms.add_parser("clear", help="clear the mission")
    _link_args(q)
    p.set_defaults(func=cmd_mission)

    for name, what in (("arm", "arm (pre-arm checks unless --force)"),
                       ("disarm", "disarm (on the ground unless --force)")):
        p = sub.add_parser(name, help=what)
        p.add_argument("--force", action="store_true")
        _link_args(p)
        p.set_defaults(func=cmd_arm)

    p = sub.add_parser("mode", help="set a PX4 flight mode by name (AUTO.MISSION, AUTO.LOITER, AUTO.RTL, ...)")
    p.add_argument("name")
    _link_args(p)
    p.set_defaults(func=cmd_mode)

    p = sub.add_parser("takeoff", help="take off to ALT metres above home")
    p.add_argument("altitude", type=float, metavar="ALT")
    _link_args(p)
    p.set_defaults(func=cmd_takeoff)

    for name, what in (("land", "land where the vehicle is"), ("rtl", "return to launch and land")):
        p = sub.add_parser(name, help=what)
        _link_args(p)
        p.set_defaults(func=cmd_land)

    p = sub.add_parser("goto", help="fly to a local NED position [m] (MAV_CMD_DO_REPOSITION)")
    p.add_argument("north", type=float, metavar="N")
    p.add_argument("east", type=float, metavar="E")
    p.add_argument("down", type=float, metavar="D", help="down [m]: -10 is 10 m above the ground")
    p.add_argument("--speed", type=float, default=-1.0, help="horizontal speed [m/s] (default: MPC_XY_CRUISE)")
    _link_args(p)
    p.set_defaults(func=cmd_goto)

    p = sub.add_parser("param", help="read a parameter, or set it with VALUE")
    p.add_argument("name")
    p.add_argument("value", type=float, nargs="?")
    _link_args(p)
    p.set_defaults(func=cmd_param)

    p = sub.add_parser("fault", help="inject faults: the paper's additive fault (31010), motor efficiency")
    fs = p.add_subparsers(dest="sub", required=True)
    q = fs.add_parser("additive", help="additive actuator fault of eq. (1): thrust [N], torques [N m] (core body axes)")
    for name, unit in (("thrust", "N"), ("tau_phi", "N m"), ("tau_theta", "N m"), ("tau_psi", "N m")):
        q.add_argument(name, type=float, metavar=name.upper(), help=f"[{unit}]")
    q.add_argument("--at", type=float, help="switch-on simulation time [s] (default: now)")
    _link_args(q)
    q = fs.add_parser("motor", help="motor INSTANCE (1-4, 0 all) at FRACTION of its thrust (0 off, 1 ok)")
    q.add_argument("instance", type=int)
    q.add_argument("fraction", type=float)
    _link_args(q)
    q = fs.add_parser("clear", help="clear the additive fault and all motor faults")
    _link_args(q)
    p.set_defaults(func=cmd_fault)

    p = sub.add_parser("telemetry", help="record and print telemetry; optionally plot it")
    p.add_argument("--seconds", type=float, default=10.0, help="how long to record [s wall]")
    p.add_argument("--every", type=float, default=1.0, help="simulation seconds between printed lines")
    p.add_argument("--plot", help="PNG of the top view and the altitude")
    p.add_argument("--npz", help="write the recorded arrays (.npz)")
    _link_args(p)
    p.set_defaults(func=cmd_telemetry)

    p = sub.add_parser("plot", help="the paper's figures from a flight log (.ulg, or .tlog for what it holds)")
    p.add_argument("log", metavar="LOG")
    p.add_argument("--out", default="out/plot", help="folder for the PNGs (default out/plot)")
    p.add_argument("--html", action="store_true", help="also one self-contained HTML page (PNGs embedded)")
    p.set_defaults(func=cmd_plot)
