"""MAVLink 2 signing (issue 13, break 4) against the real one-process SITL: the key from a file
(`--signing-key`) or set over the link (SETUP_SIGNING); pymavlink's signing on the client side.
With signing on, an unsigned or badly signed COMMAND_LONG is refused (no COMMAND_ACK, counted)
and a validly signed one is answered.

The tests that only send on a vehicle keyed from a file (never changing its key) share one
(`keyed_sitl`, with a TCP link too; the three run one after the other): every signed frame
carries the wall-clock timestamp, so the streams each test opens move forward from the ones
before; the key rotation and the set-up links start their own."""
from __future__ import annotations

import hashlib
import os
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2
from sitl_process import GroundStation, M, free_port, standalone

KEY = hashlib.sha256(b"quadpilot test passphrase").digest()


@pytest.fixture(scope="module")
def keyed_sitl(tmp_path_factory):
    """One SITL with signing on from a key file and a TCP link: (process, gcs_port, api_port,
    tcp_port). Its key never changes (the rotation test has its own)."""
    key_file = tmp_path_factory.mktemp("signing") / "key"
    key_file.write_text(KEY.hex())
    os.chmod(key_file, 0o600)
    port = free_port()
    with standalone("--signing-key", str(key_file), "--tcp", str(port), speed=5.0) as (proc, gcs_port, api_port):
        yield proc, gcs_port, api_port, port


def _sign(gcs: GroundStation, key: bytes | None, link_id: int = 1) -> None:
    if key is None:
        gcs.mav.signing.secret_key = None
        gcs.mav.signing.sign_outgoing = False
        return
    gcs.conn.setup_signing(key, sign_outgoing=True, link_id=link_id, allow_unsigned_callback=lambda *_: False)


def _acked(gcs: GroundStation, timeout: float = 1.5) -> bool:
    try:
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=timeout)
        return ack.result == M.MAV_RESULT_ACCEPTED
    except TimeoutError:
        return False


def _statustext(gcs: GroundStation, needle: str, timeout: float = 3.0) -> str:
    m = gcs.recv("STATUSTEXT", lambda m: needle in m.text, timeout)
    return m.text


def _setup_signing(gcs: GroundStation, key: bytes) -> None:
    gcs.mav.setup_signing_send(1, 1, key, int((time.time() - 1420070400) * 1e5))


def test_an_unsigned_setup_signing_on_a_network_link_is_refused_and_the_gcs_keeps_control():
    """Issue 24, item 4: an attacker's unsigned SETUP_SIGNING on the GCS link sets no key (the
    real GCS, unsigned, is still answered; the attacker's signed commands are not specially
    obeyed) and is answered with a STATUSTEXT."""
    with standalone(speed=5.0) as (proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            _setup_signing(gcs, KEY)
            assert "SETUP_SIGNING refused" in _statustext(gcs, "SETUP_SIGNING")
            assert _acked(gcs)  # signing still off: the unsigned GCS is served
        finally:
            gcs.close()


@pytest.mark.slow
def test_with_a_key_only_a_frame_signed_with_it_rotates_or_clears_the_key(tmp_path):
    """Issue 24, item 4: with a key from a file, an unsigned all-zero SETUP_SIGNING does not turn
    signing off; one signed with the current key rotates it, and a signed all-zero key turns
    it off (PX4: a blank key only from a signed message)."""
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    key2 = hashlib.sha256(b"the rotated key").digest()
    with standalone("--signing-key", str(key_file), speed=5.0) as (proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            _sign(gcs, KEY)
            gcs.connect()
            _sign(gcs, None)
            gcs.mav.setup_signing_send(1, 1, bytes(32), 0)  # unsigned, all-zero: refused by the parser
            time.sleep(0.3)
            assert not _acked(gcs, 1.0)  # signing still on
            _sign(gcs, KEY, link_id=2)
            assert _acked(gcs)
            _setup_signing(gcs, key2)  # signed with the current key: the key rotates
            time.sleep(0.3)
            assert not _acked(gcs, 1.0)
            _sign(gcs, key2, link_id=3)
            assert _acked(gcs)
            gcs.mav.setup_signing_send(1, 1, bytes(32), 0)  # signed all-zero: off
            time.sleep(0.3)
            _sign(gcs, None)
            assert _acked(gcs)
        finally:
            gcs.close()


@pytest.mark.slow
def test_a_secure_link_takes_an_unsigned_setup_signing_and_the_others_do_not():
    """``--signing-setup-link api`` (the channel only the owner reaches, as PX4's USB): there an
    unsigned SETUP_SIGNING turns signing on for every link; on the GCS link it is refused."""
    with standalone("--signing-setup-link", "api", speed=5.0) as (proc, gcs_port, api_port):
        gcs, api = GroundStation(gcs_port), GroundStation(api_port, sysid=245)
        try:
            gcs.connect()
            api.connect()
            _setup_signing(gcs, hashlib.sha256(b"attacker").digest())
            assert "refused" in _statustext(gcs, "SETUP_SIGNING")
            assert _acked(gcs)
            _setup_signing(api, KEY)
            time.sleep(0.3)
            assert not _acked(gcs, 1.0)  # on, with the owner's key
            _sign(gcs, KEY)
            assert _acked(gcs)
        finally:
            gcs.close()
            api.close()


def _signed_command(key: bytes, link_id: int, timestamp: int | None = None, sysid: int = 255) -> bytes:
    """A COMMAND_LONG (REQUEST_MESSAGE AUTOPILOT_VERSION) from sysid/190, signed under `key`."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
    mav.signing.timestamp = timestamp or int((time.time() - 1420070400) * 1e5)
    msg = mavlink2.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                         M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    return msg.pack(mav)


def _acks_after(gcs: GroundStation, frame: bytes, timeout: float = 1.5) -> int:
    gcs.drain()
    gcs.conn.write(frame)
    try:
        gcs.recv("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE, timeout)
        return 1
    except TimeoutError:
        return 0


def _tcp_acks(port: int, frame: bytes, timeout: float = 1.5) -> int:
    mav = mavlink2.MAVLink(None)
    with socket.create_connection(("127.0.0.1", port), 5) as s:
        s.sendall(frame)
        s.settimeout(0.2)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                data = s.recv(65536)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                    return 1
    return 0


def test_signing_key_from_a_file_refuses_unsigned_and_badly_signed_commands(keyed_sitl):
    _proc, gcs_port, _api, _tcp = keyed_sitl
    gcs = GroundStation(gcs_port)
    try:
        _sign(gcs, KEY)
        hb = gcs.connect()
        assert gcs.mav.signing.goodsig_count > 0  # the vehicle signs what it sends
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert _acked(gcs)                        # signed with the key: answered
        _sign(gcs, None)
        assert not _acked(gcs)                    # unsigned: refused
        _sign(gcs, hashlib.sha256(b"wrong").digest(), link_id=2)
        assert not _acked(gcs)                    # badly signed: refused
        _sign(gcs, KEY, link_id=3)
        gcs.drain()  # the refused tries left seconds of telemetry unread (CI: not acked in 1.5 s)
        assert _acked(gcs, timeout=5.0)           # signed with the key again: answered
    finally:
        gcs.close()


def test_a_signed_frame_replayed_on_another_link_is_refused(keyed_sitl):
    """Issue 24, item 7: one stream table for every link (PX4's, the spec's streams): the GCS's
    signed command, answered on the GCS link, is refused when replayed on the API link or a
    fresh TCP connection; a fresh frame is answered there."""
    _proc, gcs_port, api_port, port = keyed_sitl
    gcs, api = GroundStation(gcs_port), GroundStation(api_port, sysid=245)
    try:
        _sign(gcs, KEY)
        gcs.connect()
        api.connect()  # reads the vehicle's signed heartbeats without a key
        frame = _signed_command(KEY, link_id=7)
        assert _acks_after(gcs, frame, 4.0) == 1
        assert _acks_after(gcs, frame) == 0  # the same link: replay
        assert _acks_after(api, frame) == 0  # another link: still the same stream, as old
        assert _tcp_acks(port, frame) == 0
        assert _tcp_acks(port, _signed_command(KEY, link_id=7), 4.0) == 1  # a fresh one is fine
        assert _acks_after(api, _signed_command(KEY, link_id=7), 4.0) == 1
    finally:
        gcs.close()
        api.close()


def test_a_forged_frame_with_a_future_timestamp_does_not_lock_the_gcs_out(keyed_sitl):
    """A badly signed frame naming the GCS's stream with a far-future timestamp must not move that
    stream on (pymavlink's own check does, before it checks the signature)."""
    _proc, gcs_port, _api, _tcp = keyed_sitl
    gcs = GroundStation(gcs_port)
    try:
        gcs.conn.setup_signing(KEY, sign_outgoing=True, link_id=1, allow_unsigned_callback=lambda *_: False)
        gcs.connect()
        gcs.drain()  # the telemetry queued since the module's earlier tests
        assert _acked(gcs)
        future = int((time.time() - 1420070400) * 1e5) + 10**12
        gcs.conn.write(_signed_command(hashlib.sha256(b"wrong").digest(), link_id=1, timestamp=future))
        time.sleep(0.3)
        assert _acked(gcs)
    finally:
        gcs.close()


@pytest.mark.slow
def test_the_tlog_holds_no_signing_key(tmp_path):
    """Issue 24, item 5: a SETUP_SIGNING accepted (secure link) and one refused are in the .tlog
    with their keys zeroed: no file of the log folder (what LOG_REQUEST_DATA and FTP ``log/``
    serve) holds either key."""
    logs = tmp_path / "logs"
    other = hashlib.sha256(b"attacker").digest()
    with standalone("--log-dir", str(logs), "--signing-setup-link", "gcs", speed=10.0) as (proc, gcs_port, api_port):
        gcs, api = GroundStation(gcs_port), GroundStation(api_port, sysid=245)
        try:
            gcs.connect()
            api.connect()
            gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 30)
            api.drain()  # the API link's telemetry of the wait above (10x): its STATUSTEXT queued past 3 s
            _setup_signing(api, other)  # refused: the API link is not secure
            _statustext(api, "SETUP_SIGNING")
            _setup_signing(gcs, KEY)
            time.sleep(0.3)
            _sign(gcs, KEY)
            gcs.drain()  # the telemetry that came while the API link was read
            assert gcs.set_mode(4, 3).result == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and gcs.armed(m), 10)
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
            gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not gcs.armed(m), 10)
        finally:
            gcs.close()
            api.close()
    files = [p for p in logs.rglob("*") if p.is_file()]
    tlogs = [p for p in files if p.suffix == ".tlog"]
    assert tlogs
    for p in files:
        data = p.read_bytes()
        assert KEY not in data and other not in data, p
    keys = []
    log = mavutil.mavlink_connection(str(tlogs[0]))
    while (m := log.recv_match(type="SETUP_SIGNING")) is not None:
        keys.append(bytes(m.secret_key))
    assert keys == [bytes(32), bytes(32)]
