"""The navigation EKF (`autopilot.estimation`): its accuracy in a shipped mission and its cost.

    python bench/estimator.py                       # the ekf_square mission, 9 rounds of cost
    python bench/estimator.py --scenario takeoff_hover_land --rounds 5 --skip-cost

1. Accuracy: the shipped scenario flown by the embedded backend (the one-process SITL, default
   sensors, calm air, QP_NAV_SRC 1: the vehicle flies on the EKF) with its flight log; from the
   .ulg (pyulog) `vehicle_local_position` (the estimate the vehicle flew on) against
   `vehicle_local_position_groundtruth` at the same timestamps: RMS and worst horizontal and
   vertical error while armed (issue 21's target: RMS horizontal <= 0.3 m).
2. Cost, in alternating rounds (the host's swings hit all alike), medians:
   - the compiled EKF window (`NavigationEkf.window`: predict, and the fusions due) on a
     recorded stream of the plant's sensors, per window (10 ms) and per 1 kHz step;
   - the one-process SITL step (`gcs_tools.standalone.Simulation`, boundaries every 10 ms,
     hovering at 5 m) with sensors and the EKF flown on, with sensors and QP_NAV_SRC 0 (the
     EKF runs for telemetry, the outer loops fly the exact state), and without sensors.

Printed: the figures, each cost "a / b = ratio".
"""
from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from sensor_cost import _sim_round  # bench/: the one-process SITL's round, boundaries every 10 ms


def accuracy(scenario: str) -> None:
    from pyulog import ULog

    from gcs_tools.scenario_tests.embedded import EmbeddedBackend
    from gcs_tools.scenario_tests.engine import run_scenario
    from gcs_tools.scenario_tests.runner import shipped_files
    from gcs_tools.scenario_tests.schema import load_file

    path = {f.stem: f for f in shipped_files()}[scenario]
    sc = load_file(path)
    with tempfile.TemporaryDirectory() as tmp:
        ulg = Path(tmp) / f"{scenario}.ulg"
        res = run_scenario(sc, lambda s: EmbeddedBackend(s, ulog_path=ulg), file=str(path))
        log = ULog(str(ulg), ["vehicle_local_position", "vehicle_local_position_groundtruth"])
    est = log.get_dataset("vehicle_local_position").data
    truth = log.get_dataset("vehicle_local_position_groundtruth").data
    at = {int(t): i for i, t in enumerate(truth["timestamp"])}
    pairs = [(i, at[int(t)]) for i, t in enumerate(est["timestamp"]) if int(t) in at]
    ie, it = (np.array(v) for v in zip(*pairs))
    dn = est["x"][ie] - truth["x"][it]
    de = est["y"][ie] - truth["y"][it]
    dd = est["z"][ie] - truth["z"][it]
    h = np.hypot(dn, de)
    print(f"accuracy ({scenario}, {'passed' if res.passed else 'FAILED'}, {len(pairs)} samples of "
          f"{(truth['timestamp'][-1] - truth['timestamp'][0]) * 1e-6:.0f} s armed): horizontal RMS "
          f"{math.sqrt(np.mean(h ** 2)):.3f} m, worst {h.max():.3f} m; vertical RMS "
          f"{math.sqrt(np.mean(dd ** 2)):.3f} m, worst {np.abs(dd).max():.3f} m")


def _stream(seconds: float):
    """Raw sensors of the plant at rest, 1 s then a second of a 2 m/s climb, one array per window end."""
    from sitl.sensors import SensorConfig, SensorModel

    model = SensorModel(SensorConfig(), seed=1)
    x = np.zeros(12)
    out = []
    for k in range(int(seconds / 1e-3)):
        if k > 1000:
            x[5] = 2.0
            x[2] += 2.0e-3
        raw = model.update(x, k)
        if (k + 1) % 10 == 0:
            out.append((k, raw.copy()))
    return out


def _ekf_round(stream) -> float:
    from autopilot.estimation.estimator import EkfConfig, NavigationEkf

    f = NavigationEkf(EkfConfig())
    window = f.window
    t0 = time.perf_counter()
    for k, raw in stream:
        window(k, raw)
    return (time.perf_counter() - t0) / len(stream)


def _hovering(nav_src: int, sensors: bool):
    from autopilot.mavlink.dialect import mavlink2 as M
    from autopilot.parameters import ParameterRegistry
    from gcs_tools.standalone import make_simulation

    sim = make_simulation(ParameterRegistry(overrides={"QP_NAV_SRC": nav_src}), seed=1, sensors=sensors)
    _sim_round(sim, 500)

    def command(cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        return sim.handle(M.MAVLink_command_long_message(1, 1, cmd, 0, *p), 0.0)
    command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 493.0)
    _sim_round(sim, 8000)
    assert sim.vehicle.status.flying and sim.plant.state[2] > 4.0, "the bench vehicle did not take off"
    return sim


def _reference_round(n: int = 20_000) -> float:
    """A compiled call that reads a 15 x 15 array once (the host's speed, to read the others by)."""
    import numba

    @numba.njit
    def touch(P):
        s = 0.0
        for i in range(15):
            for j in range(15):
                s += P[i, j]
        return s
    P = np.eye(15)
    touch(P)
    t0 = time.perf_counter()
    for _ in range(n):
        touch(P)
    return (time.perf_counter() - t0) / n


def cost(rounds: int, steps: int) -> None:
    ref = min(_reference_round() for _ in range(rounds))
    print(f"host reference: a compiled call summing a 15 x 15 array {ref * 1e6:.2f} us (fastest of {rounds})")
    stream = _stream(10.0)
    _ekf_round(stream)
    alone = [_ekf_round(stream) for _ in range(rounds)]
    w, best = statistics.median(alone), min(alone)
    print(f"EKF window (compiled, predict + fusions due, {len(stream)} windows of a recorded stream): "
          f"{w * 1e6:.2f} us a window (10 ms), {w * 1e5:.3f} us a 1 kHz step; median of {rounds} rounds "
          f"(fastest round {best * 1e6:.2f} us a window: the host's load shows in the median)")
    sims = {"sensors + EKF flown": _hovering(1, True), "sensors, QP_NAV_SRC 0": _hovering(0, True),
            "no sensors": _hovering(0, False)}
    times = {name: [] for name in sims}
    for _ in range(rounds):
        for name, sim in sims.items():
            times[name].append(_sim_round(sim, steps))
    med = {name: statistics.median(v) for name, v in times.items()}
    base = med["no sensors"]
    print("one-process SITL step, hovering at 5 m, boundaries every 10 ms (median of "
          f"{rounds} rounds of {steps} steps):")
    for name, v in med.items():
        print(f"  {name}: {v * 1e6:.2f} us / no sensors {base * 1e6:.2f} us = {v / base:.2f}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="ekf_square")
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--skip-accuracy", action="store_true")
    p.add_argument("--skip-cost", action="store_true")
    args = p.parse_args(argv)
    if not args.skip_accuracy:
        accuracy(args.scenario)
    if not args.skip_cost:
        cost(args.rounds, args.steps)


if __name__ == "__main__":
    main()
