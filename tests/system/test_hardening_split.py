"""Issue 13 against real processes: `sitl up` in real time, a vehicle hovering at 10 m, and an
attacker: a third Zenoh session publishing forged messages on the bus (break 1), a MAVLink
flood of PARAM_REQUEST_LIST datagrams (break 2), the plant SIGKILLed (break 3).

Each test measures the altitude the GCS sees during the attack and reads the processes'
reports; nothing is mocked.
"""
from __future__ import annotations

import math
import os
import re
import signal
import socket
import sys
import time

import numpy as np
import pytest
from sitl_process import GroundStation, M, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from quadwire import mac, transport, wire
from quadwire.transport import free_port_pair
from quadwire.wire import Source, State

PY = sys.executable
HOME_ALT = 488.0
HOVER = 10.0


def sitl_up_realtime(gcs_port: int, api_port: int, port: int, *extra):
    return [PY, "-m", "gcs_tools.launcher", "up", "--realtime", "--controller", "ekf-lqr", "--port", str(port),
            "--vehicle", f"v{port}", "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}", *extra]


def hover(gcs: GroundStation, alt: float = HOVER, timeout: float = 60.0) -> float:
    """Arm, take off to `alt`, wait until settled within 0.2 m for 2 s; returns the altitude."""
    gcs.connect()
    gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 30)
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT + alt)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    t0 = time.monotonic()
    end = t0 + timeout
    settled_since = None
    while time.monotonic() < end:
        m = gcs.recv("LOCAL_POSITION_NED", timeout=5)
        if abs(-m.z - alt) < 0.2 and abs(m.vz) < 0.2:
            settled_since = settled_since or time.monotonic()
            if time.monotonic() - settled_since > 2.0:
                print(f"hover: settled at {-m.z:.3f} m (vz {m.vz:.3f} m/s) {settled_since - t0:.1f} s after the "
                      f"take-off command, held 2 s")
                return -m.z
        else:
            settled_since = None
    raise AssertionError(f"did not settle at {alt} m")


@pytest.mark.parametrize("tuning", [1, 3])
def test_a_split_vehicle_loads_no_compiled_kernel_in_its_first_flight(spawn, tuning):
    """What stalled the real-time hovers above ("did not settle at 10.0 m"): the split autopilot's
    first logged boundary after arming loaded from numba's cache the flight log's kernels for the
    plant's truth rows, which `quadwire.wire.decode_truth` gives read-only, a type of their own to
    numba (the warm-up twin had logged writable rows): `ulog._on_grid`, `_fill_position`,
    `_fill_attitude`, `_fill_rates`, `_fill_matrix`, 15-35 ms each (measured at load 4: 0.14 s in
    the arming's boundaries; 3.7 s where they were not cached yet, compiled), past the plant's hold
    time (0.1 s): the thrust cut, "Failsafe: sensor data lost, landing", and the vehicle landed
    where it stood (since the warm-up's take-off with writable truth rows, b4c0a13).
    The first SERVO_OUTPUT_RAW in the air loaded `mixing.rotor_speeds` for a plain array the same way.
    TUNING_3 loaded two more: the EKF's Euler angles for its tilt gap to the attitude filter
    (`Navigation.tell_tilt`, once the EKF is initialised: never in the twin) and its predictor
    inner loop's kernel (`FlightController.step` runs it only in the air; now at the build).
    In lockstep (5x) nothing stalls, so the loads are counted: numba's cache log of the
    autopilot (NUMBA_DEBUG_CACHE) after the warm-up, over an arming, a take-off to 10 m, 5 s of hover
    and a LAND,
    with TUNING_1 and TUNING_3 (`gcs_tools.fault_delay`)."""
    from gcs_tools.fault_delay import TUNING_1, TUNING_3
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    params = [a for p, v in (TUNING_3 if tuning == 3 else TUNING_1).items() for a in ("--param", f"{p}={v:g}")]
    argv = [a for a in sitl_up_realtime(gcs_port, api_port, port) if a != "--realtime"] + ["--speed", "5", *params]
    up = spawn(argv, dict(os.environ, NUMBA_DEBUG_CACHE="1"))
    try:
        gcs.connect()
        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 30)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT + HOVER)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        m = gcs.recv("LOCAL_POSITION_NED", lambda m: -m.z > HOVER - 0.2, 60)
        gcs.recv("LOCAL_POSITION_NED", lambda n: n.time_boot_ms > m.time_boot_ms + 5000, 30)  # the hover, 5 s
        gcs.recv("SERVO_OUTPUT_RAW", timeout=5)
        assert gcs.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result \
            == M.MAV_RESULT_ACCEPTED
        gcs.recv("LOCAL_POSITION_NED", lambda m: -m.z < 3.0, 30)
    finally:
        gcs.close()
    lines = [line for _, line in up.lines if line.startswith("[autopilot] ")]
    ready = next(i for i, line in enumerate(lines) if line.startswith("[autopilot] plant world:"))
    warm = [line for line in lines[:ready] if "[cache] data loaded" in line]
    in_flight = [re.sub(r".*\[cache\] (.*) (?:from|to) '.*/(.*)'", r"\1 \2", line) for line in lines[ready:]
                 if "[cache]" in line]
    print(f"split first flight: {len(warm)} kernels loaded before READY, {len(in_flight)} cache lines after")
    assert len(warm) > 10  # numba's cache log is on (the warm-up loads the flight's kernels)
    assert in_flight == [], in_flight


def altitudes_during(gcs: GroundStation, seconds: float, action=None) -> list[float]:
    """Altitudes [m] from LOCAL_POSITION_NED for `seconds`, running `action()` first (in this thread)."""
    if action is not None:
        action()
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = gcs.recv("LOCAL_POSITION_NED", timeout=5)
        out.append(-m.z)
    return out


class Attacker:
    """A third Zenoh session on the vehicle's bus (it connects to both processes, as any local
    process can): it learns the run id and the step from the samples, then publishes forgeries,
    signed with `key` if it has one (an insider: the checks beneath the tag), else unsigned."""

    def __init__(self, port: int, vehicle: str, key: mac.BusKey | None = None):
        self.keys = wire.Keys(vehicle)
        self.key = key or mac.BusKey(None)
        self.session = transport.open_session(transport.make_config(transport.observer_endpoints(port)))
        self.run = 0
        self.k = 0
        self.fc_status: list[wire.Status] = []
        self._subs = [self.session.declare_subscriber(self.keys.sample, self._on_sample),
                      self.session.declare_subscriber(self.keys.fc_status, self._on_fc_status)]
        self.pubs = {name: self.session.declare_publisher(getattr(self.keys, name))
                     for name in ("sample", "command", "fault", "plant_status")}

    def _on_sample(self, s):
        b = s.payload.to_bytes()
        if len(b) == wire.SAMPLE_SIZE:
            self.run, self.k = wire.HEADER_RUN_K.unpack_from(b, wire.OFF_RUN)

    def _on_fc_status(self, s):
        try:
            self.fc_status.append(wire.decode_status(s.payload.to_bytes()))
        except wire.WireError:
            pass

    def wait_run(self, timeout: float = 10.0) -> None:
        end = time.monotonic() + timeout
        while not self.run and time.monotonic() < end:
            time.sleep(0.01)
        assert self.run, "the attacker heard no sample"

    def put(self, name: str, payload: bytes, times: int = 1) -> None:
        payload = self.key.sign(payload)
        for _ in range(times):
            self.pubs[name].put(payload)

    def close(self):
        self.session.close()


def _nan_sample(run, k):
    v = np.zeros(wire.N_SENSOR)
    v[3] = math.nan  # the position x
    return wire.encode_sample(run, k, v)


# slow: a real-time 10 m hover on 2 cores. The session-7 start-up stall is fixed (the controller built at
# the handshake, a warm-up twin before READY) and it passes on a quiet machine (session 8 clean clone:
# XPASS); on a loaded one the 1 kHz loop falls behind (25-50 ms wall boundaries for 1-3 ms CPU). The same
# attacks in lockstep stay in the default suite (test_hardening_bus_*); bench/fuzz.py runs them in real time.
# Session 20: since the warm-up (b4c0a13) they failed on an idle host too, the first logged boundary loading
# kernels in flight (test_a_split_vehicle_loads_no_compiled_kernel_in_its_first_flight); after that fix, at
# load 2-7 they settle 8.8-9.7 s after the take-off command (TUNING_1 9.2-9.7 s, TUNING_3 8.8-8.9 s). An
# autopilot more than 32 steps behind its plant fused no SENSORS (the EKF froze 0.9-3.9 s, the vehicle climbed
# away or flipped: fixed, vehicle_shell.SENSORS_CAPACITY). Session 21: a real-time autopilot behind its plant
# answers the newest signed sample (it had answered a backlog of up to 127 in order, beyond the delay margin).
# Session 22: at load 5 and more the two processes are starved of CPU (80 % of the wall time on the run queue at
# load 9): the plant runs at most --max-lag (3 ms) ahead of the newest command, its clock stretched, and the
# attitude filter predicts through the steps an answer skipped; these tests then passed at load 8-13.
@pytest.mark.slow
def test_broken_messages_of_a_key_holder_are_refused_during_a_hover(spawn):
    """A third session that has the run key (a broken insider: its messages pass the tag
    check): NaN samples, a sample and a zero-thrust command for step 2^62, a NaN command,
    faults (NaN, efficiencies out of [0, 1]), and plant DONE / STOPPED / ERROR statuses: each
    refused by the checks beneath the tag (reported once per kind), the hover kept within
    0.5 m, both processes running, the autopilot's answers advancing."""
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up_realtime(gcs_port, api_port, port))
    attacker = Attacker(port, f"v{port}", up.bus_key())
    try:
        alt0 = hover(gcs)
        attacker.wait_run()
        run = attacker.run

        def attack():
            for _ in range(50):
                k = attacker.k
                attacker.put("sample", _nan_sample(run, k + 1))
                attacker.put("sample", _nan_sample(run, k + 2))
                attacker.put("sample", wire.encode_sample(run, 2**62, np.zeros(wire.N_SENSOR)))
                attacker.put("command", wire.encode_command(run, 2**62, np.zeros(wire.N_COMMAND)))
                attacker.put("command", wire.encode_command(run, k + 5, np.zeros(wire.N_COMMAND)))
                attacker.put("command", wire.encode_command(run, k, np.array([math.nan, 0, 0, 0])))
                attacker.put("fault", wire.encode_fault(wire.FaultCommand(immediate=True, d_thrust=math.nan), run))
                attacker.put("fault", wire.encode_fault(wire.FaultCommand(immediate=True,
                                                                          efficiency=(2, 2, -1, 1)), run))
                time.sleep(0.01)
            # Messages on a key they do not belong to: a WAKE(PEER_LOST) on the sample key (would
            # make the autopilot believe its plant died), a SAMPLE on the plant's status key.
            attacker.put("sample", wire.encode_wake(wire.WAKE_PEER_LOST), times=5)
            attacker.put("command", wire.encode_wake(wire.WAKE_PEER_LOST), times=5)
            attacker.put("plant_status", wire.encode_sample(run, attacker.k + 1, np.zeros(wire.N_SENSOR)), times=5)
            for state in (State.DONE, State.STOPPED, State.ERROR):
                attacker.put("plant_status", wire.encode_status(wire.Status(
                    Source.PLANT, state, run, attacker.k, attacker.k * 1e-3, text="forged")), times=3)
                time.sleep(0.3)

        alts = altitudes_during(gcs, 4.0, attack)
        assert max(abs(a - alt0) for a in alts) < 0.5, (min(alts), max(alts))
        # Everything refused and reported once per kind, by the process that received it.
        keys = wire.Keys(f"v{port}")
        up.wait_line(rf"\[autopilot\] dropped a bad message on {keys.sample} \(invalid: SAMPLE", 5)
        up.wait_line(rf"\[autopilot\] dropped a bad message on {keys.sample} \(future: SAMPLE of step {2**62}", 5)
        up.wait_line(rf"\[plant\] dropped a bad message on {keys.command} \(future: COMMAND for step {2**62}", 5)
        up.wait_line(rf"\[plant\] dropped a bad message on {keys.command} \(invalid: COMMAND", 5)
        up.wait_line(rf"\[plant\] dropped a bad message on {keys.fault} \(content: FAULT with an additive", 5)
        up.wait_line(r"\[autopilot\] ignored a plant DONE status \('forged'\): samples keep coming", 5)
        up.wait_line(rf"\[autopilot\] dropped a bad message on {keys.sample} \(type: WAKE published on", 5)
        up.wait_line(rf"\[plant\] dropped a bad message on {keys.command} \(type: WAKE published on", 5)
        assert "plant lost" not in up.output
        assert up.output.count(f"dropped a bad message on {keys.sample} (invalid") == 1  # once per kind
        assert "thrust cut" not in up.output and "[plant] fault:" not in up.output  # no forged fault acted
        assert "FAILSAFE" not in up.output
        # Still flying, still answering, still heartbeating ACTIVE.
        hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 5)
        assert hb.system_status == M.MAV_STATE_ACTIVE and gcs.armed(hb)
        assert up.proc.poll() is None
        a1 = gcs.recv("LOCAL_POSITION_NED", timeout=5)
        assert abs(-a1.z - alt0) < 0.5
    finally:
        attacker.close()
        gcs.close()


def _flood(port: int, n: int, rate_hz: float | None = None) -> float:
    """n PARAM_REQUEST_LIST datagrams to the vehicle's UDP port; returns datagrams/s achieved."""
    from pymavlink.dialects.v20 import common as mavlink2
    mav = mavlink2.MAVLink(None, 255, 190)
    datagram = mavlink2.MAVLink_param_request_list_message(1, 1).pack(mav)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    for i in range(n):
        s.sendto(datagram, ("127.0.0.1", port))
    dt = time.monotonic() - t0
    s.close()
    return n / dt if dt > 0 else math.inf


# slow: a real-time 10 m hover on 2 cores. The session-7 start-up stall is fixed (the controller built at
# the handshake, a warm-up twin before READY) and it passes on a quiet machine (session 8 clean clone:
# XPASS); on a loaded one the 1 kHz loop falls behind (25-50 ms wall boundaries for 1-3 ms CPU). The same
# attacks in lockstep stay in the default suite (test_hardening_bus_*); bench/fuzz.py runs them in real time.
@pytest.mark.slow
@pytest.mark.parametrize("n", [500, 5000])
def test_param_request_list_flood_during_a_hover_keeps_altitude_then_plant_kill_reaches_the_gcs(spawn, n):
    """The break-2 flood (500 and 5,000 PARAM_REQUEST_LIST datagrams at once) during a 10 m hover
    in real time: no thrust cut, altitude within 0.5 m, and the lists still streamed (every
    index once per stream). Then the plant is SIGKILLed: the GCS gets a STATUSTEXT and EMERGENCY
    heartbeats for a while (break 3), then the autopilot exits 3."""
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up_realtime(gcs_port, api_port, port))
    try:
        alt0 = hover(gcs)
        vehicle_port = sorted(gcs.conn.clients)[0][1]  # where the vehicle's GCS link sends from
        rate = _flood(vehicle_port, n)
        values, count = [], 0
        t_end = time.monotonic() + 5.0
        alts = []
        while time.monotonic() < t_end:
            m = gcs.recv(["LOCAL_POSITION_NED", "PARAM_VALUE"], timeout=5)
            if m.get_type() == "PARAM_VALUE":
                values.append(m.param_index)
                count = m.param_count
            else:
                alts.append(-m.z)
        err = max(abs(a - alt0) for a in alts)
        print(f"flood of {n} PARAM_REQUEST_LIST at {rate:.0f}/s: altitude error {err:.3f} m, "
              f"{len(values)} PARAM_VALUE in 5 s")
        assert err < 0.5, (min(alts), max(alts))
        assert "thrust cut" not in up.output
        assert values and values[:3] == [0, 1, 2]  # streamed, in order
        assert set(values) == set(range(count))

        pids = up.child_pids()
        os.kill(pids["plant"], signal.SIGKILL)
        t_kill = time.monotonic()
        text = gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Plant lost"), 5)
        assert text.severity == M.MAV_SEVERITY_EMERGENCY
        beats = []
        while True:
            try:
                hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 3)
            except TimeoutError:
                break
            beats.append((time.monotonic() - t_kill, hb.system_status))
        assert len(beats) >= 2 and all(s == M.MAV_STATE_EMERGENCY for _, s in beats), beats
        assert up.wait(20) == 1
        assert "[autopilot] FAILSAFE: plant lost" in up.output
        assert "[sitl] FAILED: plant was killed by SIGKILL" in up.output
        assert "autopilot then exited with status 3" in up.output, up.output[-2000:]
    finally:
        gcs.close()


@pytest.mark.parametrize("clock", [pytest.param("realtime", marks=pytest.mark.slow), "lockstep"])
def test_a_killed_autopilot_is_reported_to_the_gcs_the_launcher_and_the_plant_within_1_s(spawn, clock):
    """Issue 24, the kill matrix's autopilot:KILL cell: a GCS saw heartbeat silence only. Now,
    within 1 s of a SIGKILL: the GCS gets "Autopilot lost: was killed by SIGKILL" (EMERGENCY,
    sent by the launcher in the vehicle's name), the launcher says "autopilot lost", and the
    plant says so with its rule (real time: hold, then cut; lockstep: the simulation holds)."""
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    argv = sitl_up_realtime(gcs_port, api_port, port)
    if clock == "lockstep":
        argv = [a for a in argv if a != "--realtime"] + ["--speed", "1"]
    up = spawn(argv)
    try:
        gcs.connect()
        up.wait_line(r"\[plant\] autopilot ready after", 30)
        gcs.recv("HEARTBEAT", timeout=10)
        os.kill(up.child_pids()["autopilot"], signal.SIGKILL)
        t_kill = time.monotonic()
        text = gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Autopilot lost"), 5)
        t_gcs = time.monotonic() - t_kill
        t_up, _ = up.wait_line(r"\[sitl\] autopilot lost: it was killed by SIGKILL", 5)
        rule = "then the thrust cut" if clock == "realtime" else "the simulation holds at this step"
        t_plant, m = up.wait_line(r"\[plant\] (autopilot lost \(its liveliness token vanished\).*)", 5)
        assert up.wait(20) == 1
    finally:
        gcs.close()
    print(f"autopilot SIGKILL ({clock}): GCS told after {t_gcs:.3f} s, launcher {t_up - t_kill:.3f} s, "
          f"plant {t_plant - t_kill:.3f} s: {m.group(1)!r}")
    assert text.severity == M.MAV_SEVERITY_EMERGENCY and text.text == "Autopilot lost: was killed by SIGKILL (signal 9)"
    assert rule in m.group(1)
    assert max(t_gcs, t_up - t_kill, t_plant - t_kill) < 1.0
    assert "[sitl] FAILED: autopilot was killed by SIGKILL" in up.output


@pytest.mark.slow
def test_an_autopilot_stall_in_real_time_reaches_the_gcs(spawn):
    """Break 3: the autopilot stalled (SIGSTOP) 0.3 s during a 10 m hover in real time: the
    plant cuts the thrust after its hold time, and when the autopilot runs again the GCS gets a
    CRITICAL STATUSTEXT and CRITICAL heartbeats for a while, and the vehicle lands (the
    failsafe action: a controller that stalled is not trusted to hold position)."""
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up_realtime(gcs_port, api_port, port))
    try:
        alt0 = hover(gcs)
        pids = up.child_pids()
        os.kill(pids["autopilot"], signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(pids["autopilot"], signal.SIGCONT)
        try:
            text = gcs.recv("STATUSTEXT", lambda m: m.text == "Autopilot stalled: plant cut thrust", 5)
            t_text = time.monotonic()
        except TimeoutError:
            raise AssertionError(up.output[-3000:]) from None
        assert text.severity == M.MAV_SEVERITY_CRITICAL
        hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.system_status == M.MAV_STATE_CRITICAL, 3)
        assert hb.system_status == M.MAV_STATE_CRITICAL  # for a while after the stall
        control = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        sys_status = gcs.recv("SYS_STATUS", lambda m: m.get_srcComponent() == 1, 3)
        assert sys_status.onboard_control_sensors_health & control == 0  # the control loop failed
        assert sys_status.onboard_control_sensors_present & control == control
        up.wait_line(r"\[plant\] autopilot silent for 0\.1\d+ s \(> hold time 0\.1 s\): thrust cut", 5)
        up.wait_line(r"\[autopilot\] FAILSAFE: the plant cut the thrust \(autopilot silent for", 5)
        hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 5)
        assert (hb.custom_mode >> 16) & 0xFF == 4 and (hb.custom_mode >> 24) & 0xFF == 6  # AUTO.LAND
        # What the flight does after the stall is the controller's. Before its estimator predicted
        # through the missed samples (`autopilot.control.inner_loop.missed_steps`) and with the torques
        # the rotors realise, the EKF-LQR loop climbed away in LAND (10.1 m -> 15 m, then down to
        # the ground within 6 s); now it descends from about where it was. Since #26 the LAND leg
        # flies at the descent speed MPC_Z_V_AUTO_DN (1 m/s) instead of the paper's one slow 5/5
        # segment (10.1 m -> 8.9-10.3 m in 6 s then): an ordinary LAND from a 10 m EKF-LQR hover
        # is at 4.7 m after 6 s and 3.7 m after 7 s in lockstep (9.5 m after 6 s with QP_TUNING 0);
        # after this stall, real time: 9.8 m at 1.3 s, then 1.02-1.07 m/s down (3.65-4.15 m at the
        # end of the 6 s window, which opens 0.5-3 s after the stall; up to 1.5 m/s in the first
        # second as it catches the leg after the thrust cut's dip). So the floor is that leg's: over
        # the window's own vehicle time (time_boot_ms) no more than 1.1 m/s (1 m/s tracked within
        # 10 %) plus 1 m (the catch-up), and off the ground (a fall reaches it in 1.4 s).
        window = []
        end = time.monotonic() + 6.0
        while time.monotonic() < end:
            m = gcs.recv("LOCAL_POSITION_NED", timeout=5)
            window.append((m.time_boot_ms * 1e-3, -m.z))
        alts = [a for _t, a in window]
        span = window[-1][0] - window[0][0]
        print(f"stall: altitude {alt0:.2f} m -> {min(alts):.2f} .. {max(alts):.2f} m, last {alts[-1]:.2f} m "
              f"in {span:.2f} s")
        assert max(alts) < alt0 + 1.0 and min(alts) > min(alt0, alts[0]) - 1.1 * span - 1.0, alts
        assert min(alts) > 1.0, alts
        hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 5)
        assert hb.system_status != M.MAV_STATE_CRITICAL or time.monotonic() - t_text < 5.5  # the alert ends
    finally:
        gcs.close()


@pytest.mark.slow
def test_commands_are_refused_while_the_plant_is_paused(spawn):
    """Break 6: arming while the plant is paused (lockstep, the plant SIGSTOPped) was taken in
    when the plant resumed. Now the vehicle stays visible (heartbeats on the wall clock) and
    refuses commands with TEMPORARILY_REJECTED and a STATUSTEXT saying why, and arms once the
    plant runs again."""
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--controller", "ekf-lqr", "--port", str(port),
                "--vehicle", f"v{port}", "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}"])
    try:
        gcs.connect()
        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 30)
        plant = up.child_pids()["plant"]
        os.kill(plant, signal.SIGSTOP)
        try:
            time.sleep(1.0)
            gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 3)  # still there while paused
            t0 = time.monotonic()
            ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=3)
            assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED and time.monotonic() - t0 < 1.0
            text = gcs.recv("STATUSTEXT", lambda m: "paused" in m.text, 3)
            assert text.text.startswith("Arming denied") or "refused" in text.text
            hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 3)
            assert not gcs.armed(hb)
        finally:
            os.kill(plant, signal.SIGCONT)
        time.sleep(0.5)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        up.wait_line(r"\[autopilot\] .*paused", 5)
    finally:
        gcs.close()
