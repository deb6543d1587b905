"""The MAVLink events protocol, sending side (pure): PX4's EventBuffer and SendProtocol.

https://mavlink.io/en/services/events.html, as PX4's mavlink module speaks it
(`src/modules/mavlink/mavlink_events.cpp`):

* Every event gets the next 16-bit **sequence** number (wrapping) and is kept in a ring of the
  last :data:`CAPACITY` events (PX4's default, 20).
* New events go out as EVENT (410) to every link at the next boundary, oldest first,
  ``destination_component`` MAV_COMP_ID_ALL and ``destination_system`` 0 (broadcast).
* CURRENT_EVENT_SEQUENCE (411) says the latest sequence every
  :data:`CURRENT_SEQUENCE_INTERVAL_S` (PX4's ``current_sequence_interval``, 3 s), so a receiver
  that missed the last events asks for them; its RESET flag is set while no event was sent yet
  (PX4: buffer empty), which tells a receiver that the vehicle booted.
* REQUEST_EVENT (412) for ``first_sequence .. last_sequence`` (inclusive, wrapping) is answered
  on the link it came from: each buffered event again as EVENT, each sequence no longer (or not
  yet) buffered with RESPONSE_EVENT_ERROR (413), reason UNAVAILABLE, naming the oldest buffered
  sequence after it (``sequence_oldest_available``), so the receiver counts the lost events and
  asks from there. Unlike PX4, which walks the whole range, a request is answered with at most
  :data:`MAX_REPLIES` messages (a range of 65,536 from outside costs no more than the buffer).

Time is simulation time (``event_time_boot_ms``: the vehicle boots at t = 0); no clock, no
socket: the vehicle calls :meth:`EventSender.emit`, :meth:`EventSender.poll` at each boundary
and :meth:`EventSender.handle_request` for a REQUEST_EVENT, and its shell sends the results.
What an event means (its id, log levels, argument bytes) is `autopilot.mavlink.event_catalog`'s.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from autopilot.mavlink.event_messages import (
    EVENT_ARGUMENTS_LEN,
    MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET,
    MAV_EVENT_ERROR_REASON_UNAVAILABLE,
    MAVLink_current_event_sequence_message,
    MAVLink_event_message,
    MAVLink_response_event_error_message,
)

__all__ = ["EventSender", "Event", "CAPACITY", "CURRENT_SEQUENCE_INTERVAL_S", "MAX_REPLIES"]

CAPACITY = 20
"""Events kept for re-sending (PX4's EventBuffer default)."""
CURRENT_SEQUENCE_INTERVAL_S = 3.0
"""Period of CURRENT_EVENT_SEQUENCE [s] (PX4's SendProtocol::current_sequence_interval)."""
MAX_REPLIES = CAPACITY + 1
"""Most messages one REQUEST_EVENT is answered with."""
MAV_COMP_ID_ALL = 0


@dataclass(frozen=True)
class Event:
    """One buffered event: what EVENT carries."""

    sequence: int
    id: int
    time_boot_ms: int
    log_levels: int
    arguments: bytes


class EventSender:
    """PX4's event buffer and send protocol for every link at once (one sequence stream).

    Attributes
    ----------
    latest_sequence : int
        Sequence of the newest event (65535 before the first: the first event is 0).
    refused_requests : int
        REQUEST_EVENTs cut at :data:`MAX_REPLIES` replies.
    """

    def __init__(self, capacity: int = CAPACITY):
        self._buffer: deque[Event] = deque(maxlen=capacity)
        self._unsent: deque[Event] = deque(maxlen=capacity)
        self.latest_sequence = 0xFFFF
        self._t_current_sent: float | None = None
        self.refused_requests = 0

    def emit(self, t: float, event_id: int, log_levels: int, arguments: bytes = b"") -> Event:
        """Buffer an event raised at simulation time t [s]; it is sent at the next `poll`.
        `arguments`: the packed argument bytes (at most 40, zero-padded)."""
        if len(arguments) > EVENT_ARGUMENTS_LEN:
            raise ValueError(f"event arguments are {len(arguments)} bytes, at most {EVENT_ARGUMENTS_LEN}")
        self.latest_sequence = (self.latest_sequence + 1) & 0xFFFF
        event = Event(self.latest_sequence, event_id & 0xFFFFFFFF, int(max(t, 0.0) * 1000.0) & 0xFFFFFFFF,
                      log_levels & 0xFF, bytes(arguments).ljust(EVENT_ARGUMENTS_LEN, b"\0"))
        self._buffer.append(event)
        self._unsent.append(event)
        return event

    @property
    def buffered(self) -> list[Event]:
        """The events that can still be re-sent, oldest first."""
        return list(self._buffer)

    def poll(self, t: float) -> list:
        """What goes to every link at simulation time t [s]: the new events' EVENTs (a burst
        beyond the buffer loses its oldest, as PX4's ring), then CURRENT_EVENT_SEQUENCE when
        its period has passed (at the first poll too)."""
        out = [self._event_message(e) for e in self._unsent]
        self._unsent.clear()
        if self._t_current_sent is None or t - self._t_current_sent >= CURRENT_SEQUENCE_INTERVAL_S \
                or t < self._t_current_sent:
            self._t_current_sent = t
            out.append(self.current_sequence())
        return out

    def current_sequence(self):
        """CURRENT_EVENT_SEQUENCE now (RESET while no event was raised)."""
        flags = 0 if self._buffer else MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET
        return MAVLink_current_event_sequence_message(self.latest_sequence, flags)

    def handle_request(self, msg) -> list:
        """The replies to a REQUEST_EVENT, for the link it came on."""
        first, last = msg.first_sequence & 0xFFFF, msg.last_sequence & 0xFFFF
        count = ((last - first) & 0xFFFF) + 1
        if count > MAX_REPLIES:
            self.refused_requests += 1
            count = MAX_REPLIES
        by_sequence = {e.sequence: e for e in self._buffer}
        out = []
        for k in range(count):
            sequence = (first + k) & 0xFFFF
            event = by_sequence.get(sequence)
            if event is not None:
                out.append(self._event_message(event))
            else:
                out.append(MAVLink_response_event_error_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), sequence,
                    self._oldest_after(sequence), MAV_EVENT_ERROR_REASON_UNAVAILABLE))
        return out

    def _oldest_after(self, sequence: int) -> int:
        """The buffered sequence that comes first after `sequence` (wrapping); the latest when
        none does (PX4's get_oldest_sequence_after)."""
        after = [e.sequence for e in self._buffer if e.sequence != sequence]
        if not after:
            return self.latest_sequence
        return min(after, key=lambda s: (s - sequence) & 0xFFFF)

    @staticmethod
    def _event_message(e: Event):
        return MAVLink_event_message(MAV_COMP_ID_ALL, 0, e.id, e.time_boot_ms, e.sequence, e.log_levels,
                                     list(e.arguments))
