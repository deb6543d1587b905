"""MAVLink work per step boundary, TCP clients, parameter announcements (issue 24, items 3 and 9,
and the low item on PARAM_VALUE).

* FTP CalcFileCRC32 on a 28 MB log: one request, then a burst of 16, on a real UDP link to the
  in-process vehicle (`gcs_tools.standalone.Simulation` and `MavlinkEndpoint`, stepped by the
  standalone server's loop in this thread; the client is a pymavlink connection in another
  thread). Each boundary reads at most `ftp.BYTES_PER_POLL` bytes, the CRC is zlib's of the file,
  and the worst boundary is a fraction of what one unsliced CRC costs (printed).
* 500 idle TCP clients cost the vehicle at most MAX_TCP_CLIENTS descriptors and a later GCS is
  served.
* A PARAM_SET from the API link's client is announced as PARAM_VALUE on the GCS link.
"""
from __future__ import annotations

import errno
import os
import socket
import struct
import threading
import time
import zlib

import pytest
from sitl_process import GroundStation, M, free_port, standalone

from autopilot.logs.log_store import DirectoryLogStore
from autopilot.mavlink import ftp
from autopilot.shells.mavlink_endpoint import MAX_TCP_CLIENTS, MESSAGES_PER_BOUNDARY, LinkConfig, MavlinkEndpoint
from gcs_tools.standalone import make_simulation

LOG_BYTES = 28 * 1024 * 1024


def _crc_request(seq: int, path: str) -> list[int]:
    return ftp.build_payload(ftp.Header(seq, 0, ftp.OP.CALC_FILE_CRC32, len(path), data=path.encode()))


def _fly_boundaries(sim, ep, stop: threading.Event, times: list, reads: list) -> None:
    """The standalone server's loop (`StandaloneServer.run`, as fast as possible), each
    boundary's wall time and FTP bytes read recorded."""
    while not stop.is_set():
        sim.run_steps(10)
        now = time.monotonic()
        for link, msg in ep.poll(MESSAGES_PER_BOUNDARY, MESSAGES_PER_BOUNDARY, t_sim=sim.t):
            for reply in sim.handle(msg, now, link):
                ep.send(link, reply)
        ep.send_all(sim.poll(now))
        times.append(time.monotonic() - now)
        reads.append(sim.vehicle.ftp.bytes_read)
        time.sleep(0.002)  # the client's turn (real time leaves the loop ~9 ms a boundary)


def test_a_crc_of_a_28_mb_log_is_sliced_across_boundaries(tmp_path):
    day = tmp_path / "log" / "2026-12-23"
    day.mkdir(parents=True)
    log = day / "10_00_00.ulg"
    log.write_bytes(os.urandom(LOG_BYTES))
    want = zlib.crc32(log.read_bytes()) & 0xFFFFFFFF
    port = free_port()
    sim = make_simulation()
    store = DirectoryLogStore(tmp_path / "log")
    sim.vehicle.attach_shell(unix_time=time.time(), links=[0], log_store=store)
    # Before: the whole file in one call, as one boundary took it (issue 24: 0.16-0.27 s).
    whole = ftp.FtpServer(sim.vehicle.ftp.tree, 1)
    t0 = time.perf_counter()
    whole.respond(ftp.parse_payload(_crc_request(1, "log/10_00_00.ulg")))
    unsliced_s = time.perf_counter() - t0
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", port))])
    gcs = GroundStation(port)
    stop, times, reads = threading.Event(), [], []
    loop = threading.Thread(target=_fly_boundaries, args=(sim, ep, stop, times, reads), daemon=True)
    loop.start()
    try:
        gcs.connect()
        crcs = {}
        for seq in [1] + list(range(10, 26)):  # one, then a burst of 16
            gcs.mav.file_transfer_protocol_send(0, 1, 1, _crc_request(seq, "log/10_00_00.ulg"))
        end = time.monotonic() + 25
        while len(crcs) < 17 and time.monotonic() < end:
            m = gcs.recv("FILE_TRANSFER_PROTOCOL", timeout=max(0.1, end - time.monotonic()))
            h = ftp.parse_payload(m.payload)
            crcs[h.seq - 1] = (h.opcode, h.data)
    finally:
        stop.set()
        loop.join(5)
        gcs.close()
        ep.close()
    acks = {s: struct.unpack("<I", d[:4])[0] for s, (op, d) in crcs.items() if op == ftp.OP.ACK}
    naks = [s for s, (op, _d) in crcs.items() if op == ftp.OP.NAK]
    assert acks and set(acks.values()) == {want}
    assert len(acks) == ftp.MAX_JOBS and len(naks) == 17 - ftp.MAX_JOBS  # the queue is bounded
    assert max(reads) <= ftp.BYTES_PER_POLL
    busy = [t for t, n in zip(times, reads) if n > 0]
    median = sorted(busy)[len(busy) // 2]
    print(f"unsliced CRC of 28 MB: {unsliced_s * 1e3:.1f} ms in one call; sliced: worst boundary reading "
          f"{max(busy) * 1e3:.2f} ms, median {median * 1e3:.2f} ms over {len(busy)} boundaries "
          f"(worst of all {max(times) * 1e3:.2f} ms)")
    # Four CRCs of 28 MB at 256 kB a boundary: 448 boundaries that read. The worst one's wall time
    # is the machine's (a preempted boundary on a loaded host), so the median is what is held.
    assert len(busy) >= ftp.MAX_JOBS * LOG_BYTES // ftp.BYTES_PER_POLL
    assert median < unsliced_s / 3


def _fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def _serve_later_gcs(port: int, deadline: float):
    """Connect a GCS over TCP and wait for its first HEARTBEAT, reconnecting, as MAVProxy and
    QGroundControl do, when the vehicle closes the connection. It may: with every slot taken by
    clients accepted less than TCP_EVICT_IDLE_S ago (the idle ones' SYNs the full backlog dropped
    are retried by the kernel 1, 3 and 7 s later, and land in fresh slots), a newcomer is closed
    at once. Returns the connection and how many connections it took."""
    from pymavlink import mavutil
    attempts = 0
    while time.monotonic() < deadline:
        attempts += 1
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190)
        try:
            while time.monotonic() < deadline:
                conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0) is not None:
                    return conn, attempts
        except (ConnectionResetError, BrokenPipeError):
            conn.close()
            time.sleep(0.5)
            continue
        conn.close()
    raise AssertionError(f"the later GCS was never served ({attempts} connections)")


@pytest.mark.slow
def test_500_idle_tcp_clients_cost_a_bounded_number_of_fds_and_a_later_gcs_is_served():
    port = free_port()
    with standalone("--tcp", str(port), speed=2.0) as (proc, _gcs, _api):
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), 1).close()
                break
            except OSError:
                time.sleep(0.2)
        time.sleep(0.5)
        base = _fds(proc.pid)
        idle = []
        try:
            for _ in range(500):
                # Non-blocking: a connect the full listen backlog holds back (the kernel drops
                # its SYN and retries it 1 s later) no longer blocks the loop for its timeout
                # (that was ~60 s of this test); it completes or is refused on its own.
                s = socket.socket()
                s.setblocking(False)
                if s.connect_ex(("127.0.0.1", port)) in (0, errno.EINPROGRESS):
                    idle.append(s)
                else:
                    s.close()
            time.sleep(1.0)
            held = _fds(proc.pid) - base
            print(f"500 idle TCP clients: the vehicle holds {held} more descriptors (cap {MAX_TCP_CLIENTS})")
            assert held <= MAX_TCP_CLIENTS
            time.sleep(2.5)  # the idle ones may now give their slot to a client that talks
            conn, attempts = _serve_later_gcs(port, time.monotonic() + 30)
            try:
                conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                           M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            finally:
                conn.close()
            print(f"the later GCS was served after {attempts} connection(s)")
            assert _fds(proc.pid) - base <= MAX_TCP_CLIENTS
        finally:
            for s in idle:
                s.close()


def test_a_parameter_set_on_one_link_is_announced_on_the_other():
    with standalone(speed=5.0) as (proc, gcs_port, api_port):
        gcs, api = GroundStation(gcs_port), GroundStation(api_port, sysid=245)
        try:
            gcs.connect()
            api.connect()
            api.mav.param_set_send(1, 1, b"COM_DL_LOSS_T", 17.0, M.MAV_PARAM_TYPE_REAL32)
            api.recv("PARAM_VALUE", lambda m: m.param_id == "COM_DL_LOSS_T", 5)
            m = gcs.recv("PARAM_VALUE", lambda m: m.param_id == "COM_DL_LOSS_T", 5)
            assert m.param_value == 17.0
        finally:
            gcs.close()
            api.close()


def test_the_log_store_walks_its_folder_at_most_once_per_max_age(tmp_path):
    """A flood of LOG_REQUEST_DATA / FTP opens costs no folder walk each."""
    (tmp_path / "a.ulg").write_bytes(b"x" * 100)
    now = [0.0]
    store = DirectoryLogStore(tmp_path, clock=lambda: now[0])
    assert [e.name for e in store.entries()] == ["a.ulg"]
    (tmp_path / "b.ulg").write_bytes(b"y" * 10)
    assert len(store.entries()) == 1  # within max_age_s: the listing is reused
    now[0] += store.max_age_s
    assert [e.name for e in store.entries()] == ["a.ulg", "b.ulg"]
    assert store.read(0, 98, 10) == b"xx" and store.read(1, 0, 3) == b"yyy"



def test_a_silent_tcp_client_is_closed_only_when_both_clocks_passed_the_timeout():
    """The Time rule: a TCP client silent for the idle timeout on the wall clock while the
    simulation stood still (paused) is kept; once simulation time passed it too, it is closed."""
    ep = MavlinkEndpoint([LinkConfig("tcp", "tcp", local=("127.0.0.1", 0))], tcp_idle_timeout_s=0.3)
    try:
        client = socket.create_connection(ep.local_address(0), 2)
        ep.poll(t_sim=0.0)
        assert ep.tcp_clients(0) == 1
        time.sleep(0.4)
        ep.poll(t_sim=0.1)  # wall 0.4 s, simulation 0.1 s: kept
        assert ep.tcp_clients(0) == 1
        ep.poll(t_sim=0.5)
        assert ep.tcp_clients(0) == 0 and ep.stats.tcp_idle_closed == 1
        client.settimeout(2)
        assert client.recv(100) == b""  # the vehicle closed it
        client.close()
    finally:
        ep.close()
