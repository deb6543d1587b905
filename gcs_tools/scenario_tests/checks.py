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
"""The design polytope's rate bound [rad/s] (`autopilot.attitude_model.rate_vertices`)."""

FAILSAFE_TEXTS = {
    "gcs_lost": r"GCS connection lost",
    "offboard_lost": r"offboard setpoints lost",
    "sensor_lost": r"sensor data lost",
    "attitude_failure": r"Attitude failure",
    "termination": r"Flight termination",
    "motor_failure": r"[Mm]otor \d* ?fail|motor failure",
}
"""STATUSTEXT patterns of each failsafe (PX4's wording)."""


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


def run_checks(sc: Scenario, rec: Record, path, timeline, t_end: float, n_items: int = 0) -> list[CheckResult]:
    c = sc.checks
    out: list[CheckResult] = []
    att = np.array(rec.attitude) if rec.attitude else np.zeros((0, 7))
    pos = np.array(rec.position) if rec.position else np.zeros((0, 7))

    if c.items_reached is not None:
        expected = list(range(n_items)) if c.items_reached == "all" else list(c.items_reached)
        got = [seq for _, seq in rec.reached]
        times = {seq: t for t, seq in rec.reached}
        ok = got == expected
        if ok:
            detail = f"items {got} reached in order, the last at t = {rec.reached[-1][0]:.2f} s" if got \
                else "no items expected, none reached"
        else:
            missing = [s for s in expected if s not in got]
            detail = (f"reached {got} (at " + ", ".join(f"{times[s]:.2f}" for s in got) + " s), "
                      f"expected {expected}" + (f": item {missing[0]} never reached" if missing else ": out of order"))
        out.append(CheckResult("items_reached", ok, detail, got, expected,
                               rec.reached[-1][0] if rec.reached else None))

    if c.path_deviation is not None:
        mask = np.array([_mode_at(rec, t) == "AUTO.MISSION" for t in pos[:, 0]], dtype=bool) if len(pos) else \
            np.zeros(0, bool)
        if len(path) < 2 or not mask.any():
            out.append(CheckResult("path_deviation", False, "no position samples in AUTO.MISSION to compare"))
        else:
            d = _dist_to_polyline(pos[mask, 1:4], np.array(path))
            i = int(np.argmax(d))
            t = float(pos[mask, 0][i])
            v = float(d[i])
            ok = v <= c.path_deviation.max_m
            out.append(CheckResult("path_deviation", ok, f"max distance to the planned path {v:.3f} m at t = {t:.2f} s "
                                   f"({'<=' if ok else '>'} {c.path_deviation.max_m:g} m)", round(v, 4),
                                   c.path_deviation.max_m, t))

    if c.landed_disarmed is not None:
        t_ok = None
        if rec.armed and not rec.armed[-1][1]:
            t_dis = rec.armed[-1][0]
            landed = [t for t, s in rec.landed if s == M.MAV_LANDED_STATE_ON_GROUND]
            t_ok = max(t_dis, max(landed)) if landed else None
        by = c.landed_disarmed.by_s
        ok = t_ok is not None and t_ok <= by
        detail = (f"landed and disarmed at t = {t_ok:.2f} s ({'<=' if ok else '>'} {by:g} s)" if t_ok is not None
                  else f"not landed and disarmed by the end (t = {t_end:.2f} s; limit {by:g} s)")
        out.append(CheckResult("landed_disarmed", ok, detail, None if t_ok is None else round(t_ok, 3), by, t_ok))

    if c.failsafe is not None:
        out.append(_failsafe(c.failsafe, rec, timeline))

    if c.max_tilt_deg is not None:
        if len(att):
            tilt = np.degrees(np.arccos(np.clip(np.cos(att[:, 1]) * np.cos(att[:, 2]), -1, 1)))
            i = int(np.argmax(tilt))
            v, t = float(tilt[i]), float(att[i, 0])
            ok = v <= c.max_tilt_deg
            out.append(CheckResult("max_tilt", ok, f"max tilt {v:.2f} deg at t = {t:.2f} s "
                                   f"({'<=' if ok else '>'} {c.max_tilt_deg:g} deg)", round(v, 3), c.max_tilt_deg, t))
        else:
            out.append(CheckResult("max_tilt", False, "no ATTITUDE received"))

    if c.max_rate is not None:
        limit = c.max_rate.deg_s if c.max_rate.deg_s else math.degrees(DESIGN_RATE_BOUND) * c.max_rate.design_fraction
        if len(att):
            rates = np.degrees(np.abs(att[:, 4:7])).max(axis=1)
            i = int(np.argmax(rates))
            v, t = float(rates[i]), float(att[i, 0])
            ok = v <= limit
            out.append(CheckResult("max_rate", ok, f"max body rate {v:.2f} deg/s at t = {t:.2f} s "
                                   f"({'<=' if ok else '>'} {limit:.1f} deg/s)", round(v, 3), round(limit, 3), t))
        else:
            out.append(CheckResult("max_rate", False, "no ATTITUDE received"))

    if c.final_position is not None:
        if len(pos):
            last = pos[-1]
            v = float(np.linalg.norm(last[1:4]))
            ok = v <= c.final_position.within_m
            out.append(CheckResult("final_position", ok, f"final position {v:.3f} m from home at t = {last[0]:.2f} s "
                                   f"(N {last[1]:.2f}, E {last[2]:.2f}, D {last[3]:.2f}; "
                                   f"{'<=' if ok else '>'} {c.final_position.within_m:g} m)",
                                   round(v, 4), c.final_position.within_m, float(last[0])))
        else:
            out.append(CheckResult("final_position", False, "no LOCAL_POSITION_NED received"))

    if c.min_altitude_m is not None:
        t_up = next((t for t, s in rec.landed if s == M.MAV_LANDED_STATE_IN_AIR), None)
        t_land = next((t for t, s in rec.landed if t_up is not None and t > t_up and s != M.MAV_LANDED_STATE_IN_AIR),
                      t_end)
        sel = (pos[:, 0] >= (t_up or math.inf)) & (pos[:, 0] < t_land) if len(pos) else np.zeros(0, bool)
        if sel.any():
            alt = -pos[sel, 3]
            i = int(np.argmin(alt))
            v, t = float(alt[i]), float(pos[sel, 0][i])
            ok = v >= c.min_altitude_m
            out.append(CheckResult("min_altitude", ok, f"lowest altitude in the air {v:.3f} m at t = {t:.2f} s "
                                   f"({'>=' if ok else '<'} {c.min_altitude_m:g} m)", round(v, 4), c.min_altitude_m, t))
        else:
            out.append(CheckResult("min_altitude", False, "never in the air (EXTENDED_SYS_STATE)"))

    st = c.statustext
    worst = SEVERITIES.index(st.worst)
    bad = [(t, s, txt) for t, s, txt in rec.texts if s <= worst and not any(re.search(p, txt) for p in st.allow)]
    ok = not bad
    detail = (f"no STATUSTEXT at {st.worst} or worse" + (f" but the allowed ({len(rec.texts)} texts in all)"
                                                           if st.allow else "")) if ok else \
        "; ".join(f"t = {t:.2f} s {SEVERITIES[s]}: {txt!r}" for t, s, txt in bad[:4])
    out.append(CheckResult("statustext", ok, detail, len(bad), 0, bad[0][0] if bad else None))
    return out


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
