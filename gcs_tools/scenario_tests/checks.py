"""The checks of a scenario, computed from what the ground station received (MAVLink only).

Each check gives a `CheckResult`: passed, the measured value, the limit, the simulation time
that decided it and a sentence with those numbers ("max tilt 41.2 deg at t = 23.41 s > 30
deg"). Failsafes are recognised by PX4's STATUSTEXT wording (`FAILSAFE_TEXTS`) and by the
HEARTBEAT's mode.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from gcs_tools.link import parse_mode
from gcs_tools.scenario_tests.ground import M, Record
from gcs_tools.scenario_tests.schema import SEVERITIES, Scenario

__all__ = ["CheckResult", "run_checks", "FAILSAFE_TEXTS", "DESIGN_RATE_BOUND"]

DESIGN_RATE_BOUND = 12.0 * math.pi
"""The design polytope's rate bound [rad/s] (`autopilot.control.attitude_model.rate_vertices`)."""

FAILSAFE_TEXTS = {
    "gcs_lost": r"GCS connection lost",
    "offboard_lost": r"offboard setpoints lost",
    "sensor_lost": r"sensor data lost",
    "attitude_failure": r"Attitude failure",
    "termination": r"Flight termination",
    "motor_failure": r"[Mm]otor \d* ?fail|motor failure",
    "estimate_lost": r"Failsafe activated: switching to",
}
"""STATUSTEXT patterns of each failsafe (PX4's wording)."""
HEARTBEAT_SETTLE_S = 1.0
"""Time for a mode change to show in the vehicle's HEARTBEAT (2 Hz): twice its period [s]."""


@dataclass
class CheckResult:
    name: str
    passed: bool
    detail: str
    value: float | list | None = None
    limit: float | list | None = None
    t: float | None = None


def _mode_at(rec: Record, t: float) -> str:
    mode = ""
    for tm, m in rec.modes:
        if tm > t:
            break
        mode = m
    return mode


def _dist_to_polyline(p: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance of each row of p (N, 3) to the polyline pts (K, 3)."""
    best = np.full(len(p), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        L2 = float(ab @ ab)
        if L2 < 1e-12:
            d = np.linalg.norm(p - a, axis=1)
        else:
            s = np.clip((p - a) @ ab / L2, 0.0, 1.0)
            d = np.linalg.norm(p - (a + s[:, None] * ab), axis=1)
        best = np.minimum(best, d)
    return best


@dataclass
class _Flight:
    """What every check may read: the record, its telemetry as arrays and the run's context.

    The arrays are built once here rather than in each check (ATTITUDE and LOCAL_POSITION_NED
    rows: t, then the message's fields).
    """

    rec: Record
    att: np.ndarray
    pos: np.ndarray
    path: list
    timeline: object
    t_end: float
    reported: list      # the mission's navigation items (those PX4 reports reached)
    commanded_alt: float | None
    sc: Scenario


def check_timeline(f: _Flight) -> CheckResult:
    """Every event that is not ``optional`` fired."""
    missing = f.timeline.never_fired()
    n = len(f.sc.timeline)
    fired = len(f.timeline.fired_at)
    required = sum(not ev.optional for ev in f.sc.timeline)
    detail = "; ".join(missing) if missing else f"{fired} of {n} events fired" + (
        f" ({n - required} optional)" if n > required else "")
    return CheckResult("timeline", not missing, detail, fired, required)


def check_items_reached(spec, f: _Flight) -> CheckResult:
    """The mission items reached, in order, against ``"all"`` (every navigation item: PX4 sends
    no MISSION_ITEM_REACHED for DO items such as DO_CHANGE_SPEED) or the listed sequence numbers."""
    rec = f.rec
    expected = list(f.reported) if spec == "all" else list(spec)
    got = [seq for _, seq in rec.reached]
    times = {seq: t for t, seq in rec.reached}
    ok = got == expected
    if ok:
        detail = f"items {got} reached in order, the last at t = {rec.reached[-1][0]:.2f} s" if got \
            else "no items expected, none reached"
        skipped = sorted(set(range(max(expected, default=-1) + 1)) - set(expected)) if spec == "all" else []
        if skipped:
            detail += f" (the navigation items; DO item{'s' if len(skipped) > 1 else ''} {skipped} not reported)"
    else:
        missing = [s for s in expected if s not in got]
        detail = (f"reached {got} (at " + ", ".join(f"{times[s]:.2f}" for s in got) + " s), "
                  f"expected {expected}" + (f": item {missing[0]} never reached" if missing else ": out of order"))
    return CheckResult("items_reached", ok, detail, got, expected, rec.reached[-1][0] if rec.reached else None)


def check_path_deviation(spec, f: _Flight) -> CheckResult:
    """The largest distance to the planned path while in AUTO.MISSION (elsewhere the path does not apply)."""
    pos = f.pos
    mask = np.array([_mode_at(f.rec, t) == "AUTO.MISSION" for t in pos[:, 0]], dtype=bool) if len(pos) else \
        np.zeros(0, bool)
    if len(f.path) < 2 or not mask.any():
        return CheckResult("path_deviation", False, "no position samples in AUTO.MISSION to compare")
    d = _dist_to_polyline(pos[mask, 1:4], np.array(f.path))
    i = int(np.argmax(d))
    t = float(pos[mask, 0][i])
    v = float(d[i])
    ok = v <= spec.max_m
    return CheckResult("path_deviation", ok, f"max distance to the planned path {v:.3f} m at t = {t:.2f} s "
                       f"({'<=' if ok else '>'} {spec.max_m:g} m)", round(v, 4), spec.max_m, t)


def check_landed_disarmed(spec, f: _Flight) -> CheckResult:
    """Landed and disarmed by ``by_s``: the later of the last disarm and the last on-ground report."""
    rec = f.rec
    t_ok = None
    if rec.armed and not rec.armed[-1][1]:
        t_dis = rec.armed[-1][0]
        landed = [t for t, s in rec.landed if s == M.MAV_LANDED_STATE_ON_GROUND]
        t_ok = max(t_dis, max(landed)) if landed else None
    by = spec.by_s
    ok = t_ok is not None and t_ok <= by
    detail = (f"landed and disarmed at t = {t_ok:.2f} s ({'<=' if ok else '>'} {by:g} s)" if t_ok is not None
              else f"not landed and disarmed by the end (t = {f.t_end:.2f} s; limit {by:g} s)")
    return CheckResult("landed_disarmed", ok, detail, None if t_ok is None else round(t_ok, 3), by, t_ok)


def check_failsafe(spec, f: _Flight) -> CheckResult:
    """The failsafe expected (or none), from the STATUSTEXTs and the HEARTBEAT's mode."""
    return _failsafe(spec, f.rec, f.timeline)


def check_max_tilt(spec, f: _Flight) -> CheckResult:
    """The largest tilt (the angle of the body z axis from the vertical) against ``spec`` [deg]."""
    att = f.att
    if not len(att):
        return CheckResult("max_tilt", False, "no ATTITUDE received")
    tilt = np.degrees(np.arccos(np.clip(np.cos(att[:, 1]) * np.cos(att[:, 2]), -1, 1)))
    i = int(np.argmax(tilt))
    v, t = float(tilt[i]), float(att[i, 0])
    ok = v <= spec
    return CheckResult("max_tilt", ok, f"max tilt {v:.2f} deg at t = {t:.2f} s "
                       f"({'<=' if ok else '>'} {spec:g} deg)", round(v, 3), spec, t)


def check_max_rate(spec, f: _Flight) -> CheckResult:
    """The largest body rate on any axis against ``deg_s``, or a fraction of the design rate bound."""
    limit = spec.deg_s if spec.deg_s else math.degrees(DESIGN_RATE_BOUND) * spec.design_fraction
    att = f.att
    if not len(att):
        return CheckResult("max_rate", False, "no ATTITUDE received")
    rates = np.degrees(np.abs(att[:, 4:7])).max(axis=1)
    i = int(np.argmax(rates))
    v, t = float(rates[i]), float(att[i, 0])
    ok = v <= limit
    return CheckResult("max_rate", ok, f"max body rate {v:.2f} deg/s at t = {t:.2f} s "
                       f"({'<=' if ok else '>'} {limit:.1f} deg/s)", round(v, 3), round(limit, 3), t)


def check_final_position(spec, f: _Flight) -> CheckResult:
    """The last LOCAL_POSITION_NED's distance (3-D) from home, or from the named point, against ``within_m``."""
    if not len(f.pos):
        return CheckResult("final_position", False, "no LOCAL_POSITION_NED received")
    last = f.pos[-1]
    ref, where = np.zeros(3), "home"
    if spec.point:
        p = f.sc.points[spec.point]
        ref, where = np.array([p.north, p.east, -p.alt]), f"point {spec.point}"
    v = float(np.linalg.norm(last[1:4] - ref))
    ok = v <= spec.within_m
    return CheckResult("final_position", ok, f"final position {v:.3f} m from {where} at t = {last[0]:.2f} s "
                       f"(N {last[1]:.2f}, E {last[2]:.2f}, D {last[3]:.2f}; "
                       f"{'<=' if ok else '>'} {spec.within_m:g} m)",
                       round(v, 4), spec.within_m, float(last[0]))


def check_min_altitude(spec, f: _Flight) -> CheckResult:
    """The lowest altitude from the first in-air report to the next landing (take-off and landing excluded)."""
    rec, pos = f.rec, f.pos
    t_up = next((t for t, s in rec.landed if s == M.MAV_LANDED_STATE_IN_AIR), None)
    t_land = next((t for t, s in rec.landed if t_up is not None and t > t_up and s != M.MAV_LANDED_STATE_IN_AIR),
                  f.t_end)
    sel = (pos[:, 0] >= (t_up or math.inf)) & (pos[:, 0] < t_land) if len(pos) else np.zeros(0, bool)
    if not sel.any():
        return CheckResult("min_altitude", False, "never in the air (EXTENDED_SYS_STATE)")
    alt = -pos[sel, 3]
    i = int(np.argmin(alt))
    v, t = float(alt[i]), float(pos[sel, 0][i])
    ok = v >= spec
    return CheckResult("min_altitude", ok, f"lowest altitude in the air {v:.3f} m at t = {t:.2f} s "
                       f"({'>=' if ok else '<'} {spec:g} m)", round(v, 4), spec, t)


def check_statustext(spec, f: _Flight) -> CheckResult:
    """No STATUSTEXT at ``worst`` severity or worse, except those matching an ``allow`` pattern."""
    rec = f.rec
    worst = SEVERITIES.index(spec.worst)
    bad = [(t, s, txt) for t, s, txt in rec.texts if s <= worst and not any(re.search(p, txt) for p in spec.allow)]
    ok = not bad
    detail = (f"no STATUSTEXT at {spec.worst} or worse" + (f" but the allowed ({len(rec.texts)} texts in all)"
                                                             if spec.allow else "")) if ok else \
        "; ".join(f"t = {t:.2f} s {SEVERITIES[s]}: {txt!r}" for t, s, txt in bad[:4])
    return CheckResult("statustext", ok, detail, len(bad), 0, bad[0][0] if bad else None)


def _window_start(f: _Flight, event: str | None) -> tuple[float | None, str]:
    """The time a check's window opens: the named event's, else the first arming's."""
    if event:
        return f.timeline.fired.get(event), f"event {event}"
    t = next((t for t, armed in f.rec.armed if armed), None)
    return t, "arming"


def check_mode_changes(spec, f: _Flight) -> CheckResult:
    """The modes of the HEARTBEAT from `HEARTBEAT_SETTLE_S` after the event (or the first
    arming; the time for that event's own mode change to show) to the end: one mode
    (``none``), or only modes of ``only``."""
    t0, what = _window_start(f, spec.after_event)
    if t0 is None:
        return CheckResult("mode_changes", False, f"{what} never happened: no window to check")
    t0 += HEARTBEAT_SETTLE_S
    seen = [(t0, _mode_at(f.rec, t0))] + [(t, m) for t, m in f.rec.modes if t > t0]
    modes = list(dict.fromkeys(m for _, m in seen))
    allowed = [seen[0][1]] if spec.none else [parse_mode(m) for m in spec.only]
    bad = [(t, m) for t, m in seen if (m != seen[0][1] if spec.none else parse_mode(m) not in allowed)]
    ok = not bad
    since = f"from t = {t0:.2f} s ({what} + {HEARTBEAT_SETTLE_S:g} s)"
    if ok:
        detail = (f"mode {seen[0][1]} throughout, {since}" if spec.none
                  else f"modes {modes} {since}, all in {list(spec.only)}")
    else:
        t, m = bad[0]
        detail = (f"mode changed {seen[0][1]} -> {m} at t = {t:.2f} s, {since}" if spec.none
                  else f"mode {m} at t = {t:.2f} s is not in {list(spec.only)} (modes {modes} {since})")
    return CheckResult("mode_changes", ok, detail, modes, [seen[0][1]] if spec.none else list(spec.only),
                       bad[0][0] if bad else None)


def check_braking(spec, f: _Flight) -> CheckResult:
    """After the event: u the horizontal direction of travel at it, p0 the position then, p_h the
    position `settle_s` later. Braking distance (p_h - p0) . u; overshoot the largest
    (p - p_h) . u in between (how far it went past where it held)."""
    t0 = f.timeline.fired.get(spec.after_event)
    limits = [spec.max_distance_m, spec.max_overshoot_m]
    if t0 is None:
        return CheckResult("braking", False, f"event {spec.after_event} never fired", None, limits)
    pos = f.pos
    sel = (pos[:, 0] >= t0) & (pos[:, 0] <= t0 + spec.settle_s) if len(pos) else np.zeros(0, bool)
    if sel.sum() < 2:
        return CheckResult("braking", False, f"no positions in the {spec.settle_s:g} s after {spec.after_event}",
                           None, limits)
    win = pos[sel]
    v0 = win[0, 4:6]
    speed = float(np.linalg.norm(v0))
    if speed < 0.1:
        return CheckResult("braking", False, f"not moving at event {spec.after_event} (t = {t0:.2f} s, "
                           f"{speed:.3f} m/s): nothing to brake", None, limits)
    u = v0 / speed
    along = (win[:, 1:3] - win[0, 1:3]) @ u
    dist = float(along[-1])
    over = float(max(0.0, (along - along[-1]).max()))
    i = int(np.argmax(along))
    ok = (spec.max_distance_m is None or dist <= spec.max_distance_m) and \
        (spec.max_overshoot_m is None or over <= spec.max_overshoot_m)

    def cmp(v, lim):
        return "" if lim is None else f" ({'<=' if v <= lim else '>'} {lim:g} m)"
    detail = (f"from {speed:.2f} m/s at t = {t0:.2f} s: braking distance {dist:.3f} m{cmp(dist, spec.max_distance_m)}, "
              f"overshoot {over:.3f} m at t = {win[i, 0]:.2f} s{cmp(over, spec.max_overshoot_m)}")
    return CheckResult("braking", ok, detail, [round(dist, 4), round(over, 4)], limits, t0)


def check_altitude_overshoot(spec, f: _Flight) -> CheckResult:
    """The highest altitude above the target (`target_m`, default the highest commanded)."""
    target = spec.target_m if spec.target_m is not None else f.commanded_alt
    if target is None:
        return CheckResult("altitude_overshoot", False, "no altitude commanded: give target_m")
    if not len(f.pos):
        return CheckResult("altitude_overshoot", False, "no LOCAL_POSITION_NED received")
    i = int(np.argmin(f.pos[:, 3]))
    top, t = float(-f.pos[i, 3]), float(f.pos[i, 0])
    v = top - target
    ok = v <= spec.max_m
    return CheckResult("altitude_overshoot", ok, f"highest altitude {top:.3f} m at t = {t:.2f} s: {v:.3f} m above "
                       f"the target {target:g} m ({'<=' if ok else '>'} {spec.max_m:g} m)", round(v, 4), spec.max_m, t)


def check_time_to_item(spec, f: _Flight) -> CheckResult:
    """Mission item `item` reached (MISSION_ITEM_REACHED) within `max_s` of the first AUTO.MISSION."""
    t0 = next((t for t, m in f.rec.modes if m and parse_mode(m) == parse_mode("AUTO.MISSION")), None)
    t_item = next((t for t, seq in f.rec.reached if seq == spec.item), None)
    if t0 is None:
        return CheckResult("time_to_item", False, "never in AUTO.MISSION", None, spec.max_s)
    if t_item is None:
        return CheckResult("time_to_item", False, f"item {spec.item} never reached (mission from t = {t0:.2f} s; "
                           f"limit {spec.max_s:g} s)", None, spec.max_s)
    dt = t_item - t0
    ok = dt <= spec.max_s
    return CheckResult("time_to_item", ok, f"item {spec.item} reached at t = {t_item:.2f} s, {dt:.2f} s after the "
                       f"mission's start ({'<=' if ok else '>'} {spec.max_s:g} s)", round(dt, 3), spec.max_s, t_item)


def check_position_hold(spec, f: _Flight) -> CheckResult:
    """The largest distance (3-D) of LOCAL_POSITION_NED from the named point between from_s and to_s."""
    pos = f.pos
    mask = (pos[:, 0] >= spec.from_s) & (pos[:, 0] <= spec.to_s) if len(pos) else np.zeros(0, bool)
    if not mask.any():
        return CheckResult("position_hold", False, f"no LOCAL_POSITION_NED between {spec.from_s:g} and "
                                                   f"{spec.to_s:g} s")
    p = f.sc.points[spec.point]
    d = np.linalg.norm(pos[mask, 1:4] - np.array([p.north, p.east, -p.alt]), axis=1)
    i = int(np.argmax(d))
    v, t = float(d[i]), float(pos[mask, 0][i])
    ok = v <= spec.within_m
    return CheckResult("position_hold", ok, f"max distance from point {spec.point} {v:.3f} m at t = {t:.2f} s "
                       f"over {spec.from_s:g}-{spec.to_s:g} s ({'<=' if ok else '>'} {spec.within_m:g} m)",
                       round(v, 4), spec.within_m, t)


_CHECKS = {
    "items_reached": check_items_reached,
    "path_deviation": check_path_deviation,
    "landed_disarmed": check_landed_disarmed,
    "failsafe": check_failsafe,
    "max_tilt_deg": check_max_tilt,
    "max_rate": check_max_rate,
    "final_position": check_final_position,
    "min_altitude_m": check_min_altitude,
    "statustext": check_statustext,
    "mode_changes": check_mode_changes,
    "braking": check_braking,
    "altitude_overshoot": check_altitude_overshoot,
    "time_to_item": check_time_to_item,
    "position_hold": check_position_hold,
}
"""Each field of `Checks` and its check, in the order of the results (a field left None is not checked)."""


def run_checks(sc: Scenario, rec: Record, path, timeline, t_end: float, reported=(),
               commanded_alt: float | None = None) -> list[CheckResult]:
    """The results of the scenario's checks on what the ground station received.

    Parameters
    ----------
    sc : Scenario
        The scenario; its ``checks`` say which checks run and their limits.
    rec : Record
        The MAVLink the ground station received.
    path : list
        The planned path, NED points [m] (for ``path_deviation``).
    timeline
        The scenario's events, with the time each fired (for ``failsafe``'s ``after_event``).
    t_end : float
        The simulation time the run ended [s].
    reported : list of int
        The mission's navigation items, those MISSION_ITEM_REACHED reports (``items_reached: all``).
    commanded_alt : float or None
        The highest altitude commanded [m above home] (``altitude_overshoot``'s default target).

    Returns
    -------
    list of CheckResult
        ``timeline`` (every event that is not optional fired) first, then one per check set, in
        the order of `_CHECKS`; ``statustext`` always (it has a default).
    """
    flight = _Flight(rec, np.array(rec.attitude) if rec.attitude else np.zeros((0, 7)),
                     np.array(rec.position) if rec.position else np.zeros((0, 7)), path, timeline, t_end,
                     list(reported), commanded_alt, sc)
    return [check_timeline(flight)] + [check(getattr(sc.checks, field), flight) for field, check in _CHECKS.items()
                                       if getattr(sc.checks, field) is not None]


def _failsafe(fs, rec: Record, timeline) -> CheckResult:
    found = {}
    for kind, pat in FAILSAFE_TEXTS.items():
        for t, _s, txt in rec.texts:
            if re.search(pat, txt):
                found.setdefault(kind, t)
    if fs.none:
        ok = not found
        detail = "no failsafe" if ok else "unexpected failsafe: " + ", ".join(f"{k} at t = {t:.2f} s"
                                                                           for k, t in found.items())
        return CheckResult("failsafe", ok, detail, sorted(found), [], min(found.values()) if found else None)
    t0 = timeline.fired.get(fs.after_event, None) if fs.after_event else 0.0
    t = found.get(fs.expect)
    if t0 is None:
        return CheckResult("failsafe", False, f"event {fs.after_event!r} never fired", None, fs.within_s)
    if t is None:
        return CheckResult("failsafe", False, f"expected {fs.expect} within {fs.within_s} s of "
                           f"{fs.after_event or 't = 0'} (t = {t0:.2f} s); none came "
                           f"(seen: {sorted(found) or 'none'})", None, fs.within_s)
    dt = t - t0
    ok = dt >= 0 and (fs.within_s is None or dt <= fs.within_s)
    detail = f"{fs.expect} at t = {t:.2f} s, {dt:.2f} s after {fs.after_event or 't = 0'}"
    if fs.within_s is not None:
        detail += f" ({'<=' if ok else '>'} {fs.within_s:g} s)"
    if fs.mode:
        want = parse_mode(fs.mode)
        t_mode = next((tm for tm, m in rec.modes if tm >= t - 0.05 and m and parse_mode(m) == want), None)
        if t_mode is None:
            ok = False
            detail += f"; mode {fs.mode} never entered after it (modes: {[m for _, m in rec.modes]})"
        else:
            detail += f"; {fs.mode} at t = {t_mode:.2f} s"
    return CheckResult("failsafe", ok, detail, round(dt, 3), fs.within_s, t)
