"""A paper flight on the split SITL: its plant and its controller, each in its own process.

`sitl up --scenario NAME` (NAME a paper flight of `gcs_tools/paper_flights/`, e.g. surveillance or
lemniscate) starts these two instead of the vehicle-mode processes:

    python -m gcs_tools.split_paper_flight plant --scenario surveillance [sitl plant options]
    python -m gcs_tools.split_paper_flight autopilot --scenario surveillance [autopilot options]

A paper flight's file composes both halves (the plant's start, fault and noise; the controller's
trajectory and gains), so its host lives here, where importing both is allowed; the process
shells themselves (`sitl.plant_process.serve`, `autopilot.shells.fc_process.serve_controller`) take
the objects built here and only move bytes.
"""
from __future__ import annotations

import sys

from autopilot.shells import fc_process
from gcs_tools.paper_flights import load_scenario
from quadwire import wire
from sitl import plant_process

EXIT_USAGE = 2


def _paper_flight(args, who: str):
    try:
        return load_scenario(args.scenario)
    except (FileNotFoundError, ValueError, KeyError) as e:
        print(f"{who}: {e}", file=sys.stderr, flush=True)
        return None


def add_paper_flight_arguments(parser) -> None:
    """The options a paper flight adds to either process."""
    parser.add_argument("--scenario", required=True, help="the paper flight to fly (name or file)")
    parser.add_argument("--no-fault", action="store_true", help="fly without the paper flight's actuator fault")


def plant_main(argv=None) -> int:
    parser = plant_process.build_parser("python -m gcs_tools.split_paper_flight plant")
    add_paper_flight_arguments(parser)
    args = parser.parse_args(argv)
    flight = _paper_flight(args, "plant")
    if flight is None:
        return EXIT_USAGE
    plant = flight.plant(seed=args.seed, with_fault=not args.no_fault)
    return plant_process.serve(args, plant, flight.n_steps(plant.config.Ts), wire.PlantMode.SCENARIO,
                               f"paper flight {args.scenario}", ground=False)


def autopilot_main(argv=None) -> int:
    parser = fc_process.build_parser()
    parser.prog = "python -m gcs_tools.split_paper_flight autopilot"
    add_paper_flight_arguments(parser)
    args = parser.parse_args(argv)
    flight = _paper_flight(args, "autopilot")
    if flight is None:
        return EXIT_USAGE
    controller_name = args.controller or "lmi"
    name = controller_name.replace("-", "_")
    return fc_process.serve_controller(args, lambda: flight.flight_controller(name),
                                       f"paper flight {args.scenario}, controller {controller_name}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["plant"]:
        return plant_main(argv[1:])
    if argv[:1] == ["autopilot"]:
        return autopilot_main(argv[1:])
    print("usage: python -m gcs_tools.split_paper_flight {plant|autopilot} --scenario NAME [options]", file=sys.stderr)
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
