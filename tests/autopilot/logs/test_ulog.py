"""The ULog writer and the vehicle's flight recorder, read back with pyulog (PX4's own reader)."""
import io
import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyulog import ULog

from autopilot import frames
from autopilot.logs.ulog import (
    ARMING_STATE_ARMED,
    ARMING_STATE_DISARMED,
    LOG_INTERVAL_MS,
    NAV_STATE,
    QUADPILOT_LOG_INTERVAL_MS,
    SYNC_MAGIC,
    Field,
    FlightRecorder,
    Topic,
    ULogWriter,
)

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def read(data: bytes) -> ULog:
    return ULog(io.BytesIO(data))


def topic_data(ulog: ULog, name: str) -> dict:
    return ulog.get_dataset(name).data


# -- the format ------------------------------------------------------------------------------
def test_header_flag_bits_and_definitions_read_back():
    f = io.BytesIO()
    w = ULogWriter(f, start_us=123456789)
    w.info("sys_name", "quadpilot")
    w.info("ver_sw", "0123abcd")
    w.info("time_ref_utc", 3600, "int32_t")
    w.info("sim_dt", 0.001, "double")
    w.multi_info("perf_top", ["line one ", "line two"])
    w.parameter("MPC_XY_CRUISE", 5.3)            # float
    w.parameter("MAV_SYS_ID", 7)                 # int32_t
    w.parameter("QP_FLAG", 1.0, "int32_t")
    att = Topic.of("vehicle_attitude", "uint64_t timestamp", "float[4] q")
    i = w.subscribe(att)
    w.write(i, 1000, 1.0, 0.0, 0.0, 0.1)
    w.log(4, "Failsafe: data link lost", 2000)
    w.log("INFO", "Armed", 2500)
    w.parameter("MPC_XY_CRUISE", 3.0, timestamp_us=3000)  # a change in the data section
    w.close()
    data = f.getvalue()
    assert data[:7] == b"ULog\x01\x12\x35" and data[7] == 1
    assert struct.unpack("<Q", data[8:16])[0] == 123456789
    assert struct.unpack("<HB", data[16:19]) == (40, ord("B"))   # flag bits first, 40 bytes
    assert data[19:59] == bytes(40)
    u = read(data)
    assert u.start_timestamp == 123456789 and not u.file_corruption
    assert u.msg_info_dict["sys_name"] == "quadpilot" and u.msg_info_dict["ver_sw"] == "0123abcd"
    assert u.msg_info_dict["time_ref_utc"] == 3600 and u.msg_info_dict["sim_dt"] == 0.001
    assert u.msg_info_multiple_dict["perf_top"] == [["line one ", "line two"]]
    assert u.initial_parameters == {"MPC_XY_CRUISE": float(np.float32(5.3)), "MAV_SYS_ID": 7, "QP_FLAG": 1}
    assert isinstance(u.initial_parameters["MAV_SYS_ID"], int)
    assert [c[1:] for c in u.changed_parameters] == [("MPC_XY_CRUISE", 3.0)]  # 'P' carries no time
    assert [(m.log_level_str(), m.timestamp, m.message) for m in u.logged_messages] == \
        [("WARNING", 2000, "Failsafe: data link lost"), ("INFO", 2500, "Armed")]
    q = topic_data(u, "vehicle_attitude")
    assert q["timestamp"].tolist() == [1000] and q["q[3]"].dtype == np.float32
    assert q["q[3]"][0] == np.float32(0.1) and q["q[0]"][0] == 1.0
    assert data.count(SYNC_MAGIC) >= 1


def test_field_values_to_the_bit_and_both_write_paths_agree():
    topic = Topic.of("mixed", "uint64_t timestamp", "double d", "float f", "int8_t i8", "uint16_t u16",
                     "int32_t i32", "uint64_t u64", "bool b", "double[3] v", "char[5] tag")
    assert topic.format == ("mixed:uint64_t timestamp;double d;float f;int8_t i8;uint16_t u16;int32_t i32;"
                            "uint64_t u64;bool b;double[3] v;char[5] tag;")
    assert topic.dtype.itemsize == 8 + 8 + 4 + 1 + 2 + 4 + 8 + 1 + 24 + 5   # packed, no padding
    rows = [(10, math.pi, 1 / 3, -5, 65535, -(2**31), 2**64 - 1, True, (1e-300, -0.0, 2.5), b"hello"),
            (20, -1e300, 3.4e38, 127, 0, 2**31 - 1, 0, False, (math.inf, 1.0, -1.0), b"ab\x00\x00\x00")]
    f1, f2 = io.BytesIO(), io.BytesIO()
    w1, w2 = ULogWriter(f1, sync=False), ULogWriter(f2, sync=False)
    i1, i2 = w1.subscribe(topic), w2.subscribe(topic)
    for r in rows:
        w1.write(i1, *r[:8], *r[8], r[9])
    w2.write_rows(i2, np.array(rows, dtype=topic.dtype))
    w1.close()
    w2.close()
    assert f1.getvalue() == f2.getvalue()          # the struct path and the numpy path: same bytes
    d = topic_data(read(f1.getvalue()), "mixed")
    assert d["timestamp"].tolist() == [10, 20]
    assert d["d"].dtype == np.float64 and d["d"].tolist() == [math.pi, -1e300]
    assert d["f"].dtype == np.float32 and d["f"].tolist() == [np.float32(1 / 3), np.float32(3.4e38)]
    assert d["i8"].tolist() == [-5, 127] and d["u16"].tolist() == [65535, 0]
    assert d["i32"].tolist() == [-(2**31), 2**31 - 1] and d["u64"].tolist() == [2**64 - 1, 0]
    assert d["b"].tolist() == [1, 0]
    assert d["v[0]"].tolist() == [1e-300, math.inf] and math.copysign(1, d["v[1]"][0]) == -1.0
    assert bytes(d["tag[0]"].astype(np.uint8)) == b"ha"


def test_bad_definitions_are_refused():
    with pytest.raises(ValueError, match="first field must be 'uint64_t timestamp'"):
        Topic.of("t", "double x")
    with pytest.raises(ValueError, match="unknown C type"):
        Field.parse("float64 x")
    w = ULogWriter(io.BytesIO())
    w.subscribe(Topic.of("t", "uint64_t timestamp", "float x"))
    with pytest.raises(RuntimeError, match="definitions section is over"):
        w.info("late", "x")
    with pytest.raises(ValueError, match="int32_t or float"):
        w.parameter("P", 1.0, "double")
    with pytest.raises(ValueError, match="missing fields"):
        w.write_rows(0, {"timestamp": [1]})


def test_flush_policy_bounds_what_is_pending_to_100_ms_of_log_time():
    f = io.BytesIO()
    w = ULogWriter(f, flush_interval_us=100_000)
    i = w.subscribe(Topic.of("t", "uint64_t timestamp", "double x"))
    flushed_at = []
    for k in range(1000):                    # 1 s at 1 kHz
        before = w.bytes_written
        w.write(i, k * 1000, float(k))
        if w.bytes_written != before:
            flushed_at.append(k)
    assert flushed_at == list(range(0, 1000, 100))   # the first row, then every 100 ms of log time
    assert w.pending == 99 * (3 + 2 + 16)              # rows 901..999 wait in memory
    w.close()
    assert w.pending == 0 and len(topic_data(read(f.getvalue()), "t")["x"]) == 1000


def test_a_file_cut_mid_message_reads_up_to_its_last_complete_message():
    f = io.BytesIO()
    w = ULogWriter(f, flush_interval_us=0, sync=False)   # flush after every row
    i = w.subscribe(Topic.of("t", "uint64_t timestamp", "double x", "float[2] y"))
    ends = []
    for k in range(50):
        w.write(i, 1000 * k, k * 0.5, k, -k)
        ends.append(len(f.getvalue()))
    full = f.getvalue()
    for k in (0, 7, 31, 48):
        for extra in (1, 3, 9, 20):           # cut inside the header, the id, the payload
            u = read(full[:ends[k] + extra])
            x = topic_data(u, "t")["x"]
            assert x.tolist() == [0.5 * j for j in range(k + 1)], (k, extra)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip_property(data):
    """Any topic (types, array lengths) and any rows: pyulog reads back the same bits."""
    ctypes = ["int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t",
              "float", "double", "bool"]
    n_fields = data.draw(st.integers(1, 8))
    fields = [Field(f"f{j}", data.draw(st.sampled_from(ctypes)), data.draw(st.integers(1, 4)))
              for j in range(n_fields)]
    topic = Topic("prop_topic", (Field("timestamp", "uint64_t"), *fields))
    n = data.draw(st.integers(1, 30))
    raw = data.draw(st.binary(min_size=n * topic.dtype.itemsize, max_size=n * topic.dtype.itemsize))
    rows = np.frombuffer(raw, dtype=topic.dtype).copy()
    for f in fields:                      # bool is one byte 0/1
        if f.ctype == "bool":
            rows[f.name] = rows[f.name].astype(bool).astype(np.uint8)
    rows["timestamp"] = np.sort(rows["timestamp"] % 2**62)
    buf = io.BytesIO()
    with ULogWriter(buf) as w:
        w.write_rows(w.subscribe(topic), rows)
    d = topic_data(read(buf.getvalue()), "prop_topic")
    assert d["timestamp"].tolist() == rows["timestamp"].tolist()
    for f in fields:
        ours = rows[f.name].reshape(n, -1)
        for c in range(f.count):
            key = f.name if f.count == 1 else f"{f.name}[{c}]"
            theirs = d[key]
            assert theirs.tobytes() == np.ascontiguousarray(ours[:, c]).astype(theirs.dtype).tobytes(), key


# -- the flight recorder -----------------------------------------------------------------------
def _flight(n=350, seed=1):
    """Arrays of a made-up flight: angles and rates varying, so each conversion is exercised."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    state = rng.normal(size=(n, 12))
    state[:, 8] = rng.uniform(-4, 4, size=n)          # psi beyond +-pi: yaw wraps
    sample = np.column_stack([t, state[:, 6:9] + 1e-3, state[:, 0:6] + 1e-2])
    command = rng.normal(size=(n, 4))
    wrench = command + 0.5
    setpoints = rng.normal(size=(n, 9))
    omega = rng.uniform(0, 800, size=(n, 4))
    return t, sample, state, command, wrench, setpoints, omega


def test_flight_recorder_topics_in_px4_frames_and_ours_exact():
    t, sample, state, command, wrench, setpoints, omega = _flight()
    f = io.BytesIO()
    params = [("MPC_XY_CRUISE", 5.0, "REAL32"), ("MAV_SYS_ID", 1, "INT32"), ("QP_ROT_LIM", 1, "INT32")]
    with FlightRecorder(f, params, info={"ver_sw": "abc"}, origin=(47.397742, 8.545594, 488.0),
                        intervals_ms={}, full_precision=True) as rec:   # QP_LOG_FULL 1: all every step
        rec.status(0.0, False, "LOITER")
        rec.land(0.0, True, True, True)
        for k in range(len(t)):
            rec.step(t[k], sample[k], state[k], command[k], wrench[k], setpoints[k], omega[k])
            if k % 10 == 0:
                rec.estimate(t[k], np.arange(9.0) + k)
            if k == 100:
                rec.status(t[k], True, "MISSION")
                rec.status(t[k], True, "MISSION")         # no change: nothing written
                rec.land(t[k], False)
                rec.statustext(t[k], 6, "Takeoff detected")
                rec.fault(t[k], (-6.0, 0.0, -10.0, -13.0), (1.0, 0.5, 1.0, 1.0))
                rec.parameter_changed(t[k], "MPC_XY_CRUISE", 3.5)
    u = read(f.getvalue())
    assert not u.file_corruption
    assert u.msg_info_dict["sys_name"] == "quadpilot" and u.msg_info_dict["ver_sw"] == "abc"
    assert u.initial_parameters == {"MPC_XY_CRUISE": 5.0, "MAV_SYS_ID": 1, "QP_ROT_LIM": 1}
    assert [p[1:] for p in u.changed_parameters] == [("MPC_XY_CRUISE", 3.5)]
    assert [(m.timestamp, m.message) for m in u.logged_messages] == [(100_000, "Takeoff detected")]
    us = np.round(t * 1e6).astype(np.uint64)

    truth = topic_data(u, "quadpilot_truth")
    assert truth["timestamp"].tolist() == us.tolist()
    for j, name in enumerate(("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "phi_dot", "theta_dot",
                              "psi_dot")):
        assert truth[name].tolist() == state[:, j].tolist()                    # double, exact
    wr = topic_data(u, "quadpilot_wrench")
    assert wr["tau_psi"].tolist() == command[:, 3].tolist() and wr["thrust_applied"].tolist() == wrench[:, 0].tolist()
    assert topic_data(u, "quadpilot_reference")["z_d"].tolist() == setpoints[:, 5].tolist()
    assert topic_data(u, "quadpilot_sensor")["vz"].tolist() == sample[:, 9].tolist()
    est = topic_data(u, "quadpilot_fault_estimate")
    assert est["timestamp"].tolist() == us[::10].tolist() and est["d_hat[2]"].tolist() == [8.0 + k for k in
                                                                                             range(0, 350, 10)]
    fault = topic_data(u, "quadpilot_fault")
    assert fault["tau_psi"].tolist() == [-13.0] and fault["motor_efficiency[1]"].tolist() == [0.5]

    # PX4 topics: the scalar conversions of autopilot.frames, rounded to float32.
    pos, gt = topic_data(u, "vehicle_local_position"), topic_data(u, "vehicle_local_position_groundtruth")
    att, att_gt = topic_data(u, "vehicle_attitude"), topic_data(u, "vehicle_attitude_groundtruth")
    rates = topic_data(u, "vehicle_angular_velocity")
    for k in (0, 1, 99, 100, 101, 200, 349):
        s, x = sample[k], state[k]
        assert (pos["x"][k], pos["y"][k], pos["z"][k]) == tuple(np.float32(frames.enu_to_ned(*s[4:7])))
        assert (pos["vx"][k], pos["vy"][k], pos["vz"][k]) == tuple(np.float32(frames.enu_to_ned(*s[7:10])))
        assert (gt["x"][k], gt["y"][k], gt["z"][k]) == tuple(np.float32(frames.enu_to_ned(*x[0:3])))
        assert pos["heading"][k] == np.float32(frames.yaw_ned_from_psi(s[3]))
        q = frames.quaternion_from_euler(*frames.euler_core_to_frd(*s[1:4]))
        np.testing.assert_allclose([att[f"q[{i}]"][k] for i in range(4)], q, rtol=0, atol=1e-7)
        q = frames.quaternion_from_euler(*frames.euler_core_to_frd(*x[6:9]))
        np.testing.assert_allclose([att_gt[f"q[{i}]"][k] for i in range(4)], q, rtol=0, atol=1e-7)
        np.testing.assert_allclose([rates[f"xyz[{i}]"][k] for i in range(3)],
                                   frames.body_rates_frd(*x[6:8], *x[9:12]), rtol=1e-6, atol=1e-6)
    assert pos["ref_lat"][0] == 47.397742 and pos["ref_alt"][0] == np.float32(488.0) and pos["xy_valid"].all()
    out = topic_data(u, "actuator_outputs")
    assert out["noutputs"].tolist() == [4] * 350
    assert out["output[2]"].tolist() == omega[:, 2].astype(np.float32).tolist() and not out["output[7]"].any()
    status = topic_data(u, "vehicle_status")
    assert status["timestamp"].tolist() == [0, 100_000]
    assert status["arming_state"].tolist() == [ARMING_STATE_DISARMED, ARMING_STATE_ARMED]
    assert status["nav_state"].tolist() == [NAV_STATE["LOITER"], NAV_STATE["MISSION"]] == [4, 3]
    land = topic_data(u, "vehicle_land_detected")
    assert land["landed"].tolist() == [1, 0] and land["ground_contact"].tolist() == [1, 0]


def test_flight_recorder_writes_a_block_every_100_ms():
    t, sample, state, command, wrench, setpoints, omega = _flight(n=1000)
    f = io.BytesIO()
    rec = FlightRecorder(f)
    sizes = []
    for k in range(len(t)):
        rec.step(t[k], sample[k], state[k], command[k], wrench[k], setpoints[k])
        sizes.append(len(f.getvalue()))
    grew = [k for k in range(1, len(t)) if sizes[k] != sizes[k - 1]]
    assert grew == list(range(99, 1000, 100))       # 100 rows a block, t = 0.099, 0.199, ...
    d = topic_data(read(f.getvalue()), "quadpilot_truth")
    assert len(d["x"]) == 50 and d["timestamp"][-1] == 980_000           # 50 Hz by default


def test_flight_recorder_px4_topics_at_px4_logger_rates_and_truth_apart():
    """Default: PX4's logger intervals (vehicle_local_position 100 ms, vehicle_attitude 50 ms,
    ...), quadpilot_* at 50 Hz in float32 (the first row of each 20 ms); with truth_in_rows=False
    the ground truth comes from `truth` rows (the split vehicle's sitl/truth) and the state given to step is ignored."""
    t, sample, state, command, wrench, setpoints, omega = _flight(n=1000)
    for apart in (False, True):
        f = io.BytesIO()
        with FlightRecorder(f, truth_in_rows=not apart) as rec:
            for k in range(len(t)):
                rec.step(t[k], sample[k], np.full(12, np.nan) if apart else state[k], command[k], wrench[k],
                         setpoints[k], omega[k])
                if apart and k % 100 == 99:
                    rows = np.column_stack([t[k - 99:k + 1], state[k - 99:k + 1], wrench[k - 99:k + 1],
                                            np.zeros(100)])
                    rec.truth(rows)
        u = read(f.getvalue())
        ms = {name: len(topic_data(u, name)["timestamp"]) for name in LOG_INTERVAL_MS}
        assert ms == {name: 1000 // iv for name, iv in LOG_INTERVAL_MS.items()}
        assert QUADPILOT_LOG_INTERVAL_MS == dict.fromkeys(("quadpilot_truth", "quadpilot_sensor",
                                                           "quadpilot_reference", "quadpilot_wrench"), 20)
        lp = topic_data(u, "vehicle_local_position")
        assert lp["timestamp"].tolist() == list(range(0, 1_000_000, 100_000))
        assert lp["x"].tolist() == np.float32(sample[::100, 5]).tolist()
        truth = topic_data(u, "quadpilot_truth")
        assert truth["timestamp"].tolist() == np.round(t[::20] * 1e6).tolist()
        assert truth["z"].dtype == np.float32 and truth["z"].tolist() == np.float32(state[::20, 2]).tolist()
        gt = topic_data(u, "vehicle_local_position_groundtruth")
        assert gt["z"].tolist() == np.float32(-state[::20, 2]).tolist()
        wr = topic_data(u, "quadpilot_wrench")
        assert wr["thrust"].tolist() == np.float32(command[::20, 0]).tolist()
        assert topic_data(u, "quadpilot_sensor")["vz"].tolist() == np.float32(sample[::20, 9]).tolist()
        assert topic_data(u, "quadpilot_reference")["z_d"].tolist() == np.float32(setpoints[::20, 5]).tolist()


CHILD = textwrap.dedent("""
    import sys, numpy as np
    from autopilot.logs.ulog import FlightRecorder
    f = open(sys.argv[1], "wb")
    rec = FlightRecorder(f, [("MAV_SYS_ID", 1, "INT32")])
    z = np.zeros(12); s = np.zeros(10); c = np.zeros(4); sp = np.zeros(9)
    k = 0
    while True:
        t = k * 1e-3
        z[0] = k
        rec.step(t, s, z, c, c, sp)
        if k % 20 == 0:
            print(k, flush=True)
        k += 1
""")


def test_sigkill_loses_less_than_100_ms_of_flight(tmp_path):
    path = tmp_path / "killed.ulg"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        last = 0
        while last < 3000:                                   # 3 s of simulated flight stepped
            assert time.monotonic() < deadline and proc.poll() is None
            last = int(proc.stdout.readline() or -1)
        os.kill(proc.pid, signal.SIGKILL)
        for line in proc.stdout:                              # what it printed before it died
            last = int(line)
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    d = topic_data(ULog(str(path)), "quadpilot_truth")
    n = 20 * len(d["x"])                                      # 50 Hz: every 20th step
    assert d["x"].tolist() == list(range(0, n, 20))           # every row there and intact
    assert last - 100 < n <= last + 100, (n, last)            # at most 100 steps (100 ms) lost
