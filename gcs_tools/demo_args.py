"""The ``gcs demo`` command line, without the demo: `gcs --help` lists it without importing the
launcher, the shells, numba or pymavlink (:mod:`gcs_tools.demo` is imported when the demo runs)."""
from __future__ import annotations

__all__ = ["DEFAULT_CONTROLLER", "CONTROLLER_WHY", "add_parser"]

DEFAULT_CONTROLLER = "lmi"
CONTROLLER_WHY = ("default lmi, the paper's design (autopilot/control/designs/lmi_bebe7c5c1caa.npz, "
                  "lmi_design.flight_design()): it tracks the square to centimetres (cross-track 0.03 m "
                  "against 0.10 m for ekf_lqr). It lands level since the vehicle keeps a thrust floor "
                  "(MPC_THR_MIN) and resets its integrators while maybe landed, as PX4 does; before that, "
                  "most LMI touchdowns tumbled")


def add_parser(sub) -> None:
    """The ``demo`` subcommand on an argparse subparsers object."""
    p = sub.add_parser("demo", help="fly a square mission over MAVLink against a SITL child process",
                       description="Fly a take-off, a 20 m square at 10 m and an RTL over MAVLink against a "
                                   "SITL child process on free ports; print progress, write plots. About 30 s "
                                   "of wall clock at the default speed.")
    p.add_argument("--speed", type=float, default=5.0,
                   help="simulation speed factor (x real time; default 5: about 30 s of wall clock)")
    p.add_argument("--controller", choices=["lmi", "ekf_lqr"], default=DEFAULT_CONTROLLER,
                   help=CONTROLLER_WHY)
    p.add_argument("--out", default="out/demo", help="folder for the plots, telemetry, mission and log")
    p.add_argument("--gcs-port", type=int, default=0, help="loopback port of the vehicle's GCS link (0: free)")
    p.add_argument("--api-port", type=int, default=0, help="loopback port of the vehicle's API link (0: free)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    from gcs_tools.demo import cmd_demo
    return cmd_demo(args)
