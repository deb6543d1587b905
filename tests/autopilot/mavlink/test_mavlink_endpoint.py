"""The endpoint on real loopback sockets: UDP both ways, TCP server, garbage and MAVLink 1."""
import random
import socket
import time

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2
from sitl_process import free_port

from autopilot.shells.mavlink_endpoint import MAX_UDP_PEERS, UDP_PEER_TIMEOUT_S, LinkConfig, MavlinkEndpoint

M = mavlink2


def _wait(ep, n=1, timeout=2.0):
    got, deadline = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += ep.poll()
        time.sleep(0.005)
    return got


def test_udp_link_sends_to_the_gcs_port_and_hears_its_answers():
    gcs_port = free_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(2.0)
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", gcs_port))], sysid=7)
    try:
        assert ep.local_address(0)[0] == "127.0.0.1"  # loopback by default
        ep.send(None, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        data, addr = gcs.recvfrom(1024)
        parser = M.MAVLink(None)
        msg = parser.parse_buffer(data)[0]
        assert data[0] == 0xFD and msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 7
        # The GCS answers to the address the packet came from; garbage and MAVLink 1 too.
        tx2 = M.MAVLink(None, srcSystem=255, srcComponent=190)
        tx1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.sendto(random.Random(1).randbytes(300) + b"\xfd\x09", addr)  # ends like a packet start
        good = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(tx2)
        corrupt = bytearray(good)
        corrupt[-1] ^= 0xFF  # bad CRC
        gcs.sendto(bytes(corrupt), addr)
        gcs.sendto(good, addr)
        # After the peer spoke MAVLink 2, its MAVLink 1 frames are dropped.
        gcs.sendto(mavlink1.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(tx1), addr)
        got = _wait(ep, 1)
        time.sleep(0.05)
        got += ep.poll()
        assert [m.get_type() for _l, m in got] == ["HEARTBEAT"]
        assert ep.stats.mavlink1_dropped == 1 and ep.stats.bad_packets >= 2
    finally:
        ep.close()
        gcs.close()


def _udp_peers(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.3)
    return socks


def _heard(sock) -> bool:
    """Whether `sock` gets the vehicle's next datagram (a HEARTBEAT of sysid 7)."""
    try:
        msg = M.MAVLink(None).parse_buffer(sock.recvfrom(1024)[0])[0]
    except TimeoutError:
        return False
    return msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 7


BEAT = M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)


def _say(sock, ep, msg, n=1, t_sim=None):
    """`sock` sends `msg` to the vehicle's link; the endpoint takes it in (n messages)."""
    sock.sendto(msg.pack(M.MAVLink(None, srcSystem=255, srcComponent=190)), ep.local_address(0))
    got, deadline = [], time.monotonic() + 2.0
    while len(got) < n and time.monotonic() < deadline:
        got += ep.poll(t_sim=t_sim)
        time.sleep(0.005)
    assert len(got) == n


def test_every_udp_peer_is_answered_and_one_that_spoke_before_is_answered_at_once_again():
    """Two GCS on one UDP link (as pymavlink's udpin and MAVProxy's outputs serve theirs): each
    peer that sent a valid frame gets everything, and the configured remote always.
    The clean-clone failure of test_by_hand's LOG_ENTRY test, replayed: the GCS silent > 3 s,
    a raw peer on another port took the link (one partner) and closed; the GCS's next request
    was answered to the dead port (the GCS got the link back only after 3 s), no LOG_ENTRY."""
    gcs_port = free_port()
    configured = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    configured.bind(("127.0.0.1", gcs_port))
    configured.settimeout(0.3)
    wall = [1000.0]
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", gcs_port))], sysid=7, wall_clock=lambda: wall[0])
    gcs, raw = _udp_peers(2)
    try:
        ep.send(None, BEAT)
        assert _heard(configured)  # nobody spoke yet: the configured remote
        _say(gcs, ep, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        ep.send(None, BEAT)
        assert _heard(gcs) and _heard(configured)  # the configured remote always
        wall[0] += UDP_PEER_TIMEOUT_S + 1  # the GCS quiet (a script not reading)
        _say(raw, ep, M.MAVLink_param_request_read_message(7, 1, b"MPC_XY_CRUISE", -1))
        ep.send(None, BEAT)
        assert _heard(raw) and _heard(gcs) and _heard(configured)  # the new peer at once, the others still
        raw.close()
        _say(gcs, ep, M.MAVLink_log_request_list_message(7, 1, 0, 0xFFFF))  # at once after
        ep.send(None, BEAT)
        assert _heard(gcs)
    finally:
        ep.close()
        for s in (configured, gcs, raw):
            s.close()


def test_a_udp_flood_from_other_sockets_never_takes_a_live_peers_stream():
    """At most MAX_UDP_PEERS addresses are served. With every slot held by a live peer a new
    sender (a flood from one more socket) is handled but not served (counted), and the peers
    keep everything (before: the latest sender took the one partner's link and its parameter
    list). A peer silent UDP_PEER_TIMEOUT_S on both clocks gives its slot to the next newcomer;
    silent on the wall clock alone (the simulation paused), it keeps it (the Time rule)."""
    wall = [1000.0]
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", free_port()))], sysid=7, wall_clock=lambda: wall[0])
    socks = _udp_peers(MAX_UDP_PEERS + 1)
    peers, newcomer = socks[:-1], socks[-1]
    flood = M.MAVLink_param_request_list_message(7, 1)
    hb = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    try:
        for s in socks:
            _say(s, ep, flood, t_sim=100.0)  # every sender's frame is handled
        ep.send(None, BEAT)
        assert all(_heard(s) for s in peers) and not _heard(newcomer)
        assert ep.stats.udp_peers_refused == 1
        # Peer 0 silent 4 s of wall time, the simulation paused meanwhile: it keeps its slot.
        wall[0] += UDP_PEER_TIMEOUT_S + 1
        for s in peers[1:]:
            _say(s, ep, hb, t_sim=100.5)
        _say(newcomer, ep, flood, t_sim=100.5)
        ep.send(None, BEAT)
        assert _heard(peers[0]) and not _heard(newcomer) and ep.stats.udp_peers_refused == 2
        # Silent on both clocks: the newcomer takes its slot; the live peers keep theirs.
        wall[0] += 0.5
        for s in peers[1:]:
            _say(s, ep, hb, t_sim=100.0 + UDP_PEER_TIMEOUT_S + 1)
        _say(newcomer, ep, flood, t_sim=100.0 + UDP_PEER_TIMEOUT_S + 1)
        ep.send(None, BEAT)
        assert _heard(newcomer) and not _heard(peers[0]) and all(_heard(s) for s in peers[1:])
    finally:
        ep.close()
        for s in socks:
            s.close()


def test_tcp_server_serves_every_client():
    port = free_port(kind=socket.SOCK_STREAM)
    ep = MavlinkEndpoint([LinkConfig("tcp", "tcp", local=("127.0.0.1", port))])
    clients = [socket.create_connection(("127.0.0.1", port), timeout=2.0) for _ in range(2)]
    try:
        tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        clients[0].sendall(M.MAVLink_param_request_list_message(1, 1).pack(tx))
        got = _wait(ep, 1)
        assert got and got[0][1].get_type() == "PARAM_REQUEST_LIST"
        ep.send(0, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        for c in clients:
            msg = M.MAVLink(None).parse_buffer(c.recv(1024))[0]
            assert msg.get_type() == "HEARTBEAT"
        clients[1].close()  # a client leaving is dropped, the others stay
        time.sleep(0.05)
        ep.poll()
        ep.send(0, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        assert M.MAVLink(None).parse_buffer(clients[0].recv(1024))[0].get_type() == "HEARTBEAT"
    finally:
        ep.close()
        for c in clients:
            c.close()


def test_a_mavlink1_peer_is_answered_in_mavlink1_until_it_speaks_mavlink2():
    """QGroundControl's start-up: MAVLink 1 heartbeat and a request, answered in MAVLink 1 (as PX4
    does), then the GCS switches to MAVLink 2 and is answered in MAVLink 2 from then on; a
    message MAVLink 1 cannot carry (id > 255) is not sent to a MAVLink 1 peer."""
    gcs_port = free_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(2.0)
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", gcs_port))], sysid=1)
    try:
        addr = ep.local_address(0)
        tx1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.sendto(tx1.heartbeat_encode(6, 8, 0, 0, 0).pack(tx1), addr)
        gcs.sendto(tx1.param_request_read_encode(1, 1, b"MAV_SYS_ID", -1).pack(tx1), addr)
        got = _wait(ep, 2)
        assert [m.get_type() for _l, m in got] == ["HEARTBEAT", "PARAM_REQUEST_READ"]
        assert got[1][1].param_id == "MAV_SYS_ID" and ep.peer_version(0) == 1
        assert ep.stats.mavlink1_received == 2
        ep.send(0, M.MAVLink_param_value_message(b"MAV_SYS_ID", 1.0, 6, 40, 0))
        ep.send(0, M.MAVLink_button_change_message(1, 2, 3))  # id 257: not in v1
        ep.send(0, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        rx1 = mavlink1.MAVLink(None)
        frames = [gcs.recvfrom(1024)[0] for _ in range(2)]
        assert [f[0] for f in frames] == [0xFE, 0xFE]  # MAVLink 1 frames
        msgs = [rx1.parse_buffer(f)[0] for f in frames]
        assert [m.get_type() for m in msgs] == ["PARAM_VALUE", "HEARTBEAT"]
        assert msgs[0].param_id == "MAV_SYS_ID" and msgs[1].autopilot == 12
        # The GCS switches to MAVLink 2: answered in MAVLink 2, its MAVLink 1 frames dropped.
        tx2 = M.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.sendto(tx2.heartbeat_encode(6, 8, 0, 0, 0).pack(tx2), addr)
        assert [m.get_type() for _l, m in _wait(ep, 1)] == ["HEARTBEAT"] and ep.peer_version(0) == 2
        ep.send(0, M.MAVLink_button_change_message(1, 2, 3))
        data = gcs.recvfrom(1024)[0]
        assert data[0] == 0xFD and M.MAVLink(None).parse_buffer(data)[0].get_type() == "BUTTON_CHANGE"
        gcs.sendto(tx1.heartbeat_encode(6, 8, 0, 0, 0).pack(tx1), addr)
        time.sleep(0.05)
        assert ep.poll() == [] and ep.stats.mavlink1_dropped == 1
    finally:
        ep.close()
        gcs.close()


def test_poll_takes_in_a_bounded_number_of_datagrams():
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", free_port()))])
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        frame = M.MAVLink_param_request_list_message(1, 1).pack(tx)
        for _ in range(100):
            s.sendto(frame, ep.local_address(0))
        time.sleep(0.1)
        first = ep.poll(max_messages=16, max_datagrams=16)
        assert len(first) == 16 and ep.stats.deferred_polls == 1
        rest = ep.poll(max_messages=1000, max_datagrams=1000)
        assert len(rest) == 84  # nothing lost, only deferred
    finally:
        ep.close()
        s.close()
