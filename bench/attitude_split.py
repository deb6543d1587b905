"""What QP_ATT_SRC 1 costs the split vehicle's 1 kHz answer (`autopilot/shells/vehicle_shell.py`).

    python bench/attitude_split.py                    # 9 rounds of 20,000 steps; 3 split pairs of 10 s
    python bench/attitude_split.py --rounds 15 --split-rounds 5

1. In this process, the shell's work per SAMPLE without the transport: `Vehicle.step` of a
   vehicle on the ground with QP_ATT_SRC 0, against `ImuFeed.offer` (the newest SENSORS taken
   from a ring of signed messages, checked, its raw sensors offered: `autopilot/shells/imu_feed.py`) plus
   `Vehicle.step` with QP_ATT_SRC 1 (the filter's compiled step), alternating rounds: medians
   and their difference (Zenoh's try_recv of the SENSORS message, ~1 us, is not in it).
2. The split vehicle (`sitl up --lockstep`, vehicle mode, on the ground, both processes pinned
   to one CPU) for 10 s of simulation with QP_ATT_SRC 0 and 1 (QP_TUNING 3, MPC_Z_P 5), in
   alternating order: the autopilot's CPU per step and the steps per second of wall time, the
   medians and the ratios 1 / 0.

Printed: one line per part, "QP_ATT_SRC 1 / 0".
"""
from __future__ import annotations

import argparse
import collections
import os
import re
import statistics
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from autopilot import parameters as P  # noqa: E402
from autopilot.parameters import ParameterRegistry  # noqa: E402
from autopilot.shells.imu_feed import ImuFeed  # noqa: E402
from autopilot.vehicle.vehicle import Vehicle  # noqa: E402
from quadwire import mac, wire  # noqa: E402
from quadwire.transport import free_port, free_port_pair  # noqa: E402
from sitl.plant import vehicle_plant  # noqa: E402
from sitl.sensors import vehicle_sensors  # noqa: E402

RUN = 0x1234


def _messages(n: int, key: mac.BusKey) -> list[bytes]:
    """n signed SENSORS messages of a plant at rest (`sitl.sensors`), steps 0..n-1."""
    plant = vehicle_plant(0)
    model = vehicle_sensors(plant, 0)
    return [key.sign(wire.encode_sensors(RUN, k, model.update(plant.state, k))) for k in range(n)]


def _round(src: int, messages, key, n: int) -> float:
    """Seconds per answer: the shell's gyro offer (QP_ATT_SRC 1: SENSORS(k - 1) arrived before
    SAMPLE(k), as in lockstep; every 10th step a boundary takes the messages before it) and
    `Vehicle.step`."""
    vehicle = Vehicle(ParameterRegistry(overrides={P.QP_ATT_SRC: src}))
    vehicle.attitude.expect_imu_before()
    ready: list = []
    held: collections.deque = collections.deque(maxlen=32)
    feed = ImuFeed(lambda: ready.pop() if ready else None, held, vehicle.attitude, key.words)
    step, offer = vehicle.step, feed.offer
    sample = np.zeros(wire.N_SENSOR)
    t0 = time.perf_counter()
    if src:
        for k in range(1, n):
            ready.append(messages[k - 1])
            if k % 10 == 0 and held:
                feed.routed = held.pop()
                held.clear()   # what the boundary takes
            offer(k, RUN)
            step(sample)
    else:
        for k in range(1, n):
            ready.append(messages[k - 1])
            ready.clear()
            step(sample)
    dt = (time.perf_counter() - t0) / (n - 1)
    if src:
        assert vehicle.attitude.gyro_held == 0, vehicle.attitude.gyro_held
    return dt


def in_process(rounds: int, n: int) -> None:
    key = mac.BusKey(os.urandom(16))
    messages = _messages(n, key)
    times = {0: [], 1: []}
    _round(1, messages, key, 200)
    for r in range(rounds):
        for src in ((0, 1) if r % 2 == 0 else (1, 0)):
            times[src].append(_round(src, messages, key, n))
    a, b = (statistics.median(times[s]) * 1e6 for s in (0, 1))
    print(f"1. the answer in this process (median of {rounds} rounds of {n:,} steps): QP_ATT_SRC 0 {a:.2f} us, "
          f"1 {b:.2f} us (offer + filter {b - a:.2f} us); QP_ATT_SRC 1 / 0 = {b / a:.2f}")


def _split(src: int, seconds: float, cpu: int) -> tuple[float, float]:
    port = free_port_pair()
    argv = [sys.executable, "-m", "gcs_tools.launcher", "up", "--lockstep", "--duration", f"{seconds:g}",
            "--port", str(port), "--vehicle", f"att{port}", "--gcs", f"127.0.0.1:{free_port()}",
            "--api", f"127.0.0.1:{free_port()}", "--no-log", "--cpu", str(cpu),
            "--param", "QP_TUNING=3", "--param", "MPC_Z_P=5", "--param", f"QP_ATT_SRC={src}"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=600,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__)))).stdout
    cpu_us = re.search(r"autopilot CPU ([0-9.]+) us/step", out)
    rate = re.search(r"\[plant\] lockstep[^:]*: \d+ steps .* ([0-9]+) steps/s", out)
    held = re.search(r"attitude filter: (\d+) steps held", out)
    if not (cpu_us and rate) or (src and not (held and held.group(1) == "0")):
        raise RuntimeError(f"QP_ATT_SRC {src}: the split run did not report\n{out[-3000:]}")
    return float(cpu_us.group(1)), float(rate.group(1))


def split(rounds: int, seconds: float) -> None:
    cpu = sorted(os.sched_getaffinity(0))[-1]
    got = {0: [], 1: []}
    for r in range(rounds):
        for src in ((0, 1) if r % 2 == 0 else (1, 0)):
            got[src].append(_split(src, seconds, cpu))
            print(f"   round {r}, QP_ATT_SRC {src}: autopilot CPU {got[src][-1][0]:.1f} us/step, "
                  f"{got[src][-1][1]:.0f} steps/s", flush=True)
    cpu0, cpu1 = (statistics.median(c for c, _ in got[s]) for s in (0, 1))
    rate0, rate1 = (statistics.median(r for _, r in got[s]) for s in (0, 1))
    print(f"2. split lockstep on the ground (median of {rounds} pairs of {seconds:g} s): autopilot CPU "
          f"{cpu0:.1f} / {cpu1:.1f} us/step, QP_ATT_SRC 1 / 0 = {cpu1 / cpu0:.3f}; steps/s {rate0:.0f} / "
          f"{rate1:.0f}, 1 / 0 = {rate1 / rate0:.3f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--split-rounds", type=int, default=3, help="split pairs (0: none)")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulation time of each split run [s]")
    args = ap.parse_args(argv)
    in_process(args.rounds, args.steps)
    if args.split_rounds:
        split(args.split_rounds, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
