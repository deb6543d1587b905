"""MAVLink 2 signing (issue 13, break 4) against the real one-process SITL: the key from a file
(`--signing-key`) or set over the link (SETUP_SIGNING); pymavlink's signing on the client side.
With signing on, an unsigned or badly signed COMMAND_LONG is refused (no COMMAND_ACK, counted)
and a validly signed one is answered."""
from __future__ import annotations

import hashlib
import os
import time

from sitl_process import GroundStation, M, standalone

KEY = hashlib.sha256(b"quadpilot test passphrase").digest()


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


def test_signing_key_from_a_file_refuses_unsigned_and_badly_signed_commands(tmp_path):
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    os.chmod(key_file, 0o600)
    with standalone("--signing-key", str(key_file), speed=5.0) as (proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            _sign(gcs, KEY)
            hb = gcs.connect(60)
            assert gcs.mav.signing.goodsig_count > 0  # the vehicle signs what it sends
            assert hb.autopilot == M.MAV_AUTOPILOT_PX4
            assert _acked(gcs)                        # signed with the key: answered
            _sign(gcs, None)
            assert not _acked(gcs)                    # unsigned: refused
            _sign(gcs, hashlib.sha256(b"wrong").digest(), link_id=2)
            assert not _acked(gcs)                    # badly signed: refused
            _sign(gcs, KEY, link_id=3)
            assert _acked(gcs)
        finally:
            gcs.close()


def test_setup_signing_over_the_link_turns_it_on_and_an_all_zero_key_off():
    with standalone(speed=5.0) as (proc, gcs_port, _api):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect(60)
            assert _acked(gcs)  # signing off: unsigned is fine
            ts = int((time.time() - 1420070400) * 1e5)
            gcs.mav.setup_signing_send(1, 1, KEY, ts)
            time.sleep(0.5)
            assert not _acked(gcs)  # now on: unsigned refused
            _sign(gcs, KEY)
            assert _acked(gcs)
            gcs.mav.setup_signing_send(1, 1, bytes(32), 0)  # signed, all-zero key: off
            time.sleep(0.5)
            _sign(gcs, None)
            assert _acked(gcs)
        finally:
            gcs.close()
