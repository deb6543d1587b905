"""What the plant's raw sensors cost (`sitl.sensors`): the plant step with them and without.

    python bench/sensor_cost.py                  # default: 9 rounds of 20,000 steps
    python bench/sensor_cost.py --rounds 15 --steps 50000

1. The plant step alone (`Plant.measure` then `Plant.step` with a hover command, the
   in-process runner's two calls) with and without `SensorModel.update` after the measurement,
   in alternating rounds so the host's swings hit both alike: the median per-step time of each
   and their ratio, and the sensor update alone.
2. The one-process SITL (`gcs_tools.standalone.Simulation`: vehicle, plant, step boundaries
   every 10 ms) on the ground, made with and without sensors, in alternating rounds: the median
   per-step time of each and their ratio.

Printed: one line per part, "with / without = ratio".
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _plant_round(plant, sensors, command, n: int) -> float:
    sample = plant.new_sample()
    state = plant.state
    measure, step = plant.measure, plant.step
    t0 = time.perf_counter()
    if sensors is None:
        for _ in range(n):
            measure(sample)
            step(command)
    else:
        update = sensors.update
        for _ in range(n):
            measure(sample)
            update(state, plant.k)
            step(command)
    return (time.perf_counter() - t0) / n


def _sensor_round(sensors, state, k0: int, n: int) -> float:
    update = sensors.update
    t0 = time.perf_counter()
    for k in range(k0, k0 + n):
        update(state, k)
    return (time.perf_counter() - t0) / n


def _sim_round(sim, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n // 10):
        sim.run_steps(10)
        sim.poll(0.0)
    return (time.perf_counter() - t0) / n


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--steps", type=int, default=20_000)
    args = p.parse_args(argv)

    from gcs_tools.standalone import make_simulation
    from sitl.plant import vehicle_plant
    from sitl.sensors import vehicle_sensors

    bare, sensed = vehicle_plant(1), vehicle_plant(1)
    sensors = vehicle_sensors(sensed, 1)
    sensors.warm_up()
    hover = np.array([bare.params.hover_thrust, 0.0, 0.0, 0.0])
    for plant in (bare, sensed):  # off the ground: the plant really integrates
        plant.state[2] = 100.0
    _plant_round(bare, None, hover, 100)
    _plant_round(sensed, sensors, hover, 100)
    off, on, alone = [], [], []
    for _ in range(args.rounds):
        off.append(_plant_round(bare, None, hover, args.steps))
        on.append(_plant_round(sensed, sensors, hover, args.steps))
        alone.append(_sensor_round(sensors, sensed.state, sensed.k, args.steps))
    a, b = statistics.median(on), statistics.median(off)
    print(f"plant step: with sensors {a * 1e6:.2f} us / without {b * 1e6:.2f} us = {a / b:.2f} "
          f"(SensorModel.update alone {statistics.median(alone) * 1e6:.2f} us; median of {args.rounds} rounds "
          f"of {args.steps} steps)")

    sims = make_simulation(seed=1, sensors=True), make_simulation(seed=1, sensors=False)
    for sim in sims:
        _sim_round(sim, 1000)
    with_s, without_s = [], []
    for _ in range(args.rounds):
        with_s.append(_sim_round(sims[0], args.steps // 4))
        without_s.append(_sim_round(sims[1], args.steps // 4))
    a, b = statistics.median(with_s), statistics.median(without_s)
    print(f"one-process SITL step (on the ground, boundaries every 10 ms): with sensors {a * 1e6:.2f} us / "
          f"without {b * 1e6:.2f} us = {a / b:.2f}")


if __name__ == "__main__":
    main()
