"""The plant's command-line options (shared by `sitl plant` and `sitl up`), apart from the plant:
`sitl up` parses them in a launcher that imports neither numba nor the simulation."""
from __future__ import annotations

import argparse

from quadwire import cli, plant_options

__all__ = ["add_plant_arguments"]


def _truth_rows(text: str) -> int:
    """--truth-every's value: 1 to `quadwire.wire.TRUTH_MAX_ROWS` rows (the wire module, and numpy with
    it, imported only when the option is given: `sitl up`'s launcher imports no numpy, issue 23)."""
    from quadwire import wire

    return cli.integer(1, wire.TRUTH_MAX_ROWS)(text)


def add_plant_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the plant (shared by `sitl plant` and `sitl up`)."""
    g = parser.add_argument_group("plant")
    g.add_argument("--seed", type=cli.integer(0, 2**32 - 1), default=0, help="seed of the sensor noise (default 0)")
    g.add_argument("--duration", type=cli.number(0, 1e7, lo_open=True, unit="s"), default=None,
                   help="seconds to fly (default: the scenario's; vehicle mode: until stopped)")
    g.add_argument("--no-sensors", action="store_true",
                   help="vehicle mode: no raw sensors (IMU, GNSS, baro, mag: `sitl.sensors`) published")
    g.add_argument("--lockstep", action="store_true",
                   help="lockstep, as fast as possible (with --speed: paced lockstep)")
    g.add_argument("--speed", type=cli.number(0, 1000, lo_open=True, unit="times real time"), default=None,
                   metavar="N",
                   help="lockstep paced to N times real time (1 = real time)")
    g.add_argument("--hold-time", type=cli.number(0, 10, lo_open=True, unit="s"), default=0.1, metavar="S",
                   help="real time: hold a silent autopilot's last command S wall seconds, then cut thrust "
                        "(default 0.1)")
    g.add_argument("--max-lag", type=cli.number(0, 10, unit="s"), default=0.003, metavar="S",
                   help="real time: the plant waits (its clock stretched, as a real-time factor below 1) "
                        "while the autopilot's newest command is more than S behind it, for at most the "
                        "hold time; 0: free-running whatever the autopilot's lag (default 0.003)")
    g.add_argument("--retransmit", type=cli.number(0.01, 60, unit="s"), default=0.25, metavar="S",
                   help="lockstep: send a sample again after S wall seconds without answer (default 0.25)")
    g.add_argument("--truth-every", type=_truth_rows, default=100, metavar="N",
                   help="ground-truth rows per message (default 100)")
    g.add_argument("--await-truth", action="store_true",
                   help="start only once something subscribes to the ground truth")
    g.add_argument("--log", default=None, metavar="FILE.npz", type=cli.writable_path,
                   help="write the flight's arrays to this file")
    plant_options.add_world_arguments(parser, "plant world (vehicle mode)")
