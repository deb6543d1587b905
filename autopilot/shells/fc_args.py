"""The autopilot's command-line options (shared by `autopilot` and `sitl up`), apart from the
autopilot: `sitl up` parses them in a launcher that imports neither numba nor the vehicle, nor
numpy and pymavlink (issue 23 item 4: the launcher runs beside both processes as they start)."""
from __future__ import annotations

import argparse
import os

from quadwire import cli

__all__ = ["CONTROLLERS", "PLANT_LOST_LINGER", "add_fc_arguments", "add_link_arguments", "mavlink_argv",
           "parse_udp_target", "EXIT_DONE", "EXIT_ERROR", "EXIT_USAGE", "EXIT_PLANT_LOST", "EXIT_INTERRUPTED"]

CONTROLLERS = ("lmi", "ekf-lqr")
EXIT_DONE, EXIT_ERROR, EXIT_USAGE, EXIT_PLANT_LOST, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
"""The autopilot process's exit statuses (`autopilot.shells.fc_process`; the shells return them)."""
PLANT_LOST_LINGER = 3.0
"""Vehicle mode: wall seconds a vehicle whose plant died keeps heartbeating (system_status
EMERGENCY, a STATUSTEXT first) before the process exits, so a GCS sees why it vanished
(`autopilot.shells.vehicle_shell`; here for `sitl up`, which gives the autopilot that long)."""


def add_fc_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the autopilot (shared by `autopilot` and `sitl up`)."""
    g = parser.add_argument_group("autopilot")
    g.add_argument("--controller", choices=CONTROLLERS + ("ekf_lqr",), default=None,
                   help="inner loop: the paper's LMI observer-based feedback or the EKF-LQR baseline "
                   "(default lmi; vehicle mode: sets QP_CTRL, default its parameter value)")
    g.add_argument("--sample-timeout", type=cli.number(0.01, 60, unit="s"), default=0.2, metavar="S",
                   help="real time: FAILSAFE after S wall seconds without a sensor sample (default 0.2)")
    m = parser.add_argument_group("MAVLink (vehicle mode)")
    add_link_arguments(m)
    m.add_argument("--poll-ms", type=cli.number(1, 1000, unit="ms"), default=10.0, metavar="MS",
                   help="simulation time between the step boundaries where MAVLink is handled (default 10)")
    m.add_argument("--log-dir", type=cli.log_dir, default="logs", metavar="DIR",
                   help="write a .ulg + .tlog pair per arming into DIR/YYYY-MM-DD/HH_MM_SS.* (UTC), ground truth "
                   "from sitl/truth, and serve DIR over log download (default logs; none or off: no logs)")
    m.add_argument("--no-log", dest="log_dir", action="store_const", const="", help="no flight logs (--log-dir off)")


def add_link_arguments(group) -> None:
    """The MAVLink link and parameter options of every vehicle shell (`autopilot`, standalone)."""
    group.add_argument("--gcs", default="127.0.0.1:14550", metavar="HOST:PORT", type=cli.host_port,
                       help="GCS link target ('' to disable; default 127.0.0.1:14550)")
    group.add_argument("--api", default="127.0.0.1:14540", metavar="HOST:PORT", type=cli.host_port,
                       help="API (MAVSDK) link target ('' to disable; default 127.0.0.1:14540)")
    group.add_argument("--bind", default="127.0.0.1", type=cli.local_address,
                       help="local address of the links (default 127.0.0.1)")
    group.add_argument("--tcp", type=cli.port, default=None, metavar="PORT",
                       help="also serve MAVLink over TCP on this port")
    group.add_argument("--payload", type=cli.port, default=None, metavar="PORT",
                       help="also listen on this UDP port for the vehicle's components (a battery, a gimbal), "
                            "forwarding between them and the other links (PX4 SITL's payload link: 14280; "
                            "default off)")
    group.add_argument("--params", default=None, metavar="FILE", type=cli.existing_file,
                       help="parameter file to load (MAVProxy or QGC format)")
    group.add_argument("--signing-key", default=None, metavar="FILE", type=cli.existing_file,
                       help="MAVLink 2 signing: the 32-byte key (64 hex digits, or a passphrase hashed with SHA-256); "
                            "unsigned and badly signed frames are then refused")
    group.add_argument("--signing-setup-link", default=None, metavar="LINK", choices=("gcs", "api", "tcp"),
                       help="the one link on which an unsigned SETUP_SIGNING is accepted (as PX4's USB; default "
                            "none: only one signed with the current key)")
    group.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", type=cli.param_assignment,
                       help="set a parameter (repeatable)")


def parse_udp_target(text: str) -> tuple[str, int]:
    """"host:port" -> (host, port)."""
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1"), int(port)


def mavlink_argv(args) -> list[str]:
    """The MAVLink options of `args` as command-line arguments (for `sitl up` to forward)."""
    out = ["--gcs", args.gcs, "--api", args.api, "--bind", args.bind, "--poll-ms", str(args.poll_ms),
           "--log-dir", os.path.abspath(args.log_dir) if args.log_dir else "off"]
    if args.tcp is not None:
        out += ["--tcp", str(args.tcp)]
    if getattr(args, "payload", None) is not None:
        out += ["--payload", str(args.payload)]
    if args.params:
        out += ["--params", args.params]
    if args.signing_key:
        out += ["--signing-key", args.signing_key]
    if getattr(args, "signing_setup_link", None):
        out += ["--signing-setup-link", args.signing_setup_link]
    for item in args.param:
        out += ["--param", item]
    return out
