"""quadwire.step_sync alone: the step-counter rule both shells and their compiled cycles follow."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadwire import mac, step_sync, wire
from quadwire.step_sync import (
    EXPECTED,
    FOREIGN,
    FUTURE,
    INVALID,
    NOT_THIS_TYPE,
    REPEAT,
    STALE,
    VALUE_LIMIT,
    WINDOW,
    classify,
    classify_py,
)

RUN = 0xDEADBEEF
classifiers = pytest.mark.parametrize("fn", [classify, classify_py], ids=["compiled", "python"])


@classifiers
@pytest.mark.parametrize("run, k, run_id, expected, want", [
    (RUN, 10, RUN, 10, EXPECTED),            # the awaited step
    (RUN, 13, RUN, 10, 3),                   # a jump ahead: three steps skipped
    (RUN, 9, RUN, 10, REPEAT),               # the step just answered, again
    (RUN, 8, RUN, 10, STALE),                # older
    (RUN, 0, RUN, 10, STALE),
    (RUN, 0, RUN, 0, EXPECTED),              # the first step
    (RUN, 5, RUN, 0, 5),
    (RUN + 1, 10, RUN, 10, FOREIGN),         # another run
    (RUN, 10, 0, 10, FOREIGN),               # no run accepted yet
    (0, 10, 0, 10, FOREIGN),
    (2**32 - 1, 2**62, 2**32 - 1, 2**62 - 1, 1),  # the field ranges
    (RUN, 10 + WINDOW, RUN, 10, WINDOW),     # the farthest jump ahead acted on
    (RUN, 11 + WINDOW, RUN, 10, FUTURE),     # beyond: refused, not jumped to
    (RUN, 2**62, RUN, 0, FUTURE),            # the "k = 2^62" attack
])
def test_every_case(fn, run, k, run_id, expected, want):
    assert fn(run, k, run_id, expected) == want


@given(run=st.integers(0, 2**32 - 1), run_id=st.integers(0, 2**32 - 1), k=st.integers(0, 2**62),
       expected=st.integers(0, 2**62))
def test_properties(run, k, run_id, expected):
    got = classify_py(run, k, run_id, expected)
    assert got == classify(run, k, run_id, expected)  # one rule, compiled or not
    if run_id == 0 or run != run_id:
        assert got == FOREIGN
    elif k > expected + WINDOW:
        assert got == FUTURE
    elif k >= expected:
        assert got == k - expected >= EXPECTED
        assert expected + got == k  # the receiver recovers the step from the result
    else:
        assert got == (REPEAT if k == expected - 1 else STALE)


@given(k=st.integers(0, 2**40), offset=st.integers(-3, 3))
def test_a_receiver_following_the_rule_answers_each_step_once(k, offset):
    # After answering step k (expected k+1), only k+1 and later are fresh; k is a repeat.
    expected = k + 1
    got = classify_py(RUN, k + offset, RUN, expected)
    assert (got >= EXPECTED) == (offset >= 1)
    assert (got == REPEAT) == (offset == 0)


def messages(run, k):
    sample = wire.encode_sample(run, k, np.arange(wire.N_SENSOR, dtype=float))
    return {
        "sample": (sample, True),
        "short": (sample[:-1], False),
        "long": (sample + b"\0", False),
        "version": (bytes([wire.WIRE_VERSION + 1]) + sample[1:], False),
        "type": (wire.encode_command(run, k, np.zeros(wire.N_COMMAND)), False),
    }


@pytest.mark.parametrize("name", ["sample", "short", "long", "version", "type"])
def test_header_sync_and_message_sync_agree_and_check_the_header(name):
    buf, is_sample = messages(RUN, 42)[name]
    kind, size = int(wire.MsgType.SAMPLE), wire.SAMPLE_SIZE
    for expected in (0, 41, 42, 43, 44, 100):
        want = classify_py(RUN, 42, RUN, expected) if is_sample else NOT_THIS_TYPE
        assert step_sync.message_sync(buf, kind, size, RUN, expected) == want
        assert step_sync.header_sync(np.frombuffer(buf, np.uint8), kind, size, RUN, expected, mac.NO_KEY) == want
    assert step_sync.message_sync(buf, kind, size, RUN + 1, 42) == (FOREIGN if is_sample else NOT_THIS_TYPE)


@given(run=st.integers(0, 2**32 - 1), k=st.integers(0, 2**62), run_id=st.integers(0, 2**32 - 1),
       expected=st.integers(0, 2**62))
def test_header_sync_reads_run_and_k_from_their_offsets(run, k, run_id, expected):
    buf = wire.encode_command(run, k, np.zeros(wire.N_COMMAND))
    kind, size = int(wire.MsgType.COMMAND), wire.COMMAND_SIZE
    want = classify_py(run, k, run_id, expected)
    assert step_sync.header_sync(np.frombuffer(buf, np.uint8), kind, size, run_id, expected, mac.NO_KEY) == want
    assert step_sync.message_sync(buf, kind, size, run_id, expected) == want


def test_names_cover_the_codes():
    assert set(step_sync.NAMES) == {NOT_THIS_TYPE, FOREIGN, STALE, REPEAT, EXPECTED, INVALID, FUTURE, step_sync.BAD_TAG}
    assert len(set(step_sync.NAMES)) == 8 and max(step_sync.NAMES) == EXPECTED == 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 2 * VALUE_LIMIT, -2 * VALUE_LIMIT])
@pytest.mark.parametrize("where", range(wire.N_SENSOR))
def test_a_message_to_act_on_with_a_bad_value_is_invalid(bad, where):
    values = np.arange(wire.N_SENSOR, dtype=float)
    values[where] = bad
    buf = wire.encode_sample(RUN, 42, values)
    kind, size = int(wire.MsgType.SAMPLE), wire.SAMPLE_SIZE
    for expected in (42, 41, 30):  # to act on: refused for what it carries
        assert step_sync.message_sync(buf, kind, size, RUN, expected) == INVALID
        assert step_sync.header_sync(np.frombuffer(buf, np.uint8), kind, size, RUN, expected, mac.NO_KEY) == INVALID
    # Not to act on: what it carries does not matter (a repeat, a stale or foreign one is dropped anyway).
    assert step_sync.message_sync(buf, kind, size, RUN, 43) == REPEAT
    assert step_sync.header_sync(np.frombuffer(buf, np.uint8), kind, size, RUN + 1, 42, mac.NO_KEY) == FOREIGN
    values[where] = VALUE_LIMIT  # the limit itself is plausible
    buf = wire.encode_sample(RUN, 42, values)
    assert step_sync.message_sync(buf, kind, size, RUN, 42) == EXPECTED
    assert step_sync.header_sync(np.frombuffer(buf, np.uint8), kind, size, RUN, 42, mac.NO_KEY) == EXPECTED
