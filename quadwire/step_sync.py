"""Step-counter matching of the lockstep contract: the one rule both processes follow.

Every SAMPLE and COMMAND carries the run id of the plant run and a step counter k
(`quadwire.wire`, header fields OFF_RUN and OFF_K). A receiver that expects step `expected`
of run `run_id` classifies what arrives:

==========  ==========================  ==================================================
result      when                        what the receiver does
==========  ==========================  ==================================================
BAD_TAG     the tag is not the          drops it (counted, reported): checked first, before
            message's under the key     anything else is read (`quadwire.mac`)
FOREIGN     another run, or no run yet  drops it (counted)
            (run_id 0)
STALE       k < expected - 1            drops it (counted)
REPEAT      k == expected - 1           controller: sends the answer to k again (the plant
                                        retransmitted); plant: drops it
FUTURE      k > expected + WINDOW       drops it (counted, reported): a step that far ahead
                                        is not a lost message but a forged or broken one;
                                        jumping to it would freeze the receiver
>= 0        expected <= k <= expected   the message to act on; the value is k - expected,
            + WINDOW                    the steps skipped (0: EXPECTED; more: a jump ahead,
                                        counted as missing)
==========  ==========================  ==================================================

`header_sync` / `message_sync` check the authentication tag under the receiver's key first
(no key: not checked) and also check what a message to act on carries: every float64 of
its payload finite and within +-VALUE_LIMIT (SI units), else INVALID (dropped, counted,
reported). These checks are the trust boundary of the 1 kHz keys: whatever publishes on the
bus, a NaN, an absurd value or a step far ahead never reaches a controller or the plant.

`classify` is compiled (numba) and called by the compiled cycles of both shells
(`sitl.cycle.command_cycle`, `autopilot.shells.fc_shell._accept_sample`) through `header_sync`;
the shells' Python paths call `message_sync`, the same rule on a `bytes` message (the same
function body: `classify.py_func`). Pure: no zenoh, no clock.

STATUS messages follow a looser rule of the same kind (`status_fresh`): one of the receiver's
run acts only if its step is no older than the newest status taken from that sender and
within STATUS_WINDOW steps of the receiver's own step, so a status recorded once (a
THRUST_CUT, a DONE) and replayed later, signed or not, is refused.
"""
from __future__ import annotations

import numba
import numpy as np

from quadwire import mac, wire

NOT_THIS_TYPE = -4
"""`header_sync` / `message_sync`: not a message of the awaited type (version, type or size
differ): not a step at all, for the shell's other handlers."""
FOREIGN = -3
"""Of another run than `run_id`, or `run_id` is 0 (no run accepted yet)."""
STALE = -2
"""Older than the step before the expected one."""
REPEAT = -1
"""The step before the expected one: the one just answered, again."""
EXPECTED = 0
"""The expected step; a result > EXPECTED is a jump ahead by that many steps."""

INVALID = -5
"""A message to act on whose payload holds a value that is not finite or beyond VALUE_LIMIT."""
FUTURE = -6
"""More than WINDOW steps ahead of the expected one."""
BAD_TAG = -7
"""A message of the awaited type whose authentication tag is not its tag under the key."""

WINDOW = 20
"""Most steps a message may be ahead of the expected one (20 ms at 1 kHz; lockstep never
jumps, real time loses a few samples at most): a forged step inside the window can cost its
receiver at most that many steps (the plant holds the last command for 100 ms). After a longer
loss, the receiver resynchronises only on RESYNC_AFTER consecutive steps beyond the window
(what a live plant sends; a scattered forgery never is)."""
RESYNC_AFTER = 10
"""Consecutive FUTURE messages (k, k+1, ...) after which a receiver accepts the new step."""
VALUE_LIMIT = 1e6
"""Largest magnitude of a SAMPLE's or COMMAND's float (s, rad, m, m/s, N, N m): far beyond a
flight (the plant's divergence bounds are far below), so only a forged or broken message hits it."""

STATUS_WINDOW = 2000
"""Most steps a STATUS's step may differ from the receiver's (2 s at 1 kHz): statuses go out
every 0.5 s and the two processes' steps differ by the samples in flight, or, after one of
them stalled, by the steps it missed (a 0.3 s stall: ~300)."""


def status_fresh(k: int, own_k: int, newest_k: int) -> bool:
    """Whether a STATUS of step `k` (of the receiver's run) is fresh: not older than `newest_k`,
    the step of the newest status taken from its sender (-1: none yet), and within
    STATUS_WINDOW steps of `own_k`, the receiver's step."""
    return k >= newest_k and abs(k - own_k) <= STATUS_WINDOW


NAMES = {NOT_THIS_TYPE: "not this type", FOREIGN: "foreign", STALE: "stale", REPEAT: "repeat",
         EXPECTED: "expected", INVALID: "invalid values", FUTURE: "too far ahead",
         BAD_TAG: "bad tag"}


@numba.njit(cache=True)
def classify(run, k, run_id, expected):
    """FOREIGN, STALE, REPEAT, or k - expected (>= EXPECTED) for step k of run `run`, when
    step `expected` of run `run_id` is awaited (see the module docstring).

    Parameters
    ----------
    run, k : int
        The message's run id (u32) and step counter (u64, below 2**63).
    run_id : int
        The run the receiver belongs to (0: none yet: everything is FOREIGN).
    expected : int
        The step the receiver awaits (>= 0).
    """
    if run_id == 0 or run != run_id:
        return FOREIGN
    if k >= expected:
        if k - expected > WINDOW:
            return FUTURE
        return k - expected
    if k == expected - 1:
        return REPEAT
    return STALE


classify_py = classify.py_func
"""`classify` as plain Python (the same body): for Python callers, which would pay numba's
dispatch (~0.3 us) on every call of the compiled one."""


COMPILED_FOR_WIRE_VERSION = 8
"""The wire version this file's compiled functions were last edited for. numba freezes
`wire.WIRE_VERSION` into their machine code and keys its on-disk cache on this file's
modification time only, so a version bump in `quadwire/wire.py` alone leaves a cache that
refuses every message of the new version (a lockstep flight then hangs at step 0): bump this
constant with it (tests/quadwire/test_wire.py checks they agree), which edits this file."""


@numba.njit(cache=True)
def header_sync(msg, msg_type, size, run_id, expected, key):
    """`classify` of a message in place (uint8 array), or NOT_THIS_TYPE if it is not a
    `msg_type` message of `size` bytes of this wire version, BAD_TAG if its tag is not its
    tag under `key` (uint64[2]; empty: not checked), or INVALID if it is one to act on with a
    payload value not finite or beyond VALUE_LIMIT. For compiled callers; little-endian
    host, as the wire."""
    if len(msg) != size or msg[wire.OFF_VERSION] != wire.WIRE_VERSION or msg[wire.OFF_TYPE] != msg_type:
        return NOT_THIS_TYPE
    if not mac.tag_ok(msg, key):
        return BAD_TAG
    run = np.int64(msg[wire.OFF_RUN:wire.OFF_RUN + wire.SIZE_RUN].view(np.uint32)[0])
    k = np.int64(msg[wire.OFF_K:wire.OFF_K + wire.SIZE_K].view(np.uint64)[0])
    sync = classify(run, k, run_id, expected)
    if sync >= EXPECTED:
        values = msg[wire.OFF_PAYLOAD:size].view(np.float64)
        for i in range(len(values)):
            if not abs(values[i]) <= VALUE_LIMIT:  # NaN fails too
                return INVALID
    return sync


_RUN_K = wire.HEADER_RUN_K.unpack_from
_tag_ok_bytes = mac.tag_ok_bytes


def message_sync(buf, msg_type: int, size: int, run_id: int, expected: int, key=mac.NO_KEY) -> int:
    """`header_sync` of a `bytes` message, in Python (the shells' non-compiled paths); the tag
    is checked by the compiled `mac.tag_ok_bytes` (~0.4 us with the call)."""
    if len(buf) != size or buf[wire.OFF_TYPE] != msg_type or buf[wire.OFF_VERSION] != wire.WIRE_VERSION:
        return NOT_THIS_TYPE
    if len(key) and not _tag_ok_bytes(buf, key):
        return BAD_TAG
    run, k = _RUN_K(buf, wire.OFF_RUN)
    sync = classify_py(run, k, run_id, expected)
    if sync >= EXPECTED:
        for v in memoryview(buf)[wire.OFF_PAYLOAD:].cast("d"):
            if not -VALUE_LIMIT <= v <= VALUE_LIMIT:
                return INVALID
    return sync
