"""QP_ATT_SRC 1 on the split SITL (`sitl up`: plant and autopilot over real Zenoh, a pymavlink
ground station on real UDP): the vehicle arms on the complementary attitude filter (the shell
hands it the gyro of SENSORS(k - 1) before answering SAMPLE(k)) and, in lockstep, flies
QP_TUNING 3's take-off the one-process SITL (`gcs_tools.standalone.make_simulation`) flies, to
the bit: every step's state, command and acting wrench."""
from __future__ import annotations

import re
import sys

import numpy as np
from sitl_process import GroundStation, M, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from autopilot.parameters import ParameterRegistry
from gcs_tools.fault_delay import TUNING_3
from gcs_tools.standalone import make_simulation
from quadwire.transport import free_port_pair
from sitl.plant_process import read_log

PY = sys.executable
SEED, DURATION, MODE_K = 0, 8.0, 100
START_TIMEOUT = 120.0


def _params() -> list[str]:
    out = []
    for name, value in TUNING_3.items():
        out += ["--param", f"{name}={value:g}"]
    return out


def one_process(k_arm: int, n_steps: int) -> dict:
    """The same flight in one process: AUTO.TAKEOFF set at the boundary before step MODE_K
    (when, on the ground, changes nothing), armed at the one before `k_arm`; each step's state
    (before its command acts), command and wrench."""
    sim = make_simulation(ParameterRegistry(overrides=dict(TUNING_3)), seed=SEED)
    assert sim.vehicle.attitude.active
    out = {name: np.empty((n_steps, n)) for name, n in (("state", 12), ("command", 4), ("wrench", 4))}
    plant = sim.plant

    def record(_k, command):
        out["state"][plant.k] = plant.state
        out["command"][plant.k] = command
        return 0

    def after(_k, _command):
        out["wrench"][plant.k - 1] = plant.wrench

    def command(cmd, *p):
        msg = M.MAVLink_command_long_message(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
        (ack,) = sim.handle(msg, 0.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED, (cmd, ack)

    while plant.k < n_steps:   # boundaries as the split shell makes them: MAVLink in, then poll
        sim.runner.run_steps(min(10, n_steps - plant.k), record, after)
        if plant.k == MODE_K:
            command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 2)
        if plant.k == k_arm:
            command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        sim.poll(0.0)
    return out


def test_the_filter_flies_split_and_its_take_off_is_the_one_process_one_to_the_bit(spawn, tmp_path):
    gcs_port = free_port()
    port = free_port_pair()
    log = str(tmp_path / "flight.npz")
    gcs = GroundStation(gcs_port)
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--speed", "2", "--duration", f"{DURATION:g}",
                "--seed", str(SEED), "--port", str(port), "--vehicle", f"a{port}", "--gcs", f"127.0.0.1:{gcs_port}",
                "--api", f"127.0.0.1:{free_port()}", "--no-log", "--log", log, *_params()])
    try:
        gcs.connect(START_TIMEOUT)
        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 20)
        assert gcs.set_mode(4, 2).result == M.MAV_RESULT_ACCEPTED   # AUTO.TAKEOFF, then arm: one command acts
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        texts = [m.text for m in gcs.log if m.get_type() == "STATUSTEXT"]
        assert ack.result == M.MAV_RESULT_ACCEPTED, texts      # before: "Preflight Fail: QP_ATT_SRC 1: no 1 kHz gyro"
        gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and gcs.armed(m))
        assert up.wait(START_TIMEOUT) == 0, up.output[-3000:]
    finally:
        gcs.close()
    flight = read_log(log)
    n = int(round(DURATION / 1e-3))
    assert len(flight["state"]) == n
    flown = np.flatnonzero(np.abs(flight["command"]).sum(axis=1))
    k_arm = int(flown[0])            # the vehicle answers with the idle command until it is armed
    assert k_arm % 10 == 0 and k_arm < n - 4000, k_arm
    ref = one_process(k_arm, n)
    for name in ("state", "command", "wrench"):
        a, b = np.asarray(flight[name]), ref[name]
        assert a.shape == b.shape, name
        same = np.all(a.view(np.uint64) == b.view(np.uint64), axis=1)
        assert same.all(), f"{name}: first step that differs {int(np.flatnonzero(~same)[0])} (armed at {k_arm})"
    assert ref["state"][-1, 2] > 1.0                            # it took off: the filter flew the cascade
    # Lockstep: SENSORS(k - 1) came before SAMPLE(k) at every step (the plant publishes it first).
    assert re.search(r"attitude filter: 0 steps held without SENSORS\(k - 1\), 0 restarts", up.output), \
        up.output[-3000:]
    print(f"split QP_ATT_SRC 1 + QP_TUNING 3: armed at step {k_arm}, {n} steps equal to the bit; "
          f"z {ref['state'][-1, 2]:.2f} m at the end")
