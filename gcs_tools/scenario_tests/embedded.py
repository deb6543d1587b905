"""The embedded backend: plant and vehicle in this process, in lockstep, MAVLink as bytes.

Every 10 ms of simulation time (a step boundary, the vehicle's design point) the vehicle's
output (``Vehicle.poll``: failsafes, navigation, telemetry) is packed with pymavlink into
bytes and parsed by the ground station; the station's bytes are parsed on the vehicle's side
and handed to ``Vehicle.handle``, whose replies go back as bytes, until neither side has
anything more to say at that boundary. No sockets, no clock: the vehicle's wall clock is
simulation time, so two runs of one file give the same bytes in the same order (the log is
a .tlog: 8-byte big-endian microseconds of simulation time, then the frame, both directions).

With `ulog_path` the vehicle's flight log is written too (`autopilot.logs.logger.FlightLogger`, its
.tlog side discarded: the run's .tlog above is the one kept): the first arming's to
`ulog_path`, later ones to ``NAME.2.ulg``, ``NAME.3.ulg``, ...; the ULog's times are
simulation time, its boot epoch 0 (no clock is read).
"""
from __future__ import annotations

import hashlib
import io
import math
import struct
from pathlib import Path
from types import MethodType

from autopilot.logs.logger import FlightLogger
from autopilot.parameters import ParameterRegistry
from gcs_tools.scenario_tests.ground import M
from gcs_tools.standalone import make_simulation

__all__ = ["EmbeddedBackend"]

_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _unsigned_v2_pack(msg, mav, crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
    """pymavlink's `MAVLink_message._pack` for an unsigned MAVLink 2 frame, without its
    header object and CRC accumulator (half its cost): the trailing zeros of the payload cut,
    the header, the payload, the CRC (MCRF4XX over the frame after the magic and the CRC
    extra), and `_payload`, `_header`, `_msgbuf`, `_crc` set as `_pack` sets them (the
    header's fields in place). Signed, MAVLink 1 or without fastcrc: pymavlink's own."""
    if force_mavlink1 or mav.signing.sign_outgoing or M.mcrf4xx is None or M.WIRE_PROTOCOL_VERSION != "2.0":
        return type(msg)._pack(msg, mav, crc_extra, payload, force_mavlink1)
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    msg._payload = payload = payload[:plen]
    h = msg._header
    h.mlen, h.seq, h.srcSystem, h.srcComponent, h.incompat_flags, h.compat_flags = \
        plen, mav.seq, mav.srcSystem, mav.srcComponent, 0, 0
    mid = h.msgId
    buf = bytearray(_HEADER_V2.pack(253, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                                    mid & 0xFFFF, mid >> 16))
    buf += payload
    msg._crc = crc = M.mcrf4xx(bytes(buf[1:]) + bytes((crc_extra,)), 0xFFFF)
    buf += _CRC.pack(crc)
    msg._msgbuf = buf
    return bytes(buf)


class EmbeddedBackend:
    name = "embedded"
    steps_per_boundary = 10
    max_rounds = 64

    def __init__(self, sc, ulog_path: Path | None = None):
        params = ParameterRegistry(overrides=sc.parameters())
        self.sim = make_simulation(params, seed=sc.seed, config=sc.plant_config(),
                                   sensors=sc.plant.sensors)
        v = self.sim.vehicle
        if v.controller_error:
            raise RuntimeError(f"the vehicle cannot fly: {v.controller_error}")
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.tx = M.MAVLink(None, srcSystem=v.sysid, srcComponent=v.compid)
        self.log = bytearray()
        self.diverged = ""
        self.bytes_up = 0
        self.bytes_down = 0
        self.logger = None
        if ulog_path is not None:
            self.ulog_path = Path(ulog_path)
            o = v.origin
            self.logger = self.sim.logger = FlightLogger(self._open_log, params, boot_unix_us=0,
                                                         origin=(o.lat_deg, o.lon_deg, o.alt_m),
                                                         info={"sim_world": v.world.to_json()})

    def _open_log(self, _t_s: float):
        n = self.logger.logs_opened
        path = self.ulog_path if n == 0 else self.ulog_path.with_suffix(f".{n + 1}.ulg")
        path.parent.mkdir(parents=True, exist_ok=True)
        return open(path, "wb"), io.BytesIO()

    def _pack(self, msgs, t_us: bytes) -> list[bytes]:
        """The frames of `msgs`, logged."""
        frames = []
        tx = self.tx
        for m in msgs:
            m._pack = MethodType(_unsigned_v2_pack, m)   # the message's own pack, a cheaper frame
            frame = m.pack(tx)
            tx.seq = (tx.seq + 1) % 256
            frames.append(frame)
            self.log += t_us + frame
            if self.logger is not None:
                self.logger.sent(0, m, frame)
        return frames

    def boundary(self, gs, hook) -> float:
        sim = self.sim
        sim.run_steps(self.steps_per_boundary)
        t = sim.t
        if self.logger is not None:
            self.logger.t_s = t
        t_us = struct.pack(">Q", int(round(t * 1e6)))
        down = self._pack([m for _link, m in sim.poll(t)], t_us)
        self.bytes_down += sum(map(len, down))
        gs.receive_frames(down, t)
        gs.tick(t)
        hook(t)
        for _ in range(self.max_rounds):
            up = gs.take_output()
            if not up:
                break
            self.bytes_up += len(up)
            replies = []
            for msg in self.rx.parse_buffer(up) or []:
                self.log += t_us + bytes(msg.get_msgbuf())
                replies.extend(sim.handle(msg, t, 0))
            down = self._pack(replies, t_us)
            self.bytes_down += sum(map(len, down))
            gs.receive_frames(down, t)
            gs.tick(t)
        if self.logger is not None:
            self.logger.observe(t, sim.vehicle)
        if not all(map(math.isfinite, sim.plant.state.tolist())):  # scalar checks: ~1 us, not numpy's ~5
            self.diverged = f"the plant's state went non-finite at t = {t:.3f} s"
        return t

    def digest(self) -> str:
        return hashlib.sha256(self.log).hexdigest()

    def save_log(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(bytes(self.log))
        return path

    def close(self) -> None:
        if self.logger is not None:
            self.logger.close()
