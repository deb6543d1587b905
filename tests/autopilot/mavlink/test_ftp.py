"""MAVLink FTP protocol machine (autopilot.mavlink.ftp): opcodes, NAK codes, burst reads, the
parameter pack as MAVProxy decodes it, and property tests of the payload parser."""
import struct
import zlib

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from autopilot.mavlink.ftp import (
    ERR,
    MAX_DATA,
    MAX_SESSIONS,
    OP,
    SESSION_TIMEOUT_S,
    FtpServer,
    Header,
    VirtualFile,
    VirtualTree,
    build_payload,
    parse_payload,
    vehicle_tree,
)
from autopilot.mavlink.param_ftp import registry_pack
from autopilot.parameters import ParameterRegistry

DATA = bytes(range(256)) * 7 + b"tail"   # 1796 bytes: not a multiple of 239


def _server(data=DATA):
    tree = VirtualTree()
    tree.add_file("dir/file.bin", lambda q: data)
    tree.add_file("exact.bin", lambda q: bytes(MAX_DATA * 3))
    return FtpServer(tree, 1)


def _req(opcode, session=0, seq=10, offset=0, data=b"", size=None):
    return Header(seq, session, opcode, len(data) if size is None else size, 0, 0, offset, data)


def _download_burst(srv, path, session=7):
    (ack,) = srv.respond(_req(OP.OPEN_FILE_RO, session, data=path.encode()))
    assert ack.opcode == OP.ACK and ack.session == session
    size = struct.unpack("<I", ack.data)[0]
    got, off = bytearray(), 0
    while True:
        replies = srv.respond(_req(OP.BURST_READ_FILE, session, offset=off, size=MAX_DATA))
        for r in replies:
            assert r.req_opcode == OP.BURST_READ_FILE and r.session == session
            if r.opcode == OP.ACK:
                assert r.offset == len(got)
                got += r.data
        assert replies[-1].burst_complete == 1
        last = replies[-1]
        if last.opcode == OP.NAK or len(last.data) < MAX_DATA:
            break
        off = last.offset + len(last.data)
    assert srv.respond(_req(OP.TERMINATE_SESSION, session))[0].opcode == OP.ACK
    return size, bytes(got), replies


def test_burst_read_returns_the_file_and_ends_on_eof():
    srv = _server()
    size, got, _ = _download_burst(srv, "dir/file.bin")
    assert size == len(DATA) and got == DATA
    size, got, replies = _download_burst(srv, "/exact.bin?x=1")      # ends on a packet boundary
    assert got == bytes(MAX_DATA * 3) and replies[-1].opcode == OP.NAK and replies[-1].data == bytes((ERR.EOF,))


def test_read_file_honours_size_and_offset_and_says_eof():
    srv = _server()
    srv.respond(_req(OP.OPEN_FILE_RO, 3, data=b"dir/file.bin"))
    (r,) = srv.respond(_req(OP.READ_FILE, 3, offset=100, size=17))
    assert r.opcode == OP.ACK and r.data == DATA[100:117] and r.seq == 11 and r.offset == 100
    (r,) = srv.respond(_req(OP.READ_FILE, 3, offset=len(DATA), size=10))
    assert r.opcode == OP.NAK and r.data[0] == ERR.EOF
    (r,) = srv.respond(_req(OP.READ_FILE, 4, size=10))
    assert r.opcode == OP.NAK and r.data[0] == ERR.INVALID_SESSION


def test_naks_carry_the_right_error_codes():
    srv = _server()
    cases = [(_req(OP.OPEN_FILE_RO, data=b"missing"), ERR.FILE_NOT_FOUND),
             (_req(OP.LIST_DIRECTORY, data=b"nodir"), ERR.FILE_NOT_FOUND),
             (_req(OP.TERMINATE_SESSION, 9), ERR.INVALID_SESSION),
             (_req(OP.BURST_READ_FILE, 9), ERR.INVALID_SESSION),
             (_req(OP.CREATE_FILE, data=b"x"), ERR.FILE_PROTECTED),
             (_req(OP.WRITE_FILE, data=b"x"), ERR.INVALID_SESSION),
             (_req(OP.OPEN_FILE_WO, data=b"dir/file.bin"), ERR.FILE_PROTECTED),
             (_req(OP.TRUNCATE_FILE, data=b"dir/file.bin"), ERR.FILE_PROTECTED),
             (_req(OP.REMOVE_FILE, data=b"dir/file.bin"), ERR.FILE_PROTECTED),
             (_req(OP.RENAME, data=b"a\0b"), ERR.FILE_PROTECTED),
             (_req(16, data=b"/"), ERR.UNKNOWN_COMMAND),              # ListDirectoryWithTime
             (_req(99), ERR.UNKNOWN_COMMAND),
             (_req(OP.READ_FILE, size=240), ERR.INVALID_DATA_SIZE)]
    for req, err in cases:
        (r,) = srv.respond(req)
        assert r.opcode == OP.NAK and r.req_opcode == req.opcode and r.data == bytes((err,)), (req, r)


def test_sessions_are_limited_and_reset():
    srv = _server()
    for s in range(MAX_SESSIONS):
        assert srv.respond(_req(OP.OPEN_FILE_RO, s, data=b"dir/file.bin"))[0].opcode == OP.ACK
    (r,) = srv.respond(_req(OP.OPEN_FILE_RO, 200, data=b"dir/file.bin"))
    assert r.opcode == OP.NAK and r.data[0] == ERR.NO_SESSIONS_AVAILABLE
    assert srv.respond(_req(OP.OPEN_FILE_RO, 0, data=b"dir/file.bin"))[0].opcode == OP.ACK  # a retry
    assert srv.respond(_req(OP.RESET_SESSIONS))[0].opcode == OP.ACK and not srv.sessions


def test_list_directory_and_crc():
    srv = _server()
    (r,) = srv.respond(_req(OP.LIST_DIRECTORY, data=b"/"))
    assert r.opcode == OP.ACK and r.data.split(b"\0")[:-1] == [b"Ddir", b"Fexact.bin\t717"]
    (r,) = srv.respond(_req(OP.LIST_DIRECTORY, data=b"dir"))
    assert r.data == b"Ffile.bin\t1796\0"
    (r,) = srv.respond(_req(OP.LIST_DIRECTORY, offset=1, data=b"dir"))
    assert r.opcode == OP.NAK and r.data[0] == ERR.EOF
    (r,) = srv.respond(_req(OP.CALC_FILE_CRC32, data=b"dir/file.bin"))
    assert struct.unpack("<I", r.data)[0] == zlib.crc32(DATA)


def test_param_pack_decodes_with_mavproxy():
    from MAVProxy.modules.lib import param_ftp
    reg = ParameterRegistry(overrides={"QP_CTRL": 1, "MPC_XY_CRUISE": 3.5})
    for defaults in (False, True):
        pdata = param_ftp.ftp_param_decode(registry_pack(reg, f"withdefaults={int(defaults)}"))
        got = {n.decode(): v for n, v, _t in pdata.params}
        assert list(got) == list(reg.names)
        assert got["QP_CTRL"] == 1 and abs(got["MPC_XY_CRUISE"] - 3.5) < 1e-6
        if defaults:
            d = {n.decode(): v for n, v, _t in pdata.defaults}
            assert d["QP_CTRL"] == reg.spec("QP_CTRL").default


def test_vehicle_tree_serves_param_pck_through_messages():
    srv = FtpServer(vehicle_tree(ParameterRegistry()), 1)
    tx = M.MAVLink(None, 255, 190)
    rx = M.MAVLink(None, 1, 1)
    payload = build_payload(_req(OP.OPEN_FILE_RO, 42, data=b"@PARAM/param.pck?withdefaults=1"))
    msg = rx.parse_buffer(M.MAVLink_file_transfer_protocol_message(0, 1, 1, payload).pack(tx))[0]
    (reply,) = srv.handle(msg)
    assert (reply.target_system, reply.target_component) == (255, 190)
    h = parse_payload(reply.payload)
    assert h.opcode == OP.ACK and h.session == 42 and struct.unpack("<I", h.data)[0] > 100


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=260))
def test_any_payload_gets_at_most_a_bounded_answer(raw):
    srv = _server()
    h = parse_payload(raw)
    assert len(h.data) <= MAX_DATA
    replies = srv.respond(h)
    assert replies
    for r in replies:
        assert r.opcode in (OP.ACK, OP.NAK) and r.req_opcode == h.opcode and r.session == h.session
        assert len(build_payload(r)) == 12 + MAX_DATA and len(r.data) <= MAX_DATA


@given(st.integers(0, 0xFFFF), st.integers(0, 255), st.integers(0, 255), st.integers(0, MAX_DATA),
       st.integers(0, 0xFFFFFFFF), st.binary(max_size=MAX_DATA))
def test_payload_roundtrip(seq, session, opcode, size, offset, data):
    data = data[:size]
    h = Header(seq, session, opcode, len(data), 0, 0, offset, data)
    assert parse_payload(build_payload(h)) == h


@given(st.binary(min_size=0, max_size=3000), st.integers(1, MAX_DATA))
def test_burst_reassembles_any_file(data, packet):
    tree = VirtualTree()
    tree.add_file("f", lambda q: VirtualFile.of_bytes(data))
    srv = FtpServer(tree, 1)
    srv.respond(_req(OP.OPEN_FILE_RO, 1, data=b"f"))
    got, off = bytearray(), 0
    for _ in range(100):
        replies = srv.respond(_req(OP.BURST_READ_FILE, 1, offset=off, size=packet))
        got += b"".join(r.data for r in replies if r.opcode == OP.ACK)
        last = replies[-1]
        if last.opcode == OP.NAK or len(last.data) < packet:
            break
        off = len(got)
    assert bytes(got) == data


def test_vehicle_tree_lists_and_serves_logs():
    class Store:
        def entries(self):
            from autopilot.mavlink.log_transfer import LogEntry
            return [LogEntry(0, "a.ulg", len(DATA), 0)]

        def read(self, log_id, offset, n):
            return DATA[offset:offset + n]
    srv = FtpServer(vehicle_tree(ParameterRegistry(), Store()), 1)
    (r,) = srv.respond(_req(OP.LIST_DIRECTORY, data=b"/"))
    assert r.data.split(b"\0")[:-1] == [b"D@PARAM", b"Detc", b"Dlog"]   # etc/extras: the component metadata
    (r,) = srv.respond(_req(OP.LIST_DIRECTORY, data=b"etc/extras"))
    assert [e.split(b"\t")[0] for e in r.data.split(b"\0")[:-1]] == [b"Fcomponent_general.json", b"Fall_events.json"]
    (r,) = srv.respond(_req(OP.LIST_DIRECTORY, data=b"log"))
    assert r.data == b"Fa.ulg\t1796\0"
    size, got, _ = _download_burst(srv, "log/a.ulg")
    assert got == DATA


def _msg(h: Header):
    return M.MAVLink_file_transfer_protocol_message(0, 1, 1, build_payload(h))


def _parsed(replies):
    return [parse_payload(m.payload) for m in replies if m.get_type() == "FILE_TRANSFER_PROTOCOL"]


def test_idle_sessions_close_after_30_s_on_both_clocks():
    """PX4's MavlinkFTP::send: 30 s without a request closes every open session; an upload left
    open is dropped (nothing set, a STATUSTEXT says so) and its session NAKed InvalidSession
    after. As every link to the outside, only when 30 s passed on the simulation AND the wall
    clock: 31 s on one of them alone keeps the session; any request keeps them all."""
    reg = ParameterRegistry()
    srv = FtpServer(vehicle_tree(reg), 1)
    upload = _req(OP.CREATE_FILE, 3, data=b"@PARAM/param.pck\0")
    assert _parsed(srv.handle(_msg(upload), 0, 100.0, 5000.0))[0].opcode == OP.ACK
    assert _parsed(srv.handle(_msg(_req(OP.OPEN_FILE_RO, 1, seq=12, data=b"@PARAM/param.pck")), 0,
                              100.0, 5000.0))[0].opcode == OP.ACK
    assert SESSION_TIMEOUT_S == 30.0 and srv.busy
    assert srv.poll(131.0, 5029.0) == [] and set(srv.sessions) == {1, 3}    # sim past, wall not
    assert srv.poll(129.0, 5031.0) == [] and set(srv.sessions) == {1, 3}    # wall past, sim not
    srv.handle(_msg(_req(OP.LIST_DIRECTORY, 0, seq=14, data=b"@PARAM")), 0, 120.0, 5020.0)   # activity
    assert srv.poll(149.0, 5049.0) == [] and set(srv.sessions) == {1, 3}    # 29 s since it
    out = srv.poll(150.5, 5050.5)
    assert not srv.sessions and srv.sessions_timed_out == 2 and not srv.busy
    assert [(link, m.get_type(), m.severity) for link, m in out] == [(None, "STATUSTEXT", M.MAV_SEVERITY_WARNING)]
    assert out[0][1].text == "FTP: idle 30 s, upload dropped, nothing set"
    late = _parsed(srv.handle(_msg(_req(OP.WRITE_FILE, 3, seq=16, data=b"\x1b\x67")), 0, 151.0, 5051.0))
    assert (late[0].opcode, late[0].data[0]) == (OP.NAK, ERR.INVALID_SESSION)
    assert srv.uploads_done == 0 and srv.uploads_refused == 0
    # without times (`respond`, tools and tests), nothing times out
    srv2 = FtpServer(vehicle_tree(reg), 1)
    srv2.respond(_req(OP.OPEN_FILE_RO, 2, data=b"@PARAM/param.pck"))
    assert srv2.poll(1e6, 1e6) == [] and set(srv2.sessions) == {2}
