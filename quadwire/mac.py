"""Message authentication of the bus: SipHash-2-4 tags under a per-run 128-bit key.

Every message the two processes exchange carries an 8-byte tag in its header
(`quadwire.wire`, field OFF_TAG): SipHash-2-4 (Aumasson and Bernstein, 2012; 2 compression
rounds, 4 finalisation rounds, 64-bit output) under the run key, over the whole message with
the tag field read as zeros, stored little-endian. A receiver that has the key recomputes it
before anything acts on the message; a message with another tag (forged, changed, signed
under another run's key, or not signed) is dropped, counted and reported once
(`wire.BadMessages`, reason "tag").

The key is 16 random bytes the launcher makes for each `sitl up` (`quadwire.transport`
`write_bus_key`); k0 and k1 are its two little-endian 64-bit halves, held as a uint64 array
of two words (`BusKey.words`). A process given no key holds an empty array: it signs nothing
(tags stay zero) and checks nothing, and its shell says once that the bus is unauthenticated.

Why SipHash: a keyed PRF made for short messages. In numba it costs ~0.1 us over the ~100
bytes of a SAMPLE, so the shells' compiled 1 kHz cycles verify and sign inside the compiled
call (`quadwire.step_sync.header_sync`, `sitl.cycle.command_cycle`,
`autopilot.shells.fc_shell._answer_cycle`); Python paths call the same compiled functions.
Pure: no zenoh, no clock, no I/O.
"""
from __future__ import annotations

import numba
import numpy as np

from quadwire import wire

KEY_SIZE = 16
"""Bytes of a run key (128 bits)."""
NO_KEY = np.zeros(0, dtype=np.uint64)
"""The key words of an unauthenticated process: nothing signed, nothing checked."""


@numba.njit(cache=True, inline="always")
def _rotl(x, b):
    return (x << np.uint64(b)) | (x >> np.uint64(64 - b))


@numba.njit(cache=True, inline="always")
def _sipround(v0, v1, v2, v3):
    v0 = v0 + v1
    v1 = _rotl(v1, 13)
    v1 = v1 ^ v0
    v0 = _rotl(v0, 32)
    v2 = v2 + v3
    v3 = _rotl(v3, 16)
    v3 = v3 ^ v2
    v0 = v0 + v3
    v3 = _rotl(v3, 21)
    v3 = v3 ^ v0
    v2 = v2 + v1
    v1 = _rotl(v1, 17)
    v1 = v1 ^ v2
    v2 = _rotl(v2, 32)
    return v0, v1, v2, v3


@numba.njit(cache=True)
def siphash24(k0, k1, data, n, skip_word):
    """SipHash-2-4 of the first `n` bytes of `data` (uint8 array) under key (k0, k1) (uint64),
    the 8-byte word number `skip_word` read as zeros (-1: none). Returns a uint64."""
    v0 = k0 ^ np.uint64(0x736F6D6570736575)
    v1 = k1 ^ np.uint64(0x646F72616E646F6D)
    v2 = k0 ^ np.uint64(0x6C7967656E657261)
    v3 = k1 ^ np.uint64(0x7465646279746573)
    n_words = n // 8
    for w in range(n_words):
        m = np.uint64(0)
        if w != skip_word:
            base = 8 * w
            for j in range(8):
                m |= np.uint64(data[base + j]) << np.uint64(8 * j)
        v3 ^= m
        v0, v1, v2, v3 = _sipround(v0, v1, v2, v3)
        v0, v1, v2, v3 = _sipround(v0, v1, v2, v3)
        v0 ^= m
    b = np.uint64(n & 0xFF) << np.uint64(56)
    for j in range(n - 8 * n_words):
        b |= np.uint64(data[8 * n_words + j]) << np.uint64(8 * j)
    v3 ^= b
    v0, v1, v2, v3 = _sipround(v0, v1, v2, v3)
    v0, v1, v2, v3 = _sipround(v0, v1, v2, v3)
    v0 ^= b
    v2 ^= np.uint64(0xFF)
    for _ in range(4):
        v0, v1, v2, v3 = _sipround(v0, v1, v2, v3)
    return v0 ^ v1 ^ v2 ^ v3


_TAG_WORD = wire.OFF_TAG // 8
assert wire.OFF_TAG % 8 == 0 and wire.SIZE_TAG == 8


@numba.njit(cache=True)
def tag_of(msg, key):
    """The tag of message `msg` (uint8 array, at least a header long) under `key` (two uint64
    words): SipHash-2-4 over the message, its tag field read as zeros."""
    return siphash24(key[0], key[1], msg, len(msg), _TAG_WORD)


@numba.njit(cache=True)
def stored_tag(msg):
    """The tag a message carries (u64 at OFF_TAG, little-endian)."""
    t = np.uint64(0)
    for j in range(wire.SIZE_TAG):
        t |= np.uint64(msg[wire.OFF_TAG + j]) << np.uint64(8 * j)
    return t


@numba.njit(cache=True)
def sign(msg, key):
    """Write the tag of `msg` (uint8 array, writable) under `key` into its tag field; with no
    key (an empty array) nothing is written."""
    if len(key) < 2 or len(msg) < wire.HEADER_SIZE:
        return
    t = tag_of(msg, key)
    for j in range(wire.SIZE_TAG):
        msg[wire.OFF_TAG + j] = np.uint8((t >> np.uint64(8 * j)) & np.uint64(0xFF))


@numba.njit(cache=True)
def tag_ok(msg, key):
    """Whether `msg` (uint8 array) carries its tag under `key`; always True with no key (an
    empty array), never for a message shorter than a header."""
    if len(key) < 2:
        return True
    if len(msg) < wire.HEADER_SIZE:
        return False
    return stored_tag(msg) == tag_of(msg, key)


@numba.njit(cache=True)
def tag_ok_bytes(buf, key):
    """`tag_ok` of a `bytes` message (for the shells' Python paths)."""
    return tag_ok(np.frombuffer(buf, np.uint8), key)


def key_words(key: bytes | None) -> np.ndarray:
    """The uint64 words (k0, k1) of a 16-byte key; NO_KEY for None."""
    if key is None:
        return NO_KEY.copy()
    if len(key) != KEY_SIZE:
        raise ValueError(f"a bus key has {KEY_SIZE} bytes, not {len(key)}")
    return np.frombuffer(key, dtype="<u8").astype(np.uint64)


class BusKey:
    """A process's run key and the signing / checking of `bytes` messages with it.

    Parameters
    ----------
    key : bytes or None
        The 16-byte run key; None: unauthenticated (sign nothing, accept every tag).
    """

    def __init__(self, key: bytes | None = None):
        self.words = key_words(key)
        """uint64[2] (k0, k1), or empty: what the compiled cycles take."""

    @property
    def authenticated(self) -> bool:
        return len(self.words) == 2

    def sign(self, msg: bytes) -> bytes:
        """`msg` with its tag set (unchanged without a key)."""
        if not self.authenticated:
            return msg
        b = bytearray(msg)
        sign(np.frombuffer(b, np.uint8), self.words)
        return bytes(b)

    def sign_in_place(self, msg: bytearray) -> None:
        sign(np.frombuffer(msg, np.uint8), self.words)

    def check(self, msg) -> bool:
        """Whether `msg` (bytes) carries its tag (always True without a key)."""
        return not self.authenticated or bool(tag_ok_bytes(msg, self.words))
