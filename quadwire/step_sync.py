"""Step-counter matching of the lockstep contract: the one rule both processes follow.

Every SAMPLE and COMMAND carries the run id of the plant run and a step counter k
(`quadwire.wire`, header fields OFF_RUN and OFF_K). A receiver that expects step `expected`
of run `run_id` classifies what arrives:

==========  ==========================  ==================================================
result      when                        what the receiver does
==========  ==========================  ==================================================
FOREIGN     another run, or no run yet  drops it (counted)
            (run_id 0)
STALE       k < expected - 1            drops it (counted)
REPEAT      k == expected - 1           controller: sends the answer to k again (the plant
                                        retransmitted); plant: drops it
>= 0        k >= expected               the message to act on; the value is k - expected,
                                        the steps skipped (0: EXPECTED; more: a jump ahead,
                                        counted as missing)
==========  ==========================  ==================================================

`classify` is compiled (numba) and called by the compiled cycles of both shells
(`sitl.cycle.command_cycle`, `autopilot.fc_process._accept_sample`) through `header_sync`;
the shells' Python paths call `message_sync`, the same rule on a `bytes` message (the same
function body: `classify.py_func`). Pure: no zenoh, no clock.
"""
from __future__ import annotations

import numba
import numpy as np

from quadwire import wire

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

NAMES = {NOT_THIS_TYPE: "not this type", FOREIGN: "foreign", STALE: "stale", REPEAT: "repeat",
         EXPECTED: "expected"}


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
        return k - expected
    if k == expected - 1:
        return REPEAT
    return STALE


classify_py = classify.py_func
"""`classify` as plain Python (the same body): for Python callers, which would pay numba's
dispatch (~0.3 us) on every call of the compiled one."""


@numba.njit(cache=True)
def header_sync(msg, msg_type, size, run_id, expected):
    """`classify` of a message in place (uint8 array), or NOT_THIS_TYPE if it is not a
    `msg_type` message of `size` bytes of this wire version. For compiled callers;
    little-endian host, as the wire."""
    if len(msg) != size or msg[wire.OFF_VERSION] != wire.WIRE_VERSION or msg[wire.OFF_TYPE] != msg_type:
        return NOT_THIS_TYPE
    run = np.int64(msg[wire.OFF_RUN:wire.OFF_RUN + wire.SIZE_RUN].view(np.uint32)[0])
    k = np.int64(msg[wire.OFF_K:wire.OFF_K + wire.SIZE_K].view(np.uint64)[0])
    return classify(run, k, run_id, expected)


_RUN_K = wire.HEADER_RUN_K.unpack_from


def message_sync(buf, msg_type: int, size: int, run_id: int, expected: int) -> int:
    """`header_sync` of a `bytes` message, in Python (the shells' non-compiled paths)."""
    if len(buf) != size or buf[wire.OFF_TYPE] != msg_type or buf[wire.OFF_VERSION] != wire.WIRE_VERSION:
        return NOT_THIS_TYPE
    run, k = _RUN_K(buf, wire.OFF_RUN)
    return classify_py(run, k, run_id, expected)
