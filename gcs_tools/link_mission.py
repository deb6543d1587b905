"""The mission protocol of the ground-station client: upload, download and clear a mission
(MISSION_COUNT, MISSION_REQUEST_INT, MISSION_ITEM_INT, MISSION_ACK), from :class:`PlanItem`
lists or files.

A mixin of :class:`gcs_tools.link.MavlinkLink`: it uses the link's ``mav``, target ids,
``wait_for``, ``_require_target``, ``_texts_after`` and ``_arrivals``."""
from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence

from autopilot.mavlink.dialect import mavlink2 as M
from gcs_tools.link_common import LinkError, LinkTimeout, MissionError
from gcs_tools.plan_files import PlanItem, read_mission


class MissionClient:
    """Missions over MAVLink (the mission protocol, mission type MISSION)."""

    def upload_mission(self, items: Sequence[PlanItem], timeout_s: float = 3.0) -> None:
        """Replace the vehicle's mission with `items` (mission protocol, MISSION_ITEM_INT).

        Raises
        ------
        MissionError
            The vehicle's MISSION_ACK is not ACCEPTED (its MAV_MISSION_RESULT and reason).
        ValueError
            An item that cannot be encoded (non-finite x / y), before anything is sent.
        LinkTimeout
            The transfer stalled.
        """
        self._require_target()
        messages = [it.to_message(seq, self.target_system, self.target_component) for seq, it in enumerate(items)]
        mark = self._arrivals
        types = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]

        def ours(m):
            return getattr(m, "mission_type", M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_TYPE_MISSION

        started = False
        for _ in range(3):  # MISSION_COUNT again if the vehicle never answered it
            self.mav.mission_count_send(self.target_system, self.target_component, len(messages),
                                        M.MAV_MISSION_TYPE_MISSION)
            try:
                m = self.wait_for(types, ours, timeout_s)
                started = True
                break
            except LinkTimeout:
                continue
        if not started:
            raise LinkTimeout(f"mission upload: no answer to MISSION_COUNT within 3 x {timeout_s:g} s")
        while True:
            if m.get_type() == "MISSION_ACK":
                if m.type == M.MAV_MISSION_ACCEPTED:
                    return
                with contextlib.suppress(LinkTimeout):
                    self.wait_for("STATUSTEXT", timeout_s=0.3)
                raise MissionError(m.type, "; ".join(self._texts_after(mark)))
            if not 0 <= m.seq < len(messages):
                raise LinkError(f"mission upload: vehicle asked for item {m.seq} of {len(messages)}")
            self.mav.send(messages[m.seq])
            # The vehicle re-requests a lost item itself (every 250 ms, 5 times).
            m = self.wait_for(types, ours, timeout_s, what="next mission request or MISSION_ACK")

    def upload_mission_file(self, path: str | os.PathLike) -> list[PlanItem]:
        """Upload a ``.plan`` or ``QGC WPL 110`` file (by extension); returns its items."""
        items = read_mission(path)
        self.upload_mission(items)
        return items

    def download_mission(self, timeout_s: float = 1.0, retries: int = 3) -> list[PlanItem]:
        """The vehicle's mission (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item)."""
        self._require_target()
        ts, tc = self.target_system, self.target_component
        count = None
        for _ in range(retries + 1):
            self.mav.mission_request_list_send(ts, tc, M.MAV_MISSION_TYPE_MISSION)
            with contextlib.suppress(LinkTimeout):
                count = self.wait_for("MISSION_COUNT", timeout_s=timeout_s).count
                break
        if count is None:
            raise LinkTimeout(f"mission download: no MISSION_COUNT after {retries + 1} requests")
        items = []
        for seq in range(count):
            for _ in range(retries + 1):
                self.mav.mission_request_int_send(ts, tc, seq, M.MAV_MISSION_TYPE_MISSION)
                try:
                    m = self.wait_for(["MISSION_ITEM_INT", "MISSION_ACK"],
                                      lambda m, seq=seq: m.get_type() == "MISSION_ACK" or m.seq == seq, timeout_s)
                except LinkTimeout:
                    continue
                if m.get_type() == "MISSION_ACK":
                    raise MissionError(m.type, what=f"mission download of item {seq}")
                items.append(PlanItem.from_message(m))
                break
            else:
                raise LinkTimeout(f"mission download: no item {seq} after {retries + 1} requests")
        self.mav.mission_ack_send(ts, tc, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
        return items

    def clear_mission(self, timeout_s: float = 2.0) -> None:
        """MISSION_CLEAR_ALL; raises MissionError if refused."""
        self._require_target()
        self.mav.mission_clear_all_send(self.target_system, self.target_component, M.MAV_MISSION_TYPE_MISSION)
        m = self.wait_for("MISSION_ACK", timeout_s=timeout_s)
        if m.type != M.MAV_MISSION_ACCEPTED:
            raise MissionError(m.type, what="mission clear")
