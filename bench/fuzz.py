"""Fuzz a hovering split vehicle (issue 13): mutated MAVLink frames on its UDP port and mutated
Zenoh messages on every key of its bus, while a GCS watches the altitude.

    python bench/fuzz.py                      # 100,000 + 100,000, real time, hover at 10 m
    python bench/fuzz.py --mavlink 20000 --zenoh 20000 --alt 5
    python bench/fuzz.py --signed             # the Zenoh mutations signed with the run key
    python bench/fuzz.py --case flood         # 200,000 unsigned messages as fast as they go, 3 runs
    python bench/fuzz.py --case slow-reader   # a subscriber to every key that stops reading, 3 runs
    python bench/fuzz.py --case slow-reader-secure   # the same with the observer login of --secure
    python bench/fuzz.py --crc                # FTP CRC32 of a 28 MB log while hovering, 3 runs

Starts `sitl up --realtime` on free ports, arms and takes off over MAVLink, waits until the
hover settles, then floods: first MAVLink (valid frames of the messages a GCS sends, then
random bytes, bit flips, truncations, NaN fields, each frame re-framed with a good CRC half of
the time so the mutation reaches the parser's message decoding), then Zenoh (random bytes,
and valid SAMPLE / COMMAND / FAULT / STATUS / TRUTH messages of the live run with bit flips,
truncations, NaN and huge values, future steps; malformed, never a valid forgery of the right run,
step and plausible values). By default the fuzzer is an outsider: it has no run key, so every
message it sends fails the tag check (`quadwire.mac`) before anything else is looked at. With
``--signed`` it reads the run key the launcher prints and signs each mutated message, as a
broken legitimate party would: the checks beneath the tag (sizes, values, steps) are what
refuse them then. Prints packets/s sent, the altitude error
during each flood, the processes' drop counters, and whether the vehicle still answers a
command afterwards. Goal: altitude within 0.5 m, no crash.
"""
from __future__ import annotations

import argparse
import math
import os
import random
import socket
import struct
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from quadwire import mac, transport, wire  # noqa: E402

M = mavutil.mavlink
HOME_ALT = 488.0


class Vehicle:
    """`sitl up --realtime` on free ports, its output kept."""

    def __init__(self, controller: str, *extra: str):
        self.gcs_port, self.api_port = transport.free_port(), transport.free_port()
        self.port = transport.free_port_pair()
        self.vehicle = f"fuzz{self.port}"
        argv = [sys.executable, "-m", "gcs_tools.launcher", "up", "--realtime", "--controller", controller,
                "--port", str(self.port), "--vehicle", self.vehicle, "--gcs", f"127.0.0.1:{self.gcs_port}",
                "--api", f"127.0.0.1:{self.api_port}", *extra]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def bus_key(self) -> mac.BusKey:
        """The run key, from the file whose path the launcher prints."""
        wait_for(lambda: any(x.startswith("[sitl] bus key: ") for x in self.lines), 30, "the bus key line")
        line = next(x for x in self.lines if x.startswith("[sitl] bus key: "))
        return mac.BusKey(transport.read_bus_key(line.split()[3]))

    def observer_config(self) -> str:
        """`--secure`: the observer's Zenoh config, from the line the launcher prints."""
        wait_for(lambda: any(x.startswith("[sitl] secure: ") for x in self.lines), 30, "the secure line")
        line = next(x for x in self.lines if x.startswith("[sitl] secure: "))
        return line.split(" observers use ")[1].split()[0]

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                return self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        return self.proc.wait()


class Gcs:
    """A pymavlink GCS recording the altitude in a thread."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.alts: list[tuple[float, float]] = []
        self.acks: list = []
        self.ftp: list = []
        self.heartbeats = 0
        self._stop = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self._thread.start()

    def _run(self):
        last_hb = 0.0
        while not self._stop:
            now = time.monotonic()
            if now - last_hb > 1.0:
                last_hb = now
                with self._lock:
                    self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            t = m.get_type()
            if t == "LOCAL_POSITION_NED":
                self.alts.append((time.monotonic(), -m.z))
            elif t == "COMMAND_ACK":
                self.acks.append(m)
            elif t == "FILE_TRANSFER_PROTOCOL":
                self.ftp.append((time.monotonic(), m))
            elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.heartbeats += 1

    def command(self, cmd, *p, timeout=5.0):
        n = len(self.acks)
        params = list(p) + [0.0] * (7 - len(p))
        with self._lock:
            self.conn.mav.command_long_send(1, 1, cmd, 0, *params)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for a in self.acks[n:]:
                if a.command == cmd:
                    return a
            time.sleep(0.01)
        return None

    def vehicle_address(self):
        return sorted(self.conn.clients)[0] if self.conn.clients else None

    def close(self):
        self._stop = True
        self._thread.join(2)
        self.conn.close()


def wait_for(pred, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.05)
    raise SystemExit(f"fuzz: timed out waiting for {what}")


def hover(gcs: Gcs, alt: float, attempts: int = 3) -> None:
    """Arm, take off to `alt` and wait until settled. On a loaded machine the first arming may
    stall the autopilot past the plant's hold time (thrust cut, LAND): then try again."""
    wait_for(lambda: gcs.heartbeats > 0, 60, "the first heartbeat")
    time.sleep(2.0)  # pre-arm checks pass once samples flow

    def settled():
        recent = [z for t, z in gcs.alts if t > time.monotonic() - 2.0]
        return len(recent) > 5 and max(abs(z - alt) for z in recent) < 0.2
    for attempt in range(attempts):
        for _ in range(20):
            a = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if a is not None and a.result == M.MAV_RESULT_ACCEPTED:
                break
            time.sleep(1.0)
        else:
            raise SystemExit("fuzz: arming refused")
        time.sleep(3.0)  # a stall at arming (logs opening) lands the vehicle before it flies
        a = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT + alt)
        if a is None or a.result != M.MAV_RESULT_ACCEPTED:
            time.sleep(5.0)
            continue
        end = time.monotonic() + 45
        while time.monotonic() < end and not settled():
            time.sleep(0.1)
        if settled():
            return
        print(f"fuzz: no settled hover on attempt {attempt + 1}; again", flush=True)
        time.sleep(10.0)  # LAND, disarm
    raise SystemExit(f"fuzz: timed out waiting for a settled hover at {alt} m")


# --------------------------------------------------------------------------- MAVLink mutations

def valid_frames(rng: random.Random) -> list[bytes]:
    mav = mavlink2.MAVLink(None, 255, 190)
    msgs = [
        mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        mavlink2.MAVLink_param_request_list_message(1, 1),
        mavlink2.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1),
        mavlink2.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 2.0, 9),
        mavlink2.MAVLink_mission_count_message(1, 1, 3, 0),
        mavlink2.MAVLink_mission_request_list_message(1, 1, 0),
        mavlink2.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0),
        mavlink2.MAVLink_command_long_message(1, 1, 65000, 0, 1, 2, 3, 4, 5, 6, 7),
        mavlink2.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0xFF8, 0, 0, -10, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink2.MAVLink_timesync_message(0, 1),
    ]
    return [m.pack(mav) for m in msgs]


def reframe(payload_frame: bytearray) -> bytes:
    """Fix the CRC of a MAVLink 2 frame (so a mutated payload reaches message decoding)."""
    if len(payload_frame) < 12 or payload_frame[0] != 0xFD:
        return bytes(payload_frame)
    n = payload_frame[1]
    end = 10 + n
    if len(payload_frame) < end + 2:
        return bytes(payload_frame)
    msgid = payload_frame[7] | payload_frame[8] << 8 | payload_frame[9] << 16
    entry = mavlink2.mavlink_map.get(msgid)
    if entry is None:
        return bytes(payload_frame)
    crc = mavutil.x25crc(payload_frame[1:end])
    crc.accumulate([entry.crc_extra])
    struct.pack_into("<H", payload_frame, end, crc.crc)
    return bytes(payload_frame[:end + 2])


def mutate_mavlink(rng: random.Random, frames: list[bytes]) -> bytes:
    kind = rng.randrange(5)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    f = bytearray(rng.choice(frames))
    if kind == 1:  # bit flips
        for _ in range(rng.randrange(1, 6)):
            i = rng.randrange(len(f))
            f[i] ^= 1 << rng.randrange(8)
    elif kind == 2:  # truncation
        return bytes(f[:rng.randrange(len(f))])
    elif kind == 3:  # NaN / inf / huge floats in the payload
        for off in range(10, max(10, 10 + f[1] - 4), 4):
            if rng.random() < 0.5:
                struct.pack_into("<f", f, off, rng.choice([math.nan, math.inf, -math.inf, 3e38]))
    else:  # random payload bytes
        for i in range(10, 10 + f[1]):
            if rng.random() < 0.3:
                f[i] = rng.randrange(256)
    return reframe(f) if rng.random() < 0.5 else bytes(f)


def fuzz_mavlink(addr, n: int, seed: int) -> float:
    rng = random.Random(seed)
    frames = valid_frames(rng)
    data = [mutate_mavlink(rng, frames) for _ in range(min(n, 20000))]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    for i in range(n):
        d = data[i % len(data)]
        if d:
            try:
                s.sendto(d, addr)
            except OSError:
                pass
        if i % 2000 == 1999:
            time.sleep(0.001)  # let the kernel breathe; still ~100k/s
    dt = time.monotonic() - t0
    s.close()
    return n / dt


# --------------------------------------------------------------------------- Zenoh mutations

def fuzz_zenoh(port: int, vehicle: str, n: int, seed: int, rate: float, key: mac.BusKey | None = None) -> float:
    """n mutated messages at about `rate`/s on every key; each signed with `key` if given."""
    rng = random.Random(seed)
    sign = key.sign if key is not None else (lambda b: b)
    keys = wire.Keys(vehicle)
    run_k = [0, 0]
    with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as s:
        def on_sample(m):
            b = m.payload.to_bytes()
            if len(b) == wire.SAMPLE_SIZE:
                run_k[:] = wire.HEADER_RUN_K.unpack_from(b, wire.OFF_RUN)
        s.declare_subscriber(keys.sample, on_sample)
        pubs = [s.declare_publisher(k) for k in keys.all().values() if "alive" not in k]
        wait_for(lambda: run_k[0] != 0, 10, "a sample on the bus")
        t0 = time.monotonic()
        for i in range(n):
            run, k = run_k
            kind = rng.randrange(8)
            if kind == 0:
                msg = rng.randbytes(rng.randrange(0, 200))
            elif kind == 1:
                v = np.array([rng.choice([math.nan, math.inf, 1e300, 0.0]) for _ in range(wire.N_SENSOR)])
                v[rng.randrange(wire.N_SENSOR)] = math.nan  # malformed, not a valid forgery (that needs auth)
                msg = wire.encode_sample(run, k + rng.randrange(-2, 3), v)
            elif kind == 2:
                msg = wire.encode_sample(run, rng.choice([k + 10**6, 2**62, 2**63 + 5]), np.zeros(wire.N_SENSOR))
            elif kind == 3:
                c = np.array([rng.choice([math.nan, -math.inf, 2e6, 0.0]) for _ in range(wire.N_COMMAND)])
                c[rng.randrange(wire.N_COMMAND)] = math.inf
                msg = wire.encode_command(run, k + rng.randrange(-1, 3), c)
            elif kind == 4:
                msg = wire.encode_command(run, rng.choice([2**62, k + 500]), np.zeros(wire.N_COMMAND))
            elif kind == 5:
                msg = bytearray(wire.encode_fault(wire.FaultCommand(immediate=True, d_thrust=1.0), run))
                struct.pack_into("<d", msg, wire.OFF_PAYLOAD + 8 * rng.randrange(1, 5),
                                 rng.choice([math.nan, 1e9, -math.inf]))  # a plausible fault is a valid command
                msg = bytes(msg)
            elif kind == 6:
                st = wire.Status(wire.Source.PLANT, rng.choice(list(wire.State)), run, k, k * 1e-3,
                                 text="fuzz")
                msg = bytearray(wire.encode_status(st))
                for _ in range(rng.randrange(0, 3)):
                    j = rng.randrange(len(msg))
                    msg[j] ^= 1 << rng.randrange(8)
                msg = bytes(msg)
            else:
                b = bytearray(wire.encode_sample(run, k, np.zeros(wire.N_SENSOR)))
                if rng.random() < 0.5:
                    b = b[:rng.randrange(len(b))]
                else:  # version or type byte: malformed (a flip in k or the values may be a valid forgery)
                    b[rng.randrange(2)] ^= 1 << rng.randrange(8)
                msg = bytes(b)
            rng.choice(pubs).put(sign(bytes(msg)))
            if i % 100 == 99:  # paced to about `rate` messages/s
                lag = t0 + (i + 1) / rate - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
        dt = time.monotonic() - t0
    return n / dt


# --------------------------------------------------------------------------- issue 24: flood, slow reader

def load_average() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def flood_zenoh(port: int, vehicle: str, n: int) -> tuple[float, dict]:
    """n unsigned messages as fast as one Python session puts them, on every key the processes
    listen to (the hot keys, status, fault, truth): copies of the live run's messages with their
    tag zeroed, the kind a third session on the open bus can make. Returns (messages/s, the
    processes' drop counters from their statuses after the flood)."""
    keys = wire.Keys(vehicle)
    run_k = [0, 0]
    dropped = {}
    with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as s:
        def on_sample(m):
            b = m.payload.to_bytes()
            if len(b) == wire.SAMPLE_SIZE:
                run_k[:] = wire.HEADER_RUN_K.unpack_from(b, wire.OFF_RUN)

        def on_status(m):
            try:
                st = wire.decode_status(m.payload.to_bytes())
                dropped[st.source.name.lower()] = st.dropped
            except wire.WireError:
                pass
        subs = [s.declare_subscriber(keys.sample, on_sample), s.declare_subscriber(keys.plant_status, on_status),
                s.declare_subscriber(keys.fc_status, on_status)]
        pubs = {name: s.declare_publisher(getattr(keys, name))
                for name in ("sample", "command", "fault", "plant_status", "fc_status", "truth")}
        wait_for(lambda: run_k[0] != 0, 10, "a sample on the bus")
        time.sleep(0.5)
        run, k = run_k
        msgs = [("sample", wire.encode_sample(run, k + 5, np.zeros(wire.N_SENSOR))),
                ("command", wire.encode_command(run, k + 5, np.zeros(wire.N_COMMAND))),
                ("fault", wire.encode_fault(wire.FaultCommand(immediate=True, d_thrust=-5.0), run, 7)),
                ("plant_status", wire.encode_status(wire.Status(wire.Source.PLANT, wire.State.THRUST_CUT, run, k,
                                                                k * 1e-3, text="flood"))),
                ("fc_status", wire.encode_status(wire.Status(wire.Source.FC, wire.State.DONE, run, k, text="flood"))),
                ("truth", wire.encode_truth(run, k, np.zeros((10, wire.N_TRUTH))))]
        puts = [(pubs[name].put, msg) for name, msg in msgs]
        t0 = time.monotonic()
        for i in range(n):
            put, msg = puts[i % len(puts)]
            put(msg)
        rate = n / (time.monotonic() - t0)
        time.sleep(1.5)  # two status periods: the counters after the flood
        for sub in subs:
            sub.undeclare()
    return rate, dict(dropped)


SLOW_READER = """
import sys, time, zenoh
sys.path.insert(0, {root!r})
from quadwire import transport, wire
transport.use_one_zenoh_thread()
conf = transport.make_config(transport.Endpoints(connect={connect!r}), {conf!r})
with transport.open_session(conf) as s:
    sub = s.declare_subscriber(wire.Keys({vehicle!r}).everything, zenoh.handlers.FifoChannel(16))
    print("reading", flush=True)
    while True:
        sub.recv()
"""


def slow_reader(port: int, vehicle: str, seconds: float, conf: str | None = None) -> dict:
    """A process subscribed to every key of the vehicle (a FIFO of 16), reading, then SIGSTOPped
    for `seconds`: it stops reading its socket, as a logger that hangs or a login that never
    reads would; the vehicle's sends to it must drop, not wait. Returns its counters."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    connect = (f"tls/127.0.0.1:{port}", f"tls/127.0.0.1:{port + 1}") if conf else \
        transport.observer_endpoints(port).connect
    code = SLOW_READER.format(root=root, connect=connect, conf=conf, vehicle=vehicle)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "reading", "the slow reader did not start"
        time.sleep(1.0)  # reading: its subscription is declared everywhere
        os.kill(proc.pid, 19)  # SIGSTOP: its socket fills up
        time.sleep(seconds)
        os.kill(proc.pid, 18)  # SIGCONT
    finally:
        proc.kill()
        proc.wait()
    return {"stopped_s": seconds}


def run_case(case: str, runs: int, alt: float, controller: str, n: int, seconds: float) -> bool:
    """`case` (flood, slow-reader, slow-reader-secure) `runs` times against a fresh real-time
    hover each; prints each run's figures and returns whether all kept the altitude within 0.5 m."""
    ok = True
    errs = []
    for r in range(runs):
        v = Vehicle(controller, *(["--secure"] if case == "slow-reader-secure" else []))
        gcs = Gcs(v.gcs_port)
        gcs.start()
        try:
            hover(gcs, alt)
            load = load_average()
            t0 = time.monotonic()
            if case == "flood":
                rate, dropped = flood_zenoh(v.port, v.vehicle, n)
                what = f"{n:,} unsigned messages at {rate:,.0f}/s; drops counted {dropped}"
            else:
                slow_reader(v.port, v.vehicle, seconds, v.observer_config() if case.endswith("secure") else None)
                what = f"a subscriber to every key SIGSTOPped {seconds:g} s"
            time.sleep(1.0)
            err, npos = altitude_error(gcs, t0, time.monotonic(), alt)
            ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148)
            alive = v.proc.poll() is None
            errs.append(err)
            good = err < 0.5 and alive and ack is not None
            ok &= good
            print(f"fuzz: {case} run {r + 1}/{runs}: {what}: altitude error {err:.3f} m ({npos} positions), "
                  f"processes {'running' if alive else 'EXITED'}, command {'answered' if ack else 'NOT answered'}, "
                  f"load average {load} -> {load_average()}: {'ok' if good else 'FAIL'}", flush=True)
        finally:
            gcs.close()
            v.stop()
            for line in v.lines:
                if "thrust cut" in line or "FAILSAFE" in line or "Traceback" in line or "plant lost" in line \
                        or "dropped a bad message" in line:
                    print(f"  {line[:200]}")
    print(f"fuzz: {case}: altitude error over {runs} runs: max {max(errs):.3f} m, "
          f"runs {' '.join(f'{e:.3f}' for e in errs)}")
    return ok


def altitude_error(gcs: Gcs, t0: float, t1: float, alt: float) -> tuple[float, int]:
    zs = [z for t, z in gcs.alts if t0 <= t <= t1]
    return (max(abs(z - alt) for z in zs) if zs else math.inf), len(zs)


# --------------------------------------------------------------------------- FTP CRC (issue 24)

CRC_LOG_BYTES = 28 * 1024 * 1024


def crc_case(args) -> bool:
    """`--crc`: a 28 MB log in the vehicle's log folder; while it hovers, one CalcFileCRC32 of it,
    then bursts of 16 for `--crc-seconds`; prints per run the time to the first CRC, the replies,
    the altitude error and the autopilot's boundary figures. Goal: within 0.5 m every run."""
    ok = True
    for run in range(args.runs):
        ok &= _crc_run(args, run)
    return ok


def _ask_crc(gcs: Gcs, seq: int, path: bytes, n: int) -> int:
    """n CalcFileCRC32 requests of `path` from seq on; returns the next seq."""
    from autopilot.mavlink import ftp

    for _ in range(n):
        payload = ftp.build_payload(ftp.Header(seq, 0, ftp.OP.CALC_FILE_CRC32, len(path), data=path))
        with gcs._lock:
            gcs.conn.mav.file_transfer_protocol_send(0, 1, 1, payload)
        seq += 2
    return seq


def _crc_run(args, run: int) -> bool:
    import shutil
    import tempfile
    import zlib

    from autopilot.mavlink import ftp

    root = tempfile.mkdtemp(prefix="fuzz_crc_")
    os.makedirs(os.path.join(root, "2026-01-01"))
    data = os.urandom(CRC_LOG_BYTES)
    with open(os.path.join(root, "2026-01-01", "00_00_00.ulg"), "wb") as f:
        f.write(data)
    want, path = zlib.crc32(data) & 0xFFFFFFFF, b"log/00_00_00.ulg"
    v = Vehicle(args.controller, "--log-dir", root)
    gcs = Gcs(v.gcs_port)
    gcs.start()
    try:
        try:
            hover(gcs, args.alt)
        except SystemExit as e:
            recent = [round(z, 2) for _t, z in gcs.alts[-20:]]
            print(f"fuzz crc run {run + 1}: {e}; last altitudes {recent}; load {os.getloadavg()[0]:.1f}")
            for line in v.lines:
                if "FAILSAFE" in line or "Traceback" in line or "Error" in line or "slow boundary" in line:
                    print(f"  {line[:200]}")
            return False
        load = os.getloadavg()[0]
        t0, n0 = time.monotonic(), len(gcs.ftp)
        seq = _ask_crc(gcs, 2, path, 1)
        wait_for(lambda: len(gcs.ftp) > n0, 30, "the first CRC")
        first_s = gcs.ftp[n0][0] - t0
        asked = 1
        while time.monotonic() - t0 < args.crc_seconds:
            before = len(gcs.ftp)
            seq = _ask_crc(gcs, seq, path, 16)
            asked += 16
            end = time.monotonic() + 5
            while len(gcs.ftp) - before < 16 and time.monotonic() < end:
                time.sleep(0.05)
        time.sleep(2.0)
        err, n = altitude_error(gcs, t0, time.monotonic(), args.alt)
        heads = [ftp.parse_payload(m.payload) for _t, m in gcs.ftp[n0:]]
    finally:
        gcs.close()
        code = v.stop()
        shutil.rmtree(root, ignore_errors=True)
    crcs = [struct.unpack("<I", x.data[:4])[0] for x in heads if x.opcode == ftp.OP.ACK]
    naks = sum(1 for x in heads if x.opcode == ftp.OP.NAK)
    status = next((x for x in reversed(v.lines) if "boundaries" in x and "worst" in x), "")
    status = status[status.find("boundaries"):].split(", mavlink")[0] if status else "(no status line)"
    slow = [x.split("slow boundary", 1)[1][:60] for x in v.lines if "slow boundary" in x]
    print(f"fuzz crc run {run + 1}: load {load:.1f}; first CRC of 28 MB in {first_s:.2f} s; {asked} requests: "
          f"{crcs.count(want)} right CRCs, {len(crcs) - crcs.count(want)} wrong, {naks} NAKs (queue full); "
          f"altitude error {err:.3f} m ({n} positions); autopilot {status}; slow boundaries {slow}; exit {code}",
          flush=True)
    return bool(crcs) and crcs.count(want) == len(crcs) and err < 0.5


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mavlink", type=int, default=100_000, help="mutated MAVLink datagrams (default 100000)")
    ap.add_argument("--zenoh", type=int, default=100_000, help="mutated Zenoh messages (default 100000)")
    ap.add_argument("--zenoh-rate", type=float, default=20_000, help="Zenoh messages/s (default 20000)")
    ap.add_argument("--alt", type=float, default=10.0, help="hover altitude [m] (default 10)")
    ap.add_argument("--controller", default="ekf-lqr", choices=("lmi", "ekf-lqr"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--signed", action="store_true", help="sign the Zenoh mutations with the run key (an insider)")
    ap.add_argument("--case", choices=("flood", "slow-reader", "slow-reader-secure"), default=None,
                    help="instead of the mutations: the issue-24 case, against a fresh hover each run")
    ap.add_argument("--runs", type=int, default=3, help="runs of --case or --crc (default 3)")
    ap.add_argument("--flood", type=int, default=200_000, help="messages of --case flood (default 200000)")
    ap.add_argument("--stopped", type=float, default=10.0, help="seconds the slow reader stops reading (default 10)")
    ap.add_argument("--crc", action="store_true", help="only the FTP CRC case (issue 24): CRCs of a 28 MB log")
    ap.add_argument("--crc-seconds", type=float, default=10.0, help="--crc: seconds of bursts of 16 (default 10)")
    args = ap.parse_args(argv)
    if args.crc or args.case is not None:
        ok = crc_case(args) if args.crc else run_case(args.case, args.runs, args.alt, args.controller, args.flood,
                                                       args.stopped)
        print("fuzz: PASS" if ok else "fuzz: FAIL")
        return 0 if ok else 1
    v = Vehicle(args.controller)
    gcs = Gcs(v.gcs_port)
    gcs.start()
    ok = True
    try:
        hover(gcs, args.alt)
        addr = gcs.vehicle_address()
        print(f"fuzz: hovering at {args.alt:g} m; vehicle's GCS link at {addr[0]}:{addr[1]}", flush=True)
        t0 = time.monotonic()
        rate = fuzz_mavlink(addr, args.mavlink, args.seed)
        time.sleep(1.0)
        err, n = altitude_error(gcs, t0, time.monotonic(), args.alt)
        print(f"fuzz: MAVLink {args.mavlink} mutated datagrams at {rate:,.0f}/s: altitude error {err:.3f} m "
              f"({n} positions)", flush=True)
        ok &= err < 0.5
        t0 = time.monotonic()
        rate = fuzz_zenoh(v.port, v.vehicle, args.zenoh, args.seed, args.zenoh_rate,
                          v.bus_key() if args.signed else None)
        time.sleep(1.0)
        err, n = altitude_error(gcs, t0, time.monotonic(), args.alt)
        if os.environ.get("FUZZ_DEBUG"):
            print([(round(t - t0, 2), round(z, 2)) for t, z in gcs.alts if t > t0 - 1])
        print(f"fuzz: Zenoh {args.zenoh} mutated messages at {rate:,.0f}/s: altitude error {err:.3f} m "
              f"({n} positions)", flush=True)
        ok &= err < 0.5
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148)
        alive = v.proc.poll() is None
        print(f"fuzz: afterwards: processes {'running' if alive else 'EXITED'}, command "
              f"{'answered' if ack is not None else 'NOT answered'}", flush=True)
        ok &= alive and ack is not None
    finally:
        gcs.close()
        code = v.stop()
        for line in v.lines:
            if "dropped a bad message" in line or "FAILSAFE" in line or "thrust cut" in line \
                    or "MAVLink received" in line or "ignored a plant" in line or "Traceback" in line \
                    or "fault:" in line:
                print(f"  {line[:200]}")
        print(f"fuzz: sitl up exited {code}")
    print("fuzz: PASS" if ok else "fuzz: FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
