"""Scenario flights of the split SITL: a scenario file's plant and controller, each in its process.

`sitl up --scenario NAME` starts these two instead of the vehicle-mode processes:

    python -m gcs_tools.split_scenario plant --scenario surveillance [sitl plant options]
    python -m gcs_tools.split_scenario autopilot --scenario surveillance [autopilot options]

A scenario file composes both halves (the plant's start, fault and noise; the controller's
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


def _scenario(args, who: str):
    try:
        return load_scenario(args.scenario)
    except (FileNotFoundError, ValueError, KeyError) as e:
        print(f"{who}: {e}", file=sys.stderr, flush=True)
        return None


def add_scenario_arguments(parser) -> None:
    """The options a scenario flight adds to either process (and to `sitl up`)."""
    parser.add_argument("--scenario", required=True, help="the scenario to fly (name or file)")
    parser.add_argument("--no-fault", action="store_true", help="fly without the scenario's actuator fault")


def plant_main(argv=None) -> int:
    parser = plant_process.build_parser("python -m gcs_tools.split_scenario plant")
    add_scenario_arguments(parser)
    args = parser.parse_args(argv)
    scenario = _scenario(args, "plant")
    if scenario is None:
        return EXIT_USAGE
    plant = scenario.plant(seed=args.seed, with_fault=not args.no_fault)
    return plant_process.serve(args, plant, scenario.n_steps(plant.config.Ts), wire.PlantMode.SCENARIO,
                               f"scenario {args.scenario}", ground=False)


def autopilot_main(argv=None) -> int:
    parser = fc_process.build_parser()
    parser.prog = "python -m gcs_tools.split_scenario autopilot"
    add_scenario_arguments(parser)
    args = parser.parse_args(argv)
    scenario = _scenario(args, "autopilot")
    if scenario is None:
        return EXIT_USAGE
    controller_name = args.controller or "lmi"
    name = controller_name.replace("-", "_")
    return fc_process.serve_controller(args, lambda: scenario.flight_controller(name),
                                       f"scenario {args.scenario}, controller {controller_name}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["plant"]:
        return plant_main(argv[1:])
    if argv[:1] == ["autopilot"]:
        return autopilot_main(argv[1:])
    print("usage: python -m gcs_tools.split_scenario {plant|autopilot} --scenario NAME [options]", file=sys.stderr)
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
