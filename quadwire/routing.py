"""The routing of a shell's inbox: what a process does with a message that is not the one its
hot loop awaits.

Both process shells (`sitl.plant_process.PlantShell`, `autopilot.shells.fc_shell.FcShell`) take
their hot key's messages (the COMMAND, the SAMPLE) in a compiled fast path; everything else, a
message of another type on the hot key or one of the rings `quadwire.transport.Inbox` forwards
(status, truth, faults, its own WAKE ticks and liveliness changes), comes here. The rules are
the wire contract's, so they are one piece of code for both:

1. only the hot key's own type may travel on the hot key (a STATUS published on
   ``fc/command`` is refused, reason "type");
2. every message but the session-local WAKE is signed under the run key (reason "tag");
3. a WAKE is a tick, the peer alive, or the peer lost; every other type goes to the shell's
   handler for it; a type without one does not belong on this inbox (reason "type").

What is refused is counted in the shell's `wire.BadMessages` and said once per (key, reason);
the shell carries on. `InboxRouting` is the piece both shells inherit; it touches the Zenoh
inbox only through `quadwire.transport.Inbox`'s methods (no zenoh import, no clock).
"""
from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from quadwire import mac, wire
from quadwire.compiled import entry_point


class InboxRouting:
    """What a process shell does with the messages its fast path did not take (a mixin).

    The shell provides
    ``HOT_TYPE`` (class attribute, wire.MsgType)
        the type its hot key carries (the plant: COMMAND; the autopilot: SAMPLE);
    ``inbox`` (quadwire.transport.Inbox), ``key`` (quadwire.mac.BusKey), ``bad`` (wire.BadMessages), ``say(line)``
        its inbox on the hot key, the run key messages must be signed under, the refusal
        counts, where the first refusal of each kind is reported;
    ``routes`` (dict of wire.MsgType to callable(bytes))
        what it does with each type it takes (checked and signed already); a handler may raise
        `wire.WireError`, counted like any refusal; a type without a route is refused;
    ``_tick()``, ``_peer_alive()``, ``_peer_lost()``
        its WAKE handlers: its liveness tick, the other process's liveliness token appearing,
        vanishing.
    """

    HOT_TYPE: wire.MsgType
    routes: dict[wire.MsgType, Callable[[bytes], None]]

    def _other(self, buf: bytes, msg) -> None:
        """A message of the hot ring that the fast path did not take (msg: the zenoh sample)."""
        self._route(buf, self.inbox.origin(msg), self.inbox.is_local(msg))

    def _drain(self) -> None:
        """The inbox's other rings (status, faults, truth, liveliness), a bounded number each."""
        for origin, buf in self.inbox.drain():
            self._route(buf, origin, True)

    def _route(self, buf: bytes, origin: str, routed: bool) -> None:
        """One message from `origin` (a key expression); `routed`: it came on its own key's ring
        (of that key's type) or is this session's own WAKE, not something published on the hot
        key."""
        try:
            kind = wire.message_type(buf)
            if kind != self.HOT_TYPE and not routed:
                raise wire.WireError("type", f"{kind.name} published on {self.inbox.key}")
            if kind == wire.MsgType.WAKE:
                what = wire.decode_wake(buf)
                if what == wire.WAKE_TICK:
                    self._tick()
                elif what == wire.WAKE_PEER_ALIVE:
                    self._peer_alive()
                elif what == wire.WAKE_PEER_LOST:
                    self._peer_lost()
                return
            if not self.key.check(buf):
                raise wire.WireError("tag", f"{kind.name} not signed with this run's key")
            route = self.routes.get(kind)
            if route is None:
                raise wire.WireError("type", f"{kind.name} does not belong on {self.inbox.key}'s inbox")
            route(buf)
        except wire.WireError as e:
            self._note_bad(origin, e)

    def _bad_tag(self, msg) -> None:
        """A message of the hot type not signed under the run key (the fast path said so):
        dropped, counted, reported once. After the first, only counted: a dictionary increment
        (~0.3 us), not an origin string, an error and a report (6-7 us: under a flood of
        unsigned samples, 40 a millisecond, that was a quarter of the autopilot's CPU)."""
        if not self._counted_again(self.inbox.key):
            self._note_bad(self.inbox.origin(msg), wire.WireError(
                "tag", f"{self.HOT_TYPE.name} not signed with this run's key"))

    def _take_routed(self, buf: bytes, origin: str) -> None:
        """A message of a forwarded ring that the shell takes at every step (faults, sensor
        faults), as `_route`; one not signed under the run key, after the first of its key,
        only counted, at the cost of its tag check (compiled, ~0.7 us), not of a refusal."""
        if not self._tag_ok(buf) and self._counted_again(origin):
            return
        self._route(buf, origin, True)

    def _counted_again(self, origin: str) -> bool:
        """An unsigned message from `origin` after the first of its kind: counted (a dictionary
        increment) and True; False for the first, which the caller refuses in full and reports."""
        counts, kind = self.bad.counts, (origin, "tag")
        if kind in counts:
            counts[kind] += 1
            return True
        return False

    @functools.cached_property
    def _tag_ok(self) -> Callable[[bytes], bool]:
        """``ok(buf)``: whether `buf` carries its tag under the run key (`mac.BusKey.check`)
        through the compiled check's entry point (~0.7 us; 1.2 us through numba's dispatcher)."""
        return tag_checker(self.key)

    def _note_bad(self, origin: str, error: wire.WireError) -> None:
        """Count a refused message from `origin`; say the first of its kind."""
        line = self.bad.note(origin, error)
        if line:
            self.say(line)


def tag_checker(key: mac.BusKey | np.ndarray) -> Callable[[bytes], bool]:
    """``ok(buf)``: `key.check(buf)` (`mac.tag_ok_bytes`) through its compiled entry point; always
    True without a key. `key`: the run key or its words (`mac.BusKey.words`, empty without one)."""
    words = key.words if isinstance(key, mac.BusKey) else key
    if len(words) != 2:
        return lambda _buf: True
    ok = entry_point(mac.tag_ok_bytes, bytes(wire.HEADER_SIZE), words)
    return lambda buf: ok(buf, words)
