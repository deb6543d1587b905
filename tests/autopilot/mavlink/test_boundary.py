"""The cheap 10 ms boundary (issue 23 item 2) sends the bytes the plain implementations sent.

* The telemetry scheduler's plan and heap: the same streams, links, order and phases as the
  plain pass at every boundary (the oracle below, the pass before the gate and the heap).
* An embedded mission flown with the gated scheduler and the closed-form geodetic conversions,
  and again with the plain pass and pymap3d, gives the same MAVLink log (both directions, every
  frame, its simulation time) to the byte.
* The embedded backend's frames (`_unsigned_v2_pack`) are pymavlink's, and so are the
  message's payload, CRC, buffer and header after packing.
* The scenario ground station's record (what the checks read) is the same whether it decodes
  every frame (the plain `receive_frames`) or only those it reads, the 50 Hz rows from their bytes.
"""
import math

import numpy as np
import pymap3d
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot import frames
from autopilot.mavlink import telemetry
from autopilot.mavlink.dialect import MAVLink_protocol_version_message, statustext
from autopilot.mavlink.telemetry import DEFAULT_RATES_HZ, ONBOARD_RATES_HZ, TelemetryScheduler
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.authority_monitor import AuthorityMonitor, unrealised_wrench
from gcs_tools.scenario_tests import engine
from gcs_tools.scenario_tests.embedded import EmbeddedBackend, _unsigned_v2_pack
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.ground import GroundStation, M
from gcs_tools.scenario_tests.schema import parse_text
from quadwire.airframe import TABLE2


class PlainScheduler(TelemetryScheduler):
    """The pass before the gate (main at issue 23), every call: the oracle."""

    def due(self, t_sim):
        out = []
        for mid, t_next in self._next.items():
            per = self._link_interval.get(mid)
            if per is not None:
                links = sorted(set(self.links) if self.links is not None else self._seen)
                for link in set(links) | set(per):
                    key = (mid, link)
                    iv = per.get(link, self.interval[mid])
                    t_l = self._link_next.get(key, t_next)
                    if t_sim >= t_l and not math.isinf(iv):
                        out.append((link, mid))
                        t_l += iv
                        self._link_next[key] = t_l if t_l > t_sim else t_sim + iv
                    elif math.isinf(iv):
                        self._link_next[key] = t_sim
                continue
            if t_sim >= t_next:
                iv = self.interval[mid]
                if math.isinf(iv):
                    self._next[mid] = math.inf
                    continue
                out.append((None, mid))
                t_next += iv
                self._next[mid] = t_next if t_next > t_sim else t_sim + iv
        return out


MIDS = sorted(DEFAULT_RATES_HZ)
op = st.one_of(
    st.tuples(st.just("interval"), st.sampled_from(MIDS), st.sampled_from([-1, 0, 5_000, 33_333, 100_000, 1e6]),
              st.sampled_from([None, 0, 1, 2])),
    st.tuples(st.just("seen"), st.sampled_from([0, 1, 2, 3])),
    st.tuples(st.just("links"), st.sampled_from([None, (0,), (0, 1), (1, 3)])),
    st.tuples(st.just("pause"), st.integers(1, 300)),
    st.tuples(st.just("profile"), st.sampled_from([0, 1, 2])),
)


def _run(sched, script, steps_between=37):
    t, sent = 0.0, []
    for o in script:
        for _ in range(steps_between):
            t += 0.01
            sent.append(sched.due(t))
        if o[0] == "interval":
            sent.append(sched.set_interval(o[1], o[2], t, o[3]))
        elif o[0] == "seen":
            sched.seen(o[1])
        elif o[0] == "profile":
            sched.use_profile(o[1], ONBOARD_RATES_HZ)
        elif o[0] == "links":
            sched.links = None if o[1] is None else list(o[1])
        else:
            t += 0.01 * o[1]
    for _ in range(200):
        t += 0.01
        sent.append(sched.due(t))
    return sent, [sched.interval_us(m, link) for m in MIDS for link in (None, 0, 1, 2, 3)]


@settings(max_examples=80, deadline=None)
@given(st.lists(op, max_size=12))
def test_heap_scheduler_sends_what_the_plain_pass_sent(script):
    assert _run(TelemetryScheduler(), script) == _run(PlainScheduler(), script)


def test_default_streams_at_100_hz_boundaries():
    """Defaults: HEARTBEAT at 1 Hz, ATTITUDE at 20 Hz; three calls in four have nothing due."""
    sched = TelemetryScheduler()
    calls = [sched.due(k * 0.01) for k in range(1000)]
    heartbeat = [k for k, c in enumerate(calls) if (None, 0) in c]
    assert len(heartbeat) == 10 and np.all(np.diff(heartbeat) == 100)
    assert sum(1 for c in calls if not c) >= 750  # answered from the heap's top, no pass


MISSION = """\
name: boundary_bytes
duration: 90
mission:
  items:
    - takeoff: {alt: 5}
    - waypoint: {north: 12, east: 4, alt: 6}
    - rtl
timeline:
  - {at: 1.0, do: arm}
  - {at: 1.1, do: mission}
checks:
  items_reached: all
"""


def _pymap3d_to_global(self, x, y, z):
    return tuple(float(v) for v in pymap3d.enu2geodetic(x, y, z, self.lat_deg, self.lon_deg, self.alt_m))


def _pymap3d_to_local(self, lat, lon, alt):
    return tuple(float(v) for v in pymap3d.geodetic2enu(lat, lon, alt, self.lat_deg, self.lon_deg, self.alt_m))


def test_embedded_mission_bytes_equal_the_reference_implementations(monkeypatch):
    sc = parse_text(MISSION)
    fast = run_scenario(sc, EmbeddedBackend)
    assert fast.passed, fast.failures()
    monkeypatch.setattr(telemetry.TelemetryScheduler, "due", PlainScheduler.due)
    monkeypatch.setattr(frames.GeodeticOrigin, "to_global", _pymap3d_to_global)
    monkeypatch.setattr(frames.GeodeticOrigin, "to_local", _pymap3d_to_local)
    reference = run_scenario(sc, EmbeddedBackend)
    assert reference.passed and reference.digest == fast.digest


def _plain_receive_frames(self, frames, t):
    """`GroundStation.receive_frames` before issue 23: every frame decoded and dispatched."""
    for frame in frames:
        frame = bytearray(frame)
        try:
            msg = self.rx.decode(frame)
        except M.MAVError as reason:
            msg = M.MAVLink_bad_data(frame, reason.message)
        self.dispatch(msg, t)


def _flown_records(monkeypatch, text):
    """(RunResult, the ground station's Record, frames it decoded) of the scenario `text`."""
    stations = []

    class Kept(GroundStation):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            stations.append(self)
            decode, self.decoded = self.rx.decode, [0]

            def counted(frame):
                self.decoded[0] += 1
                return decode(frame)
            self.rx.decode = counted
    monkeypatch.setattr(engine, "GroundStation", Kept)
    res = run_scenario(parse_text(text), EmbeddedBackend)
    return res, stations[0].record, stations[0].decoded[0]


def test_ground_station_record_as_if_every_frame_were_decoded(monkeypatch):
    text = MISSION.replace("  - {at: 1.1, do: mission}\n", "  - {at: 1.1, do: mission}\n"
                           "  - {at: 20.0, do: {param: {MPC_XY_VEL_MAX: 4.0}}}\n")
    fast, fast_record, fast_decoded = _flown_records(monkeypatch, text)
    monkeypatch.setattr(GroundStation, "receive_frames", _plain_receive_frames)
    plain, plain_record, plain_decoded = _flown_records(monkeypatch, text)
    assert fast.passed and plain.passed and fast.digest == plain.digest
    assert len(plain_record.attitude) > 2000 and len(plain_record.position) > 2000 and plain_record.reached
    assert any("param MPC_XY_VEL_MAX" in e[1] for e in plain_record.events)
    assert fast_record == plain_record
    assert fast_decoded < plain_decoded / 10   # the rows from their bytes, the unread ids dropped


def test_sitl_up_streams_answered_from_the_heap():
    """`sitl up`'s links (the API link on the onboard profile) with a ground station's per-link
    rates and streams turned off (-1), as the scenario ground station sets them: the plain
    pass's messages, and most calls pop nothing (the disabled streams are not re-stamped at
    every call but when something changes)."""
    def make(cls):
        s = cls()
        s.links = [0, 1]
        s.use_profile(1, ONBOARD_RATES_HZ)
        s.set_interval(30, 20_000, 0.0, link=0)
        for mid in (331, 105, 33, 31):
            s.set_interval(mid, -1, 0.0, link=0)
        return s
    fast, plain = make(TelemetryScheduler), make(PlainScheduler)
    calls = [fast.due(k * 0.01) for k in range(3000)]
    assert calls == [plain.due(k * 0.01) for k in range(3000)]
    fast.set_interval(331, 0, 30.0, link=0)     # re-enabled: the phase of the last call, as the pass had it
    plain.set_interval(331, 0, 30.0, link=0)
    assert [fast.due(30.0 + k * 0.01) for k in range(500)] == [plain.due(30.0 + k * 0.01) for k in range(500)]
    assert sum(1 for c in calls if not c) > 500


def test_authority_miss_is_unrealised_wrench_to_the_bit():
    """The boundary's scalar miss (AuthorityMonitor._miss) is `unrealised_wrench`'s arrays, bit
    for bit, for commands within and far beyond the rotors."""
    mon = AuthorityMonitor(ParameterRegistry(), TABLE2)
    rng = np.random.default_rng(3)
    for omega_max in (600.0, 1000.0, math.inf):
        for cmd in np.column_stack([rng.uniform(-5, 60, 300), rng.uniform(-3, 3, (300, 3))]):
            assert mon._miss(cmd, omega_max) == unrealised_wrench(cmd, TABLE2, omega_max).tolist()


def _messages():
    yield M.MAVLink_attitude_message(1234, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0)     # trailing zeros cut
    yield M.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)        # all zero: one byte kept
    yield M.MAVLink_local_position_ned_message(2**32 - 1, 1e3, -2.5, 7.0, 0.5, -0.25, 1e-9)
    yield M.MAVLink_param_value_message(b"MPC_XY_VEL_MAX", 12.0, M.MAV_PARAM_TYPE_REAL32, 1200, 7)
    yield M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 157, 0x40000, 4, 3)
    yield M.MAVLink_global_position_int_message(99, 473977420, 85455940, 488000, 5000, -1, 2, 3, 36000)
    yield MAVLink_protocol_version_message(200, 100, 200, bytes(8), bytes(range(8)))
    yield statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe: sensor data lost, landing")


def test_embedded_frames_are_pymavlinks_to_the_byte():
    for seq in (0, 1, 255):
        for sysid, compid in ((1, 1), (42, 200)):
            plain_mav, fast_mav = (M.MAVLink(None, srcSystem=sysid, srcComponent=compid) for _ in range(2))
            plain_mav.seq = fast_mav.seq = seq
            for plain, fast in zip(_messages(), _messages()):
                fast._pack = _unsigned_v2_pack.__get__(fast)
                assert fast.pack(fast_mav) == plain.pack(plain_mav)
                assert (fast._payload, fast._crc, fast._msgbuf) == (plain._payload, plain._crc, plain._msgbuf)
                assert vars(fast.get_header()) == vars(plain.get_header())
    signed = M.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key, signed.signing.sign_outgoing, signed.signing.timestamp = bytes(32), True, 7
    m = next(_messages())
    m._pack = _unsigned_v2_pack.__get__(m)
    frame = m.pack(signed)
    assert frame[2] & M.MAVLINK_IFLAG_SIGNED and len(frame) == 10 + frame[1] + 2 + 13   # pymavlink's own
