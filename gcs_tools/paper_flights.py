"""The paper's flights: the trajectory, the fault, the noise and the paper's reference numbers.

Not the YAML scenario tests of the MAVLink vehicle (`gcs_tools.scenario_tests`): these are the
paper's own scenarios (surveillance, lemniscate), flown in process by `gcs paper`, the tuning
and the sweeps. A paper flight is a JSON file (see `gcs_tools/paper_flights/`). Segments are flown in order from
`start` (paper frame, z up, metres, seconds):

    {"type": "point_to_point", "t0": 1.0, "t1": 10.0, "to": [0, 0, 20]}        eqs. (15)-(18)
    {"type": "lemniscate", "t0": 10.0, "t1": 65.0, "half_width": 1.35,
     "center": [0, 0], "altitude": 3.1, "rate": 1.0}                              eq. (19)
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from autopilot.control.controllers import make_inner_loop
from autopilot.control.flight_controller import FlightController
from autopilot.control.outer_loop import PAPER_GAINS, OuterGains
from autopilot.control.trajectories import BernsteinSegment, LemniscateSegment, Trajectory
from quadwire.airframe import PAPER_ANGLE_NOISE_VAR
from quadwire.faults import NO_FAULT, ActuatorFault
from sitl.plant import Plant, PlantConfig

PAPER_FLIGHT_DIR = Path(__file__).with_name("paper_flights")
SCENARIO_DIR = PAPER_FLIGHT_DIR


@dataclass(frozen=True)
class Scenario:
    """One flight to reproduce.

    Attributes
    ----------
    name, description : str
    duration : float
        Flight length [s].
    start : tuple
        Initial position [m].
    segments : tuple of dict
        Trajectory segments (module docstring).
    fault : ActuatorFault
        The scenario's actuator fault.
    angle_noise_var : float
        Variance of the angle noise [rad^2].
    gamma : float
        Weight of the rate-bound penalty (14) used when tuning for this scenario.
    paper_gains : dict
        Controller name -> key of `PAPER_GAINS`.
    paper_table3 : dict
        {"fault"|"no_fault": {controller: [6 numbers]}}, Table 3 of the paper.
    """

    name: str
    description: str
    duration: float
    start: tuple
    segments: tuple
    fault: ActuatorFault = NO_FAULT
    angle_noise_var: float = PAPER_ANGLE_NOISE_VAR
    gamma: float = 0.0
    paper_gains: dict = field(default_factory=dict)
    paper_table3: dict = field(default_factory=dict)

    def trajectory(self) -> Trajectory:
        """The planner for this scenario."""
        traj = Trajectory()
        at = tuple(self.start)
        for seg in self.segments:
            kind = seg["type"]
            if kind == "point_to_point":
                traj.append(BernsteinSegment.point_to_point(seg["t0"], seg["t1"], at, seg["to"]))
                at = tuple(seg["to"])
            elif kind == "lemniscate":
                lem = LemniscateSegment(seg["t0"], seg["t1"], seg["half_width"], seg.get("center", (0.0, 0.0)),
                                        seg.get("altitude", at[2]), seg.get("rate", 1.0))
                traj.append(lem)
                at = tuple(lem.end_point)
            else:
                raise ValueError(f"scenario {self.name}: unknown segment type {kind!r}")
        return traj

    def n_steps(self, Ts: float = 1e-3) -> int:
        """Steps of Ts in the flight."""
        return int(round(self.duration / Ts))

    def plant(self, seed: int = 0, with_fault: bool = True, fault_scale: float = 1.0,
              **config_overrides) -> Plant:
        """A plant at the start point with this scenario's noise and (optionally) fault."""
        config = replace(PlantConfig(angle_noise_var=self.angle_noise_var), **config_overrides)
        fault = self.fault.scaled(fault_scale) if with_fault else NO_FAULT
        state = [0.0] * 12
        state[0:3] = self.start
        return Plant(config=config, fault=fault, seed=seed, initial_state=state)

    def gains(self, controller: str, which: str = "paper") -> OuterGains:
        """The paper's outer gains for a controller in this scenario."""
        return PAPER_GAINS[self.paper_gains[controller]]

    def inner_factory(self, controller: str, omega_d_source: str = "acting", **inner_options):
        """A callable returning a fresh inner loop of `controller` for this scenario's noise."""
        def make():
            return make_inner_loop(controller, angle_noise_var=self.angle_noise_var,
                                   omega_d_source=omega_d_source, **inner_options)
        return make

    def flight_controller(self, controller: str = "lmi", gains: OuterGains | None = None,
                          inner=None, omega_d_source: str = "acting", **inner_options) -> FlightController:
        """The cascade for `controller` ("lmi" or "ekf_lqr") flying this scenario.

        `gains` default to the paper's for this controller; `inner` to a new inner loop of
        the controller (see `make_inner_loop`) whose model of omega_d matches the plant's.
        """
        if inner is None:
            inner = self.inner_factory(controller, omega_d_source, **inner_options)()
        gains = gains or self.gains(controller)
        return FlightController(inner, gains, self.trajectory())


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (a file in `gcs_tools/paper_flights/`) or by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.json"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.json")))
        raise FileNotFoundError(f"no scenario {name_or_path!r} (known: {known})")
    raw = json.loads(path.read_text())
    fault = ActuatorFault(**raw["fault"]) if raw.get("fault") else NO_FAULT
    return Scenario(name=raw["name"], description=raw.get("description", ""),
                    duration=float(raw["duration"]), start=tuple(raw.get("start", (0.0, 0.0, 0.0))),
                    segments=tuple(raw["segments"]), fault=fault,
                    angle_noise_var=float(raw.get("angle_noise_var", PAPER_ANGLE_NOISE_VAR)),
                    gamma=float(raw.get("gamma", 0.0)), paper_gains=raw.get("paper_gains", {}),
                    paper_table3=raw.get("paper_table3", {}))


PAPER_SCENARIOS = ("surveillance", "lemniscate")

PaperFlight = Scenario
load_paper_flight = load_scenario
"""The names that say which kind of scenario: a paper flight (the JSON files here)."""
