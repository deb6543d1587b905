"""The parameter protocol of the ground-station client: read, set and list a vehicle's
parameters as QGroundControl does (INT32 values in PX4's bytewise encoding).

A mixin of :class:`gcs_tools.link.MavlinkLink`: it uses the link's ``mav``, target ids,
``wait_for``, ``_require_target``, ``_texts_after`` and ``_arrivals``, and keeps the types
seen in ``_param_types``."""
from __future__ import annotations

import contextlib

import numpy as np

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.params import decode_value, encode_value
from gcs_tools.link_common import LinkTimeout, ParamError


class ParamClient:
    """Parameters over MAVLink (PARAM_REQUEST_READ / _LIST, PARAM_SET, PARAM_VALUE)."""

    def param_get(self, name: str, timeout_s: float = 1.0, retries: int = 2) -> float:
        """Value of a parameter (INT32 decoded from PX4's bytewise encoding).

        Raises
        ------
        ParamError
            The vehicle has no such parameter (PARAM_ERROR, as PX4 answers; or no answer).
        """
        self._require_target()
        self._drain_received()
        for _ in range(retries + 1):
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode("ascii"), -1)
            try:
                m = self.wait_for(("PARAM_VALUE", "PARAM_ERROR"), lambda m: m.param_id == name, timeout_s)
            except LinkTimeout:
                continue
            if m.get_type() == "PARAM_ERROR":
                raise ParamError(f"parameter {name}: the vehicle has no such parameter (unknown parameter, "
                                 f"PARAM_ERROR {m.error})")
            self._param_types[name] = m.param_type
            return decode_value(m.param_value, m.param_type)
        raise ParamError(f"parameter {name}: no PARAM_VALUE after {retries + 1} requests (unknown parameter?)")

    def param_set(self, name: str, value: float, timeout_s: float = 1.0, retries: int = 2) -> float:
        """Set a parameter; returns the value the vehicle reports back.

        Raises
        ------
        ParamError
            The vehicle kept another value (refused: out of range, wrong type) or does not know
            the parameter; the message has the vehicle's reason.
        """
        if name not in self._param_types:
            self.param_get(name, timeout_s, retries)
        ptype = self._param_types[name]
        is_int = ptype != M.MAV_PARAM_TYPE_REAL32
        if is_int and float(value) != int(value):
            raise ParamError(f"parameter {name} is an integer, got {value}")
        raw = encode_value(value, "INT32" if is_int else "REAL32")
        mark = self._arrivals
        self._drain_received()
        for _ in range(retries + 1):
            self.mav.param_set_send(self.target_system, self.target_component, name.encode("ascii"), raw, ptype)
            try:
                m = self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)
            except LinkTimeout:
                continue
            got = decode_value(m.param_value, m.param_type)
            if got != np.float32(value) and got != value:
                # PX4 sends a changed parameter once more to every link after its reply
                # (send_untransmitted): an earlier set's broadcast may arrive before this reply.
                with contextlib.suppress(LinkTimeout):
                    m = self.wait_for("PARAM_VALUE", lambda m: m.param_id == name and decode_value(
                        m.param_value, m.param_type) in (np.float32(value), value), 0.3)
                    return decode_value(m.param_value, m.param_type)
                with contextlib.suppress(LinkTimeout):
                    self.wait_for("STATUSTEXT", timeout_s=0.3)
                why = "; ".join(self._texts_after(mark))
                raise ParamError(f"parameter {name} = {value} refused, still {got:g}" + (f" ({why})" if why else ""))
            return got
        raise ParamError(f"parameter {name}: no PARAM_VALUE after {retries + 1} PARAM_SETs")

    def _drain_received(self) -> None:
        """Dispatch what already arrived, so the next PARAM_VALUE read answers the next
        request: PX4 broadcasts every change to every link once more after its reply
        (send_untransmitted), and an earlier change's broadcast would read as the answer."""
        while self.pump(0.0) is not None:
            pass

    def param_list(self, timeout_s: float = 1.0, retries: int = 3) -> dict[str, float]:
        """Every parameter: PARAM_REQUEST_LIST, then the missing indices one by one
        (PARAM_REQUEST_READ by index), as QGroundControl does.

        Raises
        ------
        LinkTimeout
            No PARAM_VALUE at all, or indices still missing after `retries` rounds.
        """
        self._require_target()
        values: dict[int, tuple[str, float]] = {}
        count = None

        def take(m):
            nonlocal count
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
            name = name.split("\x00", 1)[0]
            self._param_types[name] = m.param_type
            count = m.param_count
            if 0 <= m.param_index < m.param_count:
                values[m.param_index] = (name, decode_value(m.param_value, m.param_type))

        self.mav.param_request_list_send(self.target_system, self.target_component)
        while count is None or len(values) < count:
            try:
                take(self.wait_for("PARAM_VALUE", timeout_s=timeout_s))
            except LinkTimeout:
                break
        for _ in range(retries):
            if count is not None and len(values) >= count:
                break
            if count is None:
                self.mav.param_request_list_send(self.target_system, self.target_component)
                with contextlib.suppress(LinkTimeout):
                    take(self.wait_for("PARAM_VALUE", timeout_s=timeout_s))
                continue
            for i in [i for i in range(count) if i not in values]:
                self.mav.param_request_read_send(self.target_system, self.target_component, b"", i)
                with contextlib.suppress(LinkTimeout):
                    take(self.wait_for("PARAM_VALUE", lambda m, i=i: m.param_index == i, timeout_s))
        if count is None:
            raise LinkTimeout("parameter list: no PARAM_VALUE from the vehicle")
        if len(values) < count:
            raise LinkTimeout(f"parameter list: {count - len(values)} of {count} parameters never arrived")
        return dict(values[i] for i in range(count))

    def param_is_int(self, name: str) -> bool:
        """Whether a parameter seen on this link is an integer one (PX4: INT32)."""
        return self._param_types.get(name, M.MAV_PARAM_TYPE_REAL32) != M.MAV_PARAM_TYPE_REAL32
