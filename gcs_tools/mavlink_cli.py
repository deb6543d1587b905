"""The ``gcs`` subcommands that talk MAVLink to a running vehicle (thin over :mod:`gcs_tools.link`).

    gcs demo [--speed 5] [--controller ekf_lqr|lmi] [--out out/demo]
    gcs mission upload FILE | download [--out FILE] | clear     FILE: .plan (QGC JSON) or QGC WPL 110
    gcs arm [--force] | disarm [--force]
    gcs mode NAME                        AUTO.MISSION, AUTO.LOITER (HOLD), AUTO.RTL, AUTO.LAND, OFFBOARD, ...
    gcs takeoff ALT | land | rtl
    gcs goto N E D [--speed V]           local NED [m] (D negative above the ground)
    gcs param NAME [VALUE] | list | save FILE | load FILE          files: MAVProxy NAME VALUE (QGC's load too)
    gcs offboard position N E D | velocity VN VE VD [--seconds S] | trajectory FILE.csv  [--arm] [--then MODE]
    gcs watch [--once] [--every S]       a live view: mode, position, attitude, tracking error, messages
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

from quadwire import cli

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
    from gcs_tools.link import LinkTimeout, format_wpl, read_mission, write_mission
    # Parse before connecting: a bad file is a usage error and changes nothing on the vehicle.
    items = read_mission(args.file) if args.sub == "upload" else None

    def upload(link):
        link.upload_mission(items)
        print(f"mission: {len(items)} items uploaded from {args.file}")

    def download(link):
        items = link.download_mission()
        if args.out and Path(args.out).suffix.lower() == ".plan":
            home = None
            try:   # the plan's plannedHomePosition: the vehicle's home
                hp = link.request_message(242)   # HOME_POSITION
                home = (hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
            except LinkTimeout:
                pass
            write_mission(args.out, items, home)
            print(f"mission: {len(items)} items written to {args.out}")
        elif args.out:
            write_mission(args.out, items)
            print(f"mission: {len(items)} items written to {args.out}")
        else:
            sys.stdout.write(format_wpl(items))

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
    from gcs_tools.link import ParamError, format_param_file, parse_param_file
    if args.name in ("list", "save", "load"):
        return _param_files(args, ParamError, format_param_file, parse_param_file)

    def action(link):
        value = link.param_get(args.name) if args.value is None else link.param_set(args.name, float(args.value))
        print(f"{args.name} = {value:g}")
    if args.value is not None:
        try:
            float(args.value)
        except ValueError:
            print(f"gcs param: error: VALUE must be a number, got {args.value!r}", file=sys.stderr)
            return 2
    return _run(args, action)


def _param_files(args, ParamError, format_param_file, parse_param_file) -> int:
    """gcs param list | save FILE | load FILE."""
    from autopilot.parameters import float32
    if args.name != "list" and args.value is None:
        print(f"gcs param {args.name}: error: a FILE is needed", file=sys.stderr)
        return 2
    from gcs_tools.input_files import read_text
    entries = parse_param_file(read_text(args.value, "parameter file")) if args.name == "load" else None
    failed = []

    def action(link):
        if args.name == "load":
            current = link.param_list()
            changed = 0
            for name, value in entries:
                if name not in current:
                    failed.append(f"{name}: no such parameter on the vehicle")
                    continue
                if current[name] == value or (not link.param_is_int(name) and current[name] == float32(value)):
                    continue
                try:
                    link.param_set(name, value)
                    changed += 1
                except ParamError as err:
                    failed.append(str(err))
            print(f"param: {changed} set, {len(entries) - changed - len(failed)} unchanged, {len(failed)} refused "
                  f"from {args.value}")
            for why in failed:
                print(f"param: {why}", file=sys.stderr)
            return
        values = link.param_list()
        if args.name == "list":
            for name in sorted(values):
                v = values[name]
                print(f"{name:<16} {int(v) if link.param_is_int(name) else f'{v:.9g}'}")
        else:
            Path(args.value).write_text(format_param_file(values, link.param_is_int))
            print(f"param: {len(values)} parameters written to {args.value}")
    rc = _run(args, action)
    return rc if rc or not failed else 1


def cmd_offboard(args) -> int:
    from gcs_tools.link import Trajectory, parse_mode
    then = None if args.then.lower() == "none" else parse_mode(args.then)
    if args.sub == "trajectory":
        from gcs_tools.input_files import read_text
        traj = Trajectory.from_csv(read_text(args.file, "trajectory file"))
        target, duration = traj.at, traj.duration + args.hold
        what = f"trajectory {args.file} ({len(traj.t)} rows, {traj.duration:g} s)"
    else:
        vec = (args.a, args.b, args.c)
        target = (lambda t: (vec, None)) if args.sub == "position" else (lambda t: (None, vec))
        duration = args.seconds
        unit = "m" if args.sub == "position" else "m/s"
        what = f"{args.sub} NED ({args.a:g}, {args.b:g}, {args.c:g}) {unit} for {duration:g} s"

    def action(link):
        print(f"offboard: streaming {what} at {args.rate:g} Hz")
        link.offboard(target, duration, rate_hz=args.rate, prestream_s=args.prestream, arm=args.arm, then=then)
        pos = link.position_ned
        at = "" if pos is None else f"; at N {pos[0]:.2f} E {pos[1]:.2f} D {pos[2]:.2f} m"
        print(f"offboard: done, mode {link.mode}{at}")
    return _run(args, action)


def cmd_watch(args) -> int:
    import time

    from gcs_tools.link import WatchView
    view = WatchView()

    def action(link):
        view.add(link.heartbeat)
        link.add_listener(view.add)
        if args.once:
            link.wait_until(lambda: None not in (view.pos, view.att, view.sys_status), args.timeout,
                            "position, attitude and SYS_STATUS")
            link.pump(args.every)
            print("\n".join(view.render()))
            return
        drawn = 0
        while True:
            end = time.monotonic() + args.every
            while time.monotonic() < end:
                link.pump(end - time.monotonic())
            lines = view.render()
            # Back up over the previous frame and draw the new one in place (ANSI: up, clear line).
            out = ("\x1b[F" * drawn) + "".join("\x1b[2K" + ln + "\n" for ln in lines)
            sys.stdout.write(out)
            sys.stdout.flush()
            drawn = len(lines)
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
_SECONDS = cli.number(0, 1e6, lo_open=True, unit="s")
"""A duration option: positive and finite (a negative, zero or NaN one is a usage error, exit 2)."""


def _link_args(p) -> None:
    p.add_argument("--url", default=DEFAULT_URL, help=f"pymavlink connection string (default {DEFAULT_URL})")
    p.add_argument("--timeout", type=_SECONDS, default=10.0, help="seconds to wait for the vehicle's heartbeat")


def _add_mission(sub) -> None:
    p = sub.add_parser("mission", help="upload / download / clear the vehicle's mission (.plan or QGC WPL 110 files)")
    ms = p.add_subparsers(dest="sub", required=True)
    q = ms.add_parser("upload", help="upload a .plan (QGC JSON) or QGC WPL 110 file")
    q.add_argument("file")
    _link_args(q)
    q = ms.add_parser("download", help="print the mission as QGC WPL 110 (or write it with --out)")
    q.add_argument("--out", help="file to write (.plan: QGC JSON, else WPL 110)")
    _link_args(q)
    q = ms.add_parser("clear", help="clear the mission")
    _link_args(q)
    p.set_defaults(func=cmd_mission)


def _add_arming(sub) -> None:
    """``arm`` and ``disarm``: one handler, told apart by ``args.command``."""
    for name, what in (("arm", "arm (pre-arm checks unless --force)"),
                       ("disarm", "disarm (on the ground unless --force)")):
        p = sub.add_parser(name, help=what)
        p.add_argument("--force", action="store_true")
        _link_args(p)
        p.set_defaults(func=cmd_arm)


def _add_mode(sub) -> None:
    p = sub.add_parser("mode", help="set a PX4 flight mode by name (AUTO.MISSION, AUTO.LOITER, AUTO.RTL, ...)")
    p.add_argument("name")
    _link_args(p)
    p.set_defaults(func=cmd_mode)


def _add_flight(sub) -> None:
    """``takeoff``, ``land``, ``rtl`` and ``goto`` (in this order: the order of ``gcs --help``)."""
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


def _add_param(sub) -> None:
    p = sub.add_parser("param", help="read a parameter (set it with VALUE), or list | save FILE | load FILE")
    p.add_argument("name", help="a parameter name, or list, save, load")
    p.add_argument("value", nargs="?", help="the value to set, or the FILE of save / load (MAVProxy NAME VALUE)")
    _link_args(p)
    p.set_defaults(func=cmd_param)


def _add_offboard(sub) -> None:
    p = sub.add_parser("offboard", help="stream an offboard target (20 Hz), then switch to OFFBOARD")
    osub = p.add_subparsers(dest="sub", required=True)
    for name, unit in (("position", "m"), ("velocity", "m/s")):
        q = osub.add_parser(name, help=f"a constant {name} target, local NED [{unit}]")
        for arg in ("a", "b", "c"):
            q.add_argument(arg, type=float, metavar={"a": "N", "b": "E", "c": "D"}[arg] if name == "position"
                           else {"a": "VN", "b": "VE", "c": "VD"}[arg])
        q.add_argument("--seconds", type=_SECONDS, default=10.0, help="simulation seconds in OFFBOARD (default 10)")
    q = osub.add_parser("trajectory", help="a CSV of t,north,east,down[,vn,ve,vd] (t [s], NED [m], [m/s])")
    q.add_argument("file")
    q.add_argument("--hold", type=cli.number(0, 1e6, unit="s"), default=0.0,
                   help="seconds to hold the last row after the end")
    # The stream options after each target's own arguments: where they appear in its --help.
    for q in osub.choices.values():
        q.add_argument("--rate", type=cli.number(0.1, 1000, unit="Hz"), default=20.0,
                       help="stream rate [Hz] (default 20)")
        q.add_argument("--prestream", type=cli.number(0, 60, unit="s"), default=1.0,
                       help="seconds of stream before the switch")
        q.add_argument("--arm", action="store_true", help="arm after switching to OFFBOARD")
        q.add_argument("--then", default="AUTO.LOITER", help="mode after the stream (default AUTO.LOITER; none: stay)")
        _link_args(q)
    p.set_defaults(func=cmd_offboard)


def _add_watch(sub) -> None:
    p = sub.add_parser("watch", help="a live terminal view: mode, position, attitude, tracking error, messages")
    p.add_argument("--once", action="store_true", help="print one frame and exit")
    p.add_argument("--every", type=cli.number(0.01, 3600, unit="s"), default=0.5, help="seconds between frames")
    _link_args(p)
    p.set_defaults(func=cmd_watch)


def _add_fault(sub) -> None:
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


def _add_telemetry(sub) -> None:
    p = sub.add_parser("telemetry", help="record and print telemetry; optionally plot it")
    p.add_argument("--seconds", type=_SECONDS, default=10.0, help="how long to record [s wall]")
    p.add_argument("--every", type=cli.number(0.01, 3600, unit="s"), default=1.0,
                   help="simulation seconds between printed lines")
    p.add_argument("--plot", help="PNG of the top view and the altitude")
    p.add_argument("--npz", help="write the recorded arrays (.npz)")
    _link_args(p)
    p.set_defaults(func=cmd_telemetry)


def _add_plot(sub) -> None:
    """``plot`` reads a log file, no vehicle: hence no ``--url`` / ``--timeout``."""
    p = sub.add_parser("plot", help="the paper's figures from a flight log (.ulg, or .tlog for what it holds)")
    p.add_argument("log", metavar="LOG")
    p.add_argument("--out", default="out/plot", help="folder for the PNGs (default out/plot)")
    p.add_argument("--html", action="store_true", help="also one self-contained HTML page (PNGs embedded)")
    p.set_defaults(func=cmd_plot)


_GROUPS = (_add_mission, _add_arming, _add_mode, _add_flight, _add_param, _add_offboard, _add_watch, _add_fault,
           _add_telemetry, _add_plot)
"""The command groups, in the order ``gcs --help`` lists them."""


def add_subcommands(sub) -> None:
    """Add ``demo`` and the MAVLink subcommands to the ``gcs`` subparsers.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``gcs`` parser's subparsers; each command is added in the order of `_GROUPS`, after ``demo``.
    """
    from gcs_tools import demo
    demo.add_parser(sub)
    for add in _GROUPS:
        add(sub)
