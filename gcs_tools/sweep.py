"""Fault sweep of Figure 9: scale every fault component together from 0 to 100 %.

For each scale the scenario is flown in process; the report gives the largest excess of the
Euler rates over the polytope's bound after the fault switches on, and whether (and when)
the flight diverged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs_tools.metrics import excess_of, max_abs_rate, table3
from gcs_tools.paper_flights import Scenario
from gcs_tools.simulate import simulate


@dataclass
class SweepPoint:
    """One flight of the sweep.

    Attributes
    ----------
    scale : float
        Fault scale in [0, 1].
    max_violation : float
        Largest rate excess over the bound after the fault [rad/s].
    max_rate : float
        Largest |Euler rate| after the fault [rad/s].
    max_error : float
        Largest position error over the flight [m].
    diverged : bool
    divergence : str
    omega_d : float
        Median |omega_d| of the plant from 0.5 s after the fault on [rad/s]: the gyroscopic
        speed the compensated fault holds (its transient excluded).
    """

    scale: float
    max_violation: float
    max_rate: float
    max_error: float
    diverged: bool
    divergence: str
    omega_d: float = float("nan")

    def to_json(self) -> dict:
        return {"scale": self.scale, "max_violation": self.max_violation, "max_rate": self.max_rate,
                "max_error": self.max_error, "bounded": not self.diverged, "divergence": self.divergence,
                "omega_d": self.omega_d}


def fault_sweep(scenario: Scenario, controller: str, gains, scales=None, rate_bound: float = 12 * np.pi,
                seed: int = 0, inner_factory=None, progress=print, point=None, **plant_overrides) -> list[SweepPoint]:
    """Fly the scenario once per fault scale (default 0, 5, ..., 100 %).

    Parameters
    ----------
    inner_factory : callable, optional
        Returns a fresh inner loop; default: the scenario's, modelling omega_d like the plant.
    point : callable, optional
        ``point(scale) -> SweepPoint`` instead of flying here (`sweep_point`): `gcs paper` hands
        in the points its worker processes flew.
    **plant_overrides
        PlantConfig fields, e.g. omega_d_source.
    """
    scales = np.linspace(0.0, 1.0, 21) if scales is None else np.asarray(scales, dtype=float)
    if point is None:
        def point(scale):
            return sweep_point(scenario, controller, gains, scale, rate_bound, seed, inner_factory, **plant_overrides)
    points = []
    for i, scale in enumerate(scales):
        p = point(float(scale))
        points.append(p)
        status = f"diverged ({p.divergence})" if p.diverged else "bounded"
        progress(f"  sweep {controller} [{i + 1:2d}/{len(scales)}] fault {100 * scale:5.1f} %: "
                 f"max rate {p.max_rate:9.2f} rad/s, violation {p.max_violation:9.2f} rad/s, "
                 f"max error {p.max_error:9.3f} m, omega_d {p.omega_d:7.0f} rad/s, {status}")
    return points


def sweep_point(scenario: Scenario, controller: str, gains, scale: float, rate_bound: float = 12 * np.pi,
                seed: int = 0, inner_factory=None, **plant_overrides) -> SweepPoint:
    """One flight of `fault_sweep`: the scenario with its fault scaled by `scale`."""
    if inner_factory is None:
        inner_factory = scenario.inner_factory(controller, plant_overrides.get("omega_d_source", "acting"))
    fc = scenario.flight_controller(controller, gains=gains, inner=inner_factory())
    log = simulate(scenario.plant(seed=seed, fault_scale=float(scale), **plant_overrides), fc, scenario.n_steps())
    return point_of_flight(scenario, scale, rate_bound, log)


def point_of_flight(scenario: Scenario, scale: float, rate_bound: float, log) -> SweepPoint:
    """The `SweepPoint` of a flight of the scenario with its fault scaled by `scale` (`log`)."""
    traj = scenario.trajectory()
    t_on = scenario.fault.t_on
    max_rate = max_abs_rate(log, t_on)
    row = table3(log, traj)
    held = log.t >= t_on + 0.5
    omega_d = float(np.median(np.abs(log.omega_d[held]))) if np.any(held) else float("nan")
    return SweepPoint(float(scale), excess_of(max_rate, rate_bound), 0.0 if max_rate is None else max_rate,
                      max(row["max_e_x"], row["max_e_y"], row["max_e_z"]), log.diverged, log.divergence, omega_d)
