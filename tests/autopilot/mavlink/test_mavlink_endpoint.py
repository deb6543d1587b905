"""The endpoint on real loopback sockets: UDP both ways, TCP server, garbage and MAVLink 1."""
import random
import socket
import time

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2
from sitl_process import free_port

from autopilot.shells.mavlink_endpoint import UDP_PARTNER_TIMEOUT_S, LinkConfig, MavlinkEndpoint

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


def test_udp_partner_is_the_first_valid_sender_and_a_later_one_does_not_take_a_live_link():
    """PX4's UDP partner: a GCS that sends from another port than the configured one gets
    everything from then on, and a valid frame from a third socket (a PARAM_REQUEST_LIST flood)
    does not move the link there while the partner speaks (it did: the flood got the GCS's
    parameter list); after UDP_PARTNER_TIMEOUT_S of the partner's silence it does."""
    gcs_port = free_port()
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", gcs_port))], sysid=7)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        partner, flooder = socks
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.5)
        tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        vehicle = ep.local_address(0)
        partner.sendto(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(tx), vehicle)
        assert len(_wait(ep, 1)) == 1
        flooder.sendto(M.MAVLink_param_request_list_message(7, 1).pack(tx), vehicle)
        assert len(_wait(ep, 1)) == 1
        ep.send(None, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        msg = M.MAVLink(None).parse_buffer(partner.recvfrom(1024)[0])[0]
        assert msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 7
        try:
            flooder.recvfrom(1024)
            raise AssertionError("the later sender took the link")
        except TimeoutError:
            pass
        # The partner silent past the timeout (the wall clock moved on, no simulation time given).
        ep._udp_heard[0] = (time.monotonic() - UDP_PARTNER_TIMEOUT_S - 0.1, None)
        flooder.sendto(M.MAVLink_param_request_list_message(7, 1).pack(tx), vehicle)
        assert len(_wait(ep, 1)) == 1
        ep.send(None, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        assert M.MAVLink(None).parse_buffer(flooder.recvfrom(1024)[0])[0].get_type() == "HEARTBEAT"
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


def test_signed_frames_carry_the_wall_clock_so_a_gcs_joining_later_accepts_them():
    """Signing timestamps follow the clock (10 us since 2015, as PX4's): pymavlink only counts its
    own up by one a frame sent, which falls behind the wall clock (a vehicle at 5x sends ~0.01 s
    of timestamp a second); after a minute a GCS opening a new stream refused every frame as more
    than a minute old (a SITL up for 70 s: 9,099 BAD_DATA, no HEARTBEAT). Here the endpoint's
    timestamps are set two minutes back, the state that drift leaves them in: the next poll
    moves them up to the clock, and a fresh signed GCS takes the next heartbeat."""
    import hashlib
    key = hashlib.sha256(b"the clock test").digest()
    gcs_port = free_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(2.0)
    ep = MavlinkEndpoint([LinkConfig("gcs", "udp", ("127.0.0.1", gcs_port))], sysid=7, signing_key=key)
    try:
        now = int((time.time() - 1420070400) * 1e5)
        for _i, mav in ep._all_mavs():
            mav.signing.timestamp = now - 120 * 100_000  # two minutes behind the clock
        time.sleep(1.1)  # the endpoint refreshes at most once a second
        ep.poll()
        ep.send(None, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        data, _addr = gcs.recvfrom(1024)
        rx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        rx.signing.secret_key = key
        rx.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        rx.signing.allow_unsigned_callback = lambda *_: False
        rx.robust_parsing = True
        (msg,) = rx.parse_buffer(data)
        assert msg.get_type() == "HEARTBEAT", msg
        assert rx.signing.goodsig_count == 1 and rx.signing.badsig_count == 0
    finally:
        ep.close()
        gcs.close()
