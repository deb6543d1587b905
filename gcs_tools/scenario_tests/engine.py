"""One scenario flight: the ground station, the timeline and the checks, over a backend.

A backend moves simulation time forward and carries bytes: ``boundary(gs, hook) -> t`` runs
to the next step boundary, hands the vehicle's bytes to the station, calls ``hook(t)`` (the
timeline) and carries the station's bytes to the vehicle; ``close()``. The embedded backend
(`embedded.EmbeddedBackend`) does it in one process at every 10 ms of simulation time, the
split one (`split.SplitBackend`) over UDP against ``sitl up --lockstep``.

`run_scenario` returns a `RunResult`: each check's verdict with the numbers and times that
decided it (`checks`), the events (commands and their ACKs), the log's digest.
"""
from __future__ import annotations

import hashlib
import math
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.dialect import QP_CMD_LEMNISCATE
from autopilot.parameters import ParameterRegistry
from gcs_tools.link import PlanItem, parse_mode, read_mission
from gcs_tools.scenario_tests import checks
from gcs_tools.scenario_tests.ground import GroundStation, M
from gcs_tools.scenario_tests.schema import Scenario

__all__ = ["RunResult", "run_scenario", "mission_items", "planned_path", "reported_items", "commanded_altitude"]

MAV_CMD_NAV_LAST = 95
"""NAV commands are numbered below this (MAVLink's MAV_CMD_NAV_LAST); DO and CONDITION ones above."""


@dataclass
class RunResult:
    name: str
    file: str = ""
    backend: str = "embedded"
    passed: bool = False
    checks: list = field(default_factory=list)     # [CheckResult as dict]
    error: str = ""
    t_end: float = 0.0
    wall_s: float = 0.0
    digest: str = ""
    events: list = field(default_factory=list)
    texts: list = field(default_factory=list)      # [t, severity, text] of every STATUSTEXT
    point: dict = field(default_factory=dict)
    values: dict = field(default_factory=dict)     # check name -> measured value

    def to_json(self) -> dict:
        return asdict(self)

    def failures(self) -> list[str]:
        out = [f"{c['name']}: {c['detail']}" for c in self.checks if not c["passed"]]
        if self.error:
            out.insert(0, f"error: {self.error}")
        return out


# --------------------------------------------------------------------------------------- mission
def _origin(sc: Scenario) -> frames.GeodeticOrigin:
    h = sc.vehicle.home
    return frames.GeodeticOrigin(h.lat, h.lon, h.alt)


def _latlon(origin, north, east) -> tuple[float, float]:
    lat, lon, _ = origin.to_global(*frames.ned_to_enu(north, east, 0.0))
    return lat, lon


def mission_items(sc: Scenario, base_dir: Path | None = None) -> list[PlanItem]:
    """PlanItems of the scenario's mission (global frame, altitude above home)."""
    if sc.mission is None:
        return []
    if sc.mission.file:
        return read_mission((base_dir or Path(".")) / sc.mission.file)
    origin, rel = _origin(sc), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    out = []
    alt = 0.0   # the altitude the previous items leave the vehicle at [m above home]
    for it in sc.mission.items:
        b, k = it.body, it.kind
        if k == "takeoff":
            out.append(PlanItem(M.MAV_CMD_NAV_TAKEOFF, rel, 0.0, 0.0, b.alt))
            alt = b.alt
        elif k == "waypoint":
            lat, lon = _latlon(origin, b.north, b.east)
            out.append(PlanItem(M.MAV_CMD_NAV_WAYPOINT, rel, lat, lon, b.alt, b.hold, b.radius))
            alt = b.alt
        elif k == "loiter_time":
            # "here" (latitude and longitude 0) at the item's altitude: without one, the altitude
            # it is at (0 would be the ground)
            alt = b.alt if b.alt is not None else alt
            out.append(PlanItem(M.MAV_CMD_NAV_LOITER_TIME, rel, 0.0, 0.0, alt, b.seconds))
        elif k == "lemniscate":
            out.append(PlanItem(QP_CMD_LEMNISCATE, M.MAV_FRAME_MISSION, 0.0, 0.0, 0.0, b.half_width, b.turns,
                                b.rate, b.ramp))
        elif k == "land":
            lat, lon = (0.0, 0.0) if b.north is None else _latlon(origin, b.north, b.east or 0.0)
            out.append(PlanItem(M.MAV_CMD_NAV_LAND, rel, lat, lon, 0.0))
        elif k == "rtl":
            out.append(PlanItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION))
        elif k == "change_speed":
            out.append(PlanItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 0.0, 0.0, 0.0, 1.0, b.speed, -1.0))
    return out


def planned_path(sc: Scenario, items: list[PlanItem]) -> list[tuple[float, float, float]]:
    """The mission's path as a polyline in local NED [m], from home: the planner's picture
    (take-off straight up, straight legs, the lemniscate (19) sampled, RTL up-over-down)."""
    origin = _origin(sc)
    rtl_alt = sc.vehicle.params.get(P.RTL_RETURN_ALT, 10.0)
    pts = [(0.0, 0.0, 0.0)]
    for it in items:
        n, e, d = pts[-1]
        has_pos = it.frame not in (M.MAV_FRAME_MISSION,) and (it.x != 0.0 or it.y != 0.0)
        if has_pos:
            if it.frame == M.MAV_FRAME_LOCAL_NED:
                tn, te = it.x, it.y
            else:
                east, north, _ = origin.to_local(it.x, it.y, origin.alt_m)
                tn, te = north, east
        else:
            tn, te = n, e
        alt = it.z if it.frame != M.MAV_FRAME_LOCAL_NED else -it.z
        if it.frame == M.MAV_FRAME_GLOBAL_INT or it.frame == M.MAV_FRAME_GLOBAL:
            alt = it.z - origin.alt_m
        c = it.command
        if c in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
            pts.append((tn, te, -alt))
        elif c == M.MAV_CMD_NAV_LAND:
            pts.append((tn, te, d))
            pts.append((tn, te, 0.0))
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            up = min(d, -rtl_alt)
            pts += [(n, e, up), (0.0, 0.0, up), (0.0, 0.0, 0.0)]
        elif c == QP_CMD_LEMNISCATE:
            na = it.param1
            cn, ce = n, e - na
            for k in range(1, 121):
                w = 2 * math.pi * k / 120
                s2 = 1 + math.sin(w) ** 2
                pts.append((cn + na * math.sin(w) * math.cos(w) / s2, ce + na * math.cos(w) / s2, d))
    return pts


def reported_items(items: list[PlanItem]) -> list[int]:
    """The sequence numbers PX4 reports with MISSION_ITEM_REACHED: the navigation items (a DO
    item such as DO_CHANGE_SPEED is applied on the way and never reported)."""
    return [i for i, it in enumerate(items) if it.command < MAV_CMD_NAV_LAST or it.command == QP_CMD_LEMNISCATE]


def commanded_altitude(sc: Scenario, items: list[PlanItem]) -> float | None:
    """The highest altitude above home the scenario commands [m]: mission items, take-off and
    goto actions, offboard position targets (None: none)."""
    origin = _origin(sc)
    alts = []
    for it in items:
        if it.command in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
            alts.append(-it.z if it.frame == M.MAV_FRAME_LOCAL_NED else
                        it.z - origin.alt_m if it.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT) else it.z)
    for ev in sc.timeline:
        if ev.do.kind == "takeoff":
            alts.append(ev.do.takeoff)
        elif ev.do.kind == "goto":
            alts.append(ev.do.goto.alt)
    if sc.offboard:
        alts += [sp.alt for sp in sc.offboard.setpoints if sp.alt is not None]
    return max(alts) if alts else None


def describe_condition(w) -> str:
    """A condition as the file says it ("reached: 3, mode: AUTO.LOITER")."""
    parts = []
    for k, v in w.model_dump(exclude_none=True).items():
        if isinstance(v, dict):
            v = "{" + ", ".join(f"{a}: {b:g}" if isinstance(b, float) else f"{a}: {b}" for a, b in v.items()) + "}"
        elif isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, float):
            v = f"{v:g}"
        parts.append(f"{k}: {v}")
    return ", ".join(parts)


# --------------------------------------------------------------------------------------- timeline
class Timeline:
    def __init__(self, sc: Scenario, gs: GroundStation):
        self.sc = sc
        self.gs = gs
        self.origin = _origin(sc)
        self.pending = list(range(len(sc.timeline)))
        self.first_held: dict[int, float] = {}
        self.fired: dict[str, float] = {}
        self.fired_at: dict[int, float] = {}
        self.deferred: list[tuple[float, str]] = []
        self.goto_target: tuple[float, float, float] | None = None   # NED [m]
        self.acceptance_m = sc.vehicle.params.get(P.NAV_ACC_RAD, ParameterRegistry()[P.NAV_ACC_RAD])

    def _distance(self, north, east, alt=None) -> float:
        p = self.gs.last_position
        dn, de = p[1] - north, p[2] - east
        return math.sqrt(dn * dn + de * de + (0.0 if alt is None else (p[3] + alt) ** 2))

    def holds(self, w, t) -> bool:
        gs, r = self.gs, self.gs.record
        if w.reached is not None and not any(seq == w.reached for _, seq in r.reached):
            return False
        if w.takeoff_done and not any(s == M.MAV_LANDED_STATE_IN_AIR for _, s in r.landed):
            return False
        if w.arrived and (self.goto_target is None or gs.last_position is None or parse_mode(gs.mode or "") !=
                          parse_mode("AUTO.LOITER") or self._distance(*self.goto_target) > self.acceptance_m):
            return False
        if w.near is not None:
            n = w.near
            target = ((self.sc.points[n.point].north, self.sc.points[n.point].east, self.sc.points[n.point].alt)
                      if n.point else (n.north, n.east, n.alt))
            if gs.last_position is None or self._distance(*target) > n.within_m:
                return False
        if w.speed_below is not None and (gs.last_position is None or
                                          math.sqrt(sum(c * c for c in gs.last_position[4:7])) >= w.speed_below):
            return False
        if w.altitude_above is not None and (gs.last_position is None or -gs.last_position[3] <= w.altitude_above):
            return False
        if w.mode is not None and (not gs.mode or parse_mode(gs.mode) != parse_mode(w.mode)):
            return False
        if w.since_arming is not None and (not gs.armed or gs.t_armed is None or t - gs.t_armed < w.since_arming):
            return False
        if w.landed is not None:
            # landed: true is a touchdown (on the ground after being in the air), not the ground
            # the vehicle starts on
            flown = any(s in (M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_TAKEOFF) for _, s in r.landed)
            on_ground = gs.landed_state == M.MAV_LANDED_STATE_ON_GROUND
            if not ((on_ground and flown) if w.landed else not on_ground):
                return False
        if w.event is not None and w.event not in self.fired:
            return False
        return True

    def __call__(self, t: float) -> None:
        gs = self.gs
        for due, what in list(self.deferred):
            if t >= due:
                self.deferred.remove((due, what))
                gs.set_mode(what)
        if not gs.setup_done:
            return
        for i in list(self.pending):
            ev = self.sc.timeline[i]
            if ev.at is not None:
                due = ev.at + ev.after
            else:
                if i not in self.first_held and self.holds(ev.when, t):
                    self.first_held[i] = t
                due = self.first_held[i] + ev.after if i in self.first_held else None
            if due is not None and t >= due - 1e-9:
                self.pending.remove(i)
                self.fired_at[i] = t
                if ev.name:
                    self.fired[ev.name] = t
                gs.record.events.append((round(t, 3), f"event {ev.name or i}", ev.do.kind))
                self.act(ev.do, t)

    def act(self, a, t: float) -> None:
        gs, k = self.gs, a.kind
        if k == "arm":
            gs.arm(True)
        elif k == "disarm":
            gs.arm(False)
        elif k == "land":
            gs.land()
        elif k == "rtl":
            gs.rtl()
        elif k == "hold":
            gs.set_mode("AUTO.LOITER")
        elif k == "mission":
            gs.set_mode("AUTO.MISSION")
        elif k == "mode":
            gs.set_mode(a.mode)
        elif k == "takeoff":
            gs.takeoff(a.takeoff)
        elif k == "goto":
            lat, lon = _latlon(self.origin, a.goto.north, a.goto.east)
            self.goto_target = (a.goto.north, a.goto.east, a.goto.alt)
            gs.goto(lat, lon, a.goto.alt, f"goto {a.goto.north:g} {a.goto.east:g} {a.goto.alt:g}")
        elif k == "param":
            for name, value in a.param.items():
                gs.param(name, value)
        elif k == "fault":
            f = a.fault
            if f.additive:
                x = f.additive
                gs.additive_fault(x.thrust, x.tau_phi, x.tau_theta, x.tau_psi, x.at)
            elif f.motor:
                gs.motor_fault(f.motor.instance, f.motor.fraction)
            elif f.sensor:
                gs.sensor_fault(f.sensor.unit, f.sensor.failure)
            else:
                gs.clear_faults()
        elif k == "link":
            gs.cut_link() if a.link == "cut" else gs.restore_link()
        elif k == "offboard":
            gs.start_offboard(self.sc.offboard.rate_hz, self.sc.offboard.setpoints)
            self.deferred.append((t + 1.0, "OFFBOARD"))

    def waiting_for_time(self, t: float) -> bool:
        """An event still due at a later time, or an arm still to come."""
        for i in self.pending:
            ev = self.sc.timeline[i]
            if ev.do.kind == "arm" or (ev.at is not None and ev.at > t) or (i in self.first_held):
                return True
        return bool(self.deferred)

    def never_fired(self) -> list[str]:
        """"event X never fired (condition ...)" for each event that did not fire and is not optional."""
        out = []
        for i, ev in enumerate(self.sc.timeline):
            if i in self.fired_at or ev.optional:
                continue
            what = f"at: {ev.at:g}" if ev.at is not None else describe_condition(ev.when)
            if ev.after:
                what += f", after: {ev.after:g}"
            held = f"; it held at t = {self.first_held[i]:.2f} s, the run ended first" if i in self.first_held else ""
            out.append(f"event {ev.name or f'timeline[{i}]'} never fired ({what}{held})")
        return out


# --------------------------------------------------------------------------------------- run
def run_scenario(sc: Scenario, backend_factory, file: str = "", base_dir: Path | None = None,
                 point: dict | None = None, log_path: Path | None = None) -> RunResult:
    """Fly `sc` with a backend (``backend_factory(sc) -> backend``) and check it."""
    wall0 = time.perf_counter()
    res = RunResult(sc.name, file=file, point=dict(point or {}))
    backend = None
    try:
        items = mission_items(sc, base_dir)
        backend = backend_factory(sc)
        res.backend = backend.name
        gs = GroundStation()
        gs.setup(sc.vehicle.params, items)
        timeline = Timeline(sc, gs)
        t = 0.0
        t_disarmed = None
        flown = False
        while t < sc.duration:
            t = backend.boundary(gs, timeline)
            if gs.armed:
                flown, t_disarmed = True, None
            elif flown and t_disarmed is None:
                t_disarmed = t
            if (sc.end_when_disarmed and t_disarmed is not None and t - t_disarmed >= 1.0
                    and not timeline.waiting_for_time(t)):
                break
            if backend.diverged:
                res.error = backend.diverged
                break
        res.t_end = round(t, 3)
        res.events = [list(e) for e in gs.record.events]
        res.texts = [[round(t, 3), s, txt] for t, s, txt in gs.record.texts]
        path = planned_path(sc, items) if items else []
        results = checks.run_checks(sc, gs.record, path, timeline, t, reported_items(items),
                                    commanded_altitude(sc, items))
        res.checks = [asdict(c) for c in results]
        res.values = {c.name: c.value for c in results}
        res.digest = backend.digest()
        if log_path is not None:
            backend.save_log(log_path)
        res.passed = not res.error and all(c.passed for c in results)
    except Exception as e:  # a scenario that cannot run fails, with why
        res.error = f"{type(e).__name__}: {e}"
        res.values["traceback"] = traceback.format_exc(limit=6)
        res.passed = False
    finally:
        if backend is not None:
            backend.close()
    res.wall_s = round(time.perf_counter() - wall0, 3)
    return res


def digest_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
