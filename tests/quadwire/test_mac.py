"""Message authentication (`quadwire.mac`): SipHash-2-4 against the reference vectors, tags
in the header (`wire.OFF_TAG`), every change or another key refused, and the compiled checks
of the 1 kHz paths (`step_sync.header_sync` BAD_TAG)."""
import os
import stat

import numpy as np
import pytest

from quadwire import mac, step_sync, transport, wire

KEY = bytes(range(16))


def test_siphash24_reference_vectors():
    # Aumasson & Bernstein's reference: key 00..0f, message 00..(n-1).
    w = mac.key_words(KEY)
    data = np.arange(64, dtype=np.uint8)
    assert mac.siphash24(w[0], w[1], data, 0, -1) == 0x726FDB47DD0E0E31
    assert mac.siphash24(w[0], w[1], data, 15, -1) == 0xA129CA6149BE45E5
    assert mac.siphash24(w[0], w[1], data, 63, -1) == 0x958A324CEB064572


def test_a_signed_message_checks_and_any_change_or_other_key_does_not():
    key = mac.BusKey(KEY)
    msg = key.sign(wire.encode_sample(5, 7, np.arange(wire.N_SENSOR, dtype=float)))
    assert len(msg) == wire.SAMPLE_SIZE and msg[wire.OFF_TAG:wire.OFF_PAYLOAD] != bytes(8)
    assert key.check(msg)
    assert wire.decode_sample(msg)[:2] == (5, 7)  # decoders ignore the tag
    assert not mac.BusKey(os.urandom(16)).check(msg)  # another run's key
    assert not key.check(wire.encode_sample(5, 7, np.arange(wire.N_SENSOR, dtype=float)))  # unsigned
    for i in range(len(msg)):
        b = bytearray(msg)
        b[i] ^= 0x01
        assert not key.check(bytes(b)), i
    assert mac.BusKey(None).check(msg) and mac.BusKey(None).sign(b"abc") == b"abc"  # no key: no check


def test_header_sync_checks_the_tag_before_anything_else():
    key = mac.BusKey(KEY)
    good = key.sign(wire.encode_command(9, 42, np.zeros(wire.N_COMMAND)))
    forged = mac.BusKey(os.urandom(16)).sign(wire.encode_command(9, 42, np.zeros(wire.N_COMMAND)))
    for buf, want in ((good, step_sync.EXPECTED), (forged, step_sync.BAD_TAG)):
        u8 = np.frombuffer(buf, np.uint8)
        assert step_sync.header_sync(u8, wire.MsgType.COMMAND, wire.COMMAND_SIZE, 9, 42, key.words) == want
        assert step_sync.message_sync(buf, wire.MsgType.COMMAND, wire.COMMAND_SIZE, 9, 42, key.words) == want
    assert step_sync.message_sync(forged, wire.MsgType.COMMAND, wire.COMMAND_SIZE, 9, 42) == step_sync.EXPECTED


def test_key_file_is_private_and_read_back(tmp_path):
    key, path = transport.write_bus_key(str(tmp_path / "run"))
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(tmp_path / "run").st_mode) == 0o700
    assert transport.read_bus_key(path) == key and len(key) == 16
    os.chmod(path, 0o644)
    with pytest.raises(ValueError, match="private"):
        transport.read_bus_key(path)
