"""The plant's 1 kHz step with the environment on (wind, Dryden turbulence, a gust, drag) against
the step in still air (the paper's plant), measured in one run.

    python bench/wind_step.py              # 9 rounds x 200,000 steps each
    python bench/wind_step.py --rounds 15

Each round steps two plants (still air, and 5 m/s wind with moderate turbulence and a gust)
through the plant's compiled step (`sitl.plant._plant_step`, the kernel every runner calls) in
a compiled loop, alternating which goes first, so both see the machine alike; it prints the
per-step time of each (the minimum over rounds: interference only adds time) and the ratio
wind/still, then the same through `Plant.step` (one Python call a step, as the in-process runner).
"""
from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from quadwire.plant_config import PlantConfig
from sitl.plant import Plant, _plant_step


@numba.njit(cache=True)
def _steps(memory, command, n):
    for k in range(n):
        _plant_step(memory, command, k)
    return memory[0].state[0]


def _plants():
    still = Plant(initial_state=[0, 0, 10] + [0] * 9)
    windy = Plant(config=PlantConfig.from_dict({"environment": {
        "wind_speed": 5.0, "turbulence": "moderate", "gusts": [{"t_on": 0.0, "duration": 600.0, "speed": 2.0}]}}),
        initial_state=[0, 0, 10] + [0] * 9)
    return still, windy


def _kernel_time(plant, command, n) -> float:
    t = time.perf_counter()
    _steps(plant.memory, command, n)
    return (time.perf_counter() - t) / n


def _python_time(plant, command, n) -> float:
    step = plant.step
    t = time.perf_counter()
    for _ in range(n):
        step(command)
    return (time.perf_counter() - t) / n


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--steps", type=int, default=200_000)
    args = ap.parse_args(argv)
    still, windy = _plants()
    command = np.array([still.params.m * still.params.g, 0.0, 0.0, 0.0])
    for p in (still, windy):  # compile / load, then the measured rounds
        _kernel_time(p, command, 10)
        _python_time(p, command, 10)
    best = {"kernel": [np.inf, np.inf], "Plant.step": [np.inf, np.inf]}
    for r in range(args.rounds):
        order = (0, 1) if r % 2 == 0 else (1, 0)
        for i in order:
            p = (still, windy)[i]
            p.state[:] = [0, 0, 10] + [0] * 9
            best["kernel"][i] = min(best["kernel"][i], _kernel_time(p, command, args.steps))
            best["Plant.step"][i] = min(best["Plant.step"][i], _python_time(p, command, args.steps // 10))
    for what, (a, b) in best.items():
        print(f"{what:>10}: still air {a * 1e9:7.1f} ns/step, wind + turbulence + gust + drag {b * 1e9:7.1f} "
              f"ns/step, +{(b - a) * 1e9:.1f} ns")
    print(f"wind/still ratio (kernel): {best['kernel'][1] / best['kernel'][0]:.2f}")
    print(f"wind/still ratio (Plant.step): {best['Plant.step'][1] / best['Plant.step'][0]:.2f}")


if __name__ == "__main__":
    main()
