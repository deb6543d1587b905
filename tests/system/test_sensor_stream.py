"""The same raw-sensor stream in every host: the split plant (`sitl up`, lockstep) publishes on
`sitl/sensors` exactly what `sitl.sensors.SensorModel` computes from its ground truth, and the
one-process SITL (`gcs_tools.standalone.make_simulation`, the embedded scenario backend's)
measures the same bits for the same seed."""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest
from sitl_process import MavlinkReceiver, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from gcs_tools.standalone import make_simulation
from quadwire import transport, wire
from sitl.plant import vehicle_plant
from sitl.sensors import vehicle_sensors

SEED, DURATION = 5, 2.0


@pytest.mark.slow
def test_split_and_one_process_publish_the_same_sensor_stream(spawn):
    port = transport.free_port_pair()
    vehicle = f"s{port}"
    keys = wire.Keys(vehicle)
    got: dict[int, bytes] = {}
    truth: dict[int, np.ndarray] = {}

    def on_sensors(sample):
        _run, k, raw = wire.decode_sensors(sample.payload.to_bytes())
        got[k] = raw.tobytes()

    def on_truth(sample):
        _run, k0, rows = wire.decode_truth(sample.payload.to_bytes())
        for i, row in enumerate(rows):
            truth[k0 + i] = row[wire.TRUTH_STATE:wire.TRUTH_STATE + 12].copy()

    with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as session:
        subs = [session.declare_subscriber(keys.sensors, on_sensors), session.declare_subscriber(keys.truth, on_truth)]
        up = spawn([sys.executable, "-m", "gcs_tools.launcher", "up", "--lockstep", "--port", str(port),
                    "--vehicle", vehicle, "--seed", str(SEED), "--duration", str(DURATION), "--await-truth",
                    "--gcs", f"127.0.0.1:{free_port()}", "--api", f"127.0.0.1:{free_port()}", "--no-log"])
        assert up.wait(90) == 0, up.output
        time.sleep(0.3)
        del subs
    n = int(round(DURATION / 1e-3))
    # Published with drop congestion control (an outsider may read it, issue 24): an observer on
    # a loaded machine misses some (1,799 of 2,000 seen once); what arrives must be exact.
    assert len(got) > 0.5 * n, f"{len(got)} of {n} SENSORS messages"
    # The split plant's messages are SensorModel.update of its ground truth, step by step.
    model = vehicle_sensors(vehicle_plant(SEED), SEED)
    same = 0
    for k in range(n):
        raw = model.update(truth[k], k)
        if k in got:
            assert got[k] == raw.tobytes(), f"step {k}"
            same += 1
    # The one-process SITL (the vehicle at rest on the ground, as the split one here) measures the same.
    last = max(got)
    sim = make_simulation(seed=SEED)
    sim.run_steps(last + 1)
    assert sim.sensors.raw.tobytes() == got[last]
    print(f"{same} SENSORS messages of {n} steps checked to the bit")


def local_positions(msgs) -> dict[int, tuple]:
    """time_boot_ms -> the float32 fields (as on the wire) of each LOCAL_POSITION_NED."""
    return {m.time_boot_ms: tuple(np.float32(v) for v in (m.x, m.y, m.z, m.vx, m.vy, m.vz))
            for m in msgs if m.get_type() == "LOCAL_POSITION_NED"}


def one_process_positions(params: dict, seed: int, duration: float) -> dict[int, tuple]:
    """`local_positions` of the one-process vehicle (`make_simulation`) at rest for `duration` s."""
    from autopilot.parameters import ParameterRegistry
    sim = make_simulation(ParameterRegistry(overrides=params), seed=seed)
    local = []
    while sim.t < duration - 1e-9:
        sim.run_steps(10)
        local.extend(m for _link, m in sim.poll(sim.t))
    return local_positions(local)


def test_split_and_one_process_vehicles_estimate_the_same_to_the_bit(spawn):
    """With QP_NAV_SRC 1 the navigation EKF runs at the same place in both hosts (the boundary before step k
    takes the sensors of step k - 1): the split vehicle's LOCAL_POSITION_NED (its estimate,
    at rest on the ground, noisy sensors) equals the one-process vehicle's at every time."""
    port, gcs = transport.free_port_pair(), free_port()
    rx = MavlinkReceiver(gcs, 0.2)
    up = spawn([sys.executable, "-m", "gcs_tools.launcher", "up", "--lockstep", "--port", str(port),
                "--vehicle", f"e{port}", "--seed", str(SEED), "--duration", "3", "--gcs", f"127.0.0.1:{gcs}",
                "--api", f"127.0.0.1:{free_port()}", "--no-log", "--param", "QP_NAV_SRC=1"])
    end = time.monotonic() + 120
    while up.proc.poll() is None and time.monotonic() < end:
        rx.poll()
    rx.close()
    assert up.wait(30) == 0, up.output
    split = local_positions(rx.got)
    one = one_process_positions({"QP_NAV_SRC": 1}, SEED, 3.0)
    common = sorted(set(split) & set(one))
    assert len(common) > 20, (len(split), len(one))
    assert all(split[t] == one[t] for t in common), [(t, split[t], one[t]) for t in common if split[t] != one[t]][:3]
    assert len({one[t] for t in common}) > 10  # the estimate moves (noise): equal values are not a constant
