"""``gcs demo``: a square mission flown over MAVLink against a SITL child process, with plots.

The demo starts ``python -m gcs_tools.standalone`` as a child process on free loopback ports (its
GCS link to a port the OS chose for us, its API link to another free port, so a running
QGroundControl or MAVSDK on 14550 / 14540 never sees it), connects with
:class:`~gcs_tools.link.MavlinkLink`, reads a few parameters, uploads the mission

    0 NAV_TAKEOFF  to 10 m above home
    1 NAV_WAYPOINT 20 m North          (10 m)
    2 NAV_WAYPOINT 20 m North, 20 m East
    3 NAV_WAYPOINT 20 m East
    4 NAV_RETURN_TO_LAUNCH             (the square's fourth side, then the landing)

switches to AUTO.MISSION, arms, prints progress, waits for the landing and the disarm, stops
the child (always, also on Ctrl-C or an error) and writes PNG plots of the flown path, the
telemetry (.npz), the mission (QGC WPL 110) and the child's log into the output folder.

Flight logs: the child writes its logs as any vehicle does (``--log-dir OUT/logs``, emptied
first: a .ulg + .tlog pair per arming in ``YYYY-MM-DD/HH_MM_SS.*``); once it has stopped, the
demo moves the newest pair to ``OUT/flight.ulg`` and ``OUT/flight.tlog`` (Flight Review,
PlotJuggler, MAVExplorer, ``gcs plot``) and removes the folder, so repeated demos do not pile
up logs (about 55 MB a flight: quadpilot's topics at 1 kHz).

Frames: local NED [m] about the vehicle's boot home (MAVLink's LOCAL_POSITION_NED); the
mission travels in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, as QGroundControl sends it.
"""
from __future__ import annotations

import contextlib
import math
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from gcs_tools.demo_args import CONTROLLER_WHY, DEFAULT_CONTROLLER, add_parser  # noqa: F401 (re-exported)
from gcs_tools.launcher import die_with_parent
from gcs_tools.link import LinkError, LinkTimeout, MavlinkLink, PlanItem, Telemetry, mode_name, ned_to_global, write_wpl
from quadwire.transport import free_port

__all__ = ["DEFAULT_CONTROLLER", "CONTROLLER_WHY", "DemoWaypoint", "demo_waypoints", "demo_plan",
           "closest_approach", "peak_tilt", "TiltWatch", "SitlProcess", "ProgressPrinter", "run_demo", "cmd_demo",
           "add_parser", "plot_top_view", "plot_altitude"]

MAX_TILT_DEG = 20.0
"""Largest tilt (body z axis against the vertical) of a clean demo flight [deg]: the square is
flown below 5 deg; beyond 20 the vehicle is tumbling (ATTITUDE at 20 Hz catches a tumble at
touchdown only part of the way over, so the bound sits well below "upside down")."""
SIDE_M = 20.0
"""Side of the demo square [m]."""
ALTITUDE_M = 10.0
"""Mission altitude above home [m]."""
PATH_TOLERANCE_M = 3.0
"""The flown top-view path must pass this close to every waypoint [m], or the demo fails."""
MISSION_SIM_BUDGET_S = 400.0
"""Simulation time the mission may take before the demo gives up [s] (it needs about 150)."""
PROGRESS_EVERY_S = 10.0
"""Simulation time between progress lines [s]."""


class DemoError(RuntimeError):
    """The demo failed; the message says how."""


# =============================================================================================
# Pure: the mission
# =============================================================================================
@dataclass(frozen=True)
class DemoWaypoint:
    """A mission item of the demo in local NED [m] (about the boot home = the local origin)."""

    label: str
    command: int
    north_m: float
    east_m: float
    down_m: float


def demo_waypoints(side_m: float = SIDE_M, altitude_m: float = ALTITUDE_M) -> list[DemoWaypoint]:
    """Take-off, three corners of a square, RTL (which flies the fourth side home and lands)."""
    d = -altitude_m
    return [DemoWaypoint("takeoff", M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, d),
            DemoWaypoint("corner N", M.MAV_CMD_NAV_WAYPOINT, side_m, 0.0, d),
            DemoWaypoint("corner NE", M.MAV_CMD_NAV_WAYPOINT, side_m, side_m, d),
            DemoWaypoint("corner E", M.MAV_CMD_NAV_WAYPOINT, 0.0, side_m, d),
            DemoWaypoint("RTL", M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0)]


def demo_plan(waypoints, origin) -> list[PlanItem]:
    """Mission items of `waypoints` in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT about `origin`
    (:class:`autopilot.frames.GeodeticOrigin` of the local NED origin; home is there, so the
    relative altitude is -down)."""
    items = []
    for wp in waypoints:
        if wp.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            items.append(PlanItem(wp.command, M.MAV_FRAME_MISSION, param4=0.0))
            continue
        lat, lon, _ = ned_to_global(wp.north_m, wp.east_m, 0.0, origin)
        # NAV_WAYPOINT: no hold, default acceptance radius (NAV_ACC_RAD), yaw unchanged.
        items.append(PlanItem(wp.command, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, -wp.down_m))
    return items


def closest_approach(position_ned: np.ndarray, waypoints) -> np.ndarray:
    """Smallest horizontal distance [m] of a flown path to each waypoint (top view).

    Parameters
    ----------
    position_ned : ndarray, shape (n, >= 3)
        Columns (north, east, down) [m] (or LOCAL_POSITION_NED rows with time first: pass
        ``rows[:, 1:4]``).
    waypoints : sequence of DemoWaypoint
    """
    p = np.asarray(position_ned, dtype=float)[:, :2]
    if len(p) == 0:
        return np.full(len(waypoints), np.inf)
    return np.array([np.hypot(p[:, 0] - w.north_m, p[:, 1] - w.east_m).min() for w in waypoints])


def peak_tilt(attitude: np.ndarray) -> tuple[float, float]:
    """Largest tilt [deg] and its time [s] of ATTITUDE rows ``(t_s, roll, pitch, ...)``.

    The tilt is the angle between the body z axis and the vertical, ``acos(cos(roll) cos(pitch))``
    for ZYX Euler angles (independent of yaw).
    """
    a = np.asarray(attitude, dtype=float)
    if len(a) == 0:
        return 0.0, math.nan
    tilt = np.degrees(np.arccos(np.clip(np.cos(a[:, 1]) * np.cos(a[:, 2]), -1.0, 1.0)))
    i = int(np.argmax(tilt))
    return float(tilt[i]), float(a[i, 0])


class TiltWatch:
    """A link listener that raises :class:`DemoError` as soon as an ATTITUDE shows a tilt above
    `max_tilt_deg`: a tumbling vehicle may never be detected as landed (with the LMI design some
    touchdowns bounce on for minutes), so the demo stops at once instead of timing out.

    Parameters
    ----------
    max_tilt_deg : float
    context : callable
        ``context() -> str``, appended to the message (where the flight stood).
    """

    def __init__(self, max_tilt_deg: float = None, context=lambda: ""):
        self.max_tilt_deg = MAX_TILT_DEG if max_tilt_deg is None else max_tilt_deg
        self.context = context

    def __call__(self, msg) -> None:
        if msg.get_type() != "ATTITUDE":
            return
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
        if tilt > self.max_tilt_deg:
            raise DemoError(f"the vehicle tumbled: tilt {tilt:.0f} deg at t {msg.time_boot_ms * 1e-3:.2f} s"
                            f"{self.context()}")


# =============================================================================================
# Pure: progress lines
# =============================================================================================
class ProgressPrinter:
    """Progress lines from the vehicle's messages: every `every_s` of simulation time (time,
    mode, armed, NED position), each MISSION_ITEM_REACHED and each STATUSTEXT.

    Parameters
    ----------
    emit : callable
        ``emit(line)``.
    labels : sequence of str
        Names of the mission items by index.
    every_s : float
        Simulation time between periodic lines [s].
    t_start_s : float
        Simulation time now [s]; the first periodic line comes `every_s` later (so it never
        shows a state older than the link's).
    """

    def __init__(self, emit, labels=(), every_s: float = PROGRESS_EVERY_S, t_start_s: float = 0.0):
        self.emit = emit
        self.labels = list(labels)
        self.every_s = every_s
        self.t_s = t_start_s
        self.mode = ""
        self.armed = False
        self.ned = (math.nan, math.nan, math.nan)
        self._next_line = t_start_s + every_s
        self.reached: list[int] = []

    def _pos(self) -> str:
        n, e, d = self.ned
        return f"N {n:7.2f} E {e:7.2f} D {d:7.2f} m"

    def __call__(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.mode = mode_name(msg.custom_mode)
            self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "LOCAL_POSITION_NED":
            self.t_s = msg.time_boot_ms * 1e-3
            self.ned = (msg.x, msg.y, msg.z)
            if self.t_s >= self._next_line:
                self._next_line = self.t_s + self.every_s
                state = "armed" if self.armed else "disarmed"
                self.emit(f"t {self.t_s:6.1f} s  {self.mode:13s} {state:8s} {self._pos()}")
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append(msg.seq)
            label = self.labels[msg.seq] if 0 <= msg.seq < len(self.labels) else "?"
            self.emit(f"t {self.t_s:6.1f} s  MISSION_ITEM_REACHED {msg.seq} ({label}) at {self._pos()}")
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
            self.emit(f"t {self.t_s:6.1f} s  vehicle: {text.rstrip(chr(0))}")


# =============================================================================================
# The SITL child process
# =============================================================================================
class SitlProcess:
    """``python -m gcs_tools.standalone`` as a child process; a context manager that always stops it.

    Parameters
    ----------
    speed : float
        Speed factor (simulation seconds per wall-clock second).
    controller : {"lmi", "ekf_lqr"}
    gcs_port, api_port : int
        Loopback ports the vehicle's GCS and API links send to (passed explicitly).
    log_path : Path
        The child's stdout and stderr.
    extra : sequence of str
        More arguments for the server.
    log_dir : Path, optional
        The server's flight-log folder (emptied first; absolute, the child runs elsewhere);
        None: no logs.
    """

    def __init__(self, speed: float, controller: str, gcs_port: int, api_port: int, log_path: Path,
                 extra=(), log_dir: Path | None = None):
        self.log_dir = None if log_dir is None else Path(log_dir).resolve()
        logs = ["--no-log"] if self.log_dir is None else ["--log-dir", str(self.log_dir)]
        self.cmd = [sys.executable, "-m", "gcs_tools.standalone", "--speed", f"{speed:g}", "--controller", controller,
                    "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}", *logs, *extra]
        self.log_path = Path(log_path)
        self.proc: subprocess.Popen | None = None
        self._log = None

    def start(self) -> SitlProcess:
        if self.log_dir is not None:
            shutil.rmtree(self.log_dir, ignore_errors=True)
        self._log = open(self.log_path, "w")
        # The folder above gcs_tools holds sitl/ in a checkout and in an installed tree alike.
        cwd = Path(__file__).resolve().parents[1]
        self.proc = subprocess.Popen(self.cmd, cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL,
                                     preexec_fn=die_with_parent if sys.platform.startswith("linux") else None)
        return self

    def log_tail(self, lines: int = 8) -> str:
        with contextlib.suppress(OSError):
            if self._log is not None:
                self._log.flush()
            return "\n".join(self.log_path.read_text().splitlines()[-lines:])
        return ""

    def check(self) -> None:
        """Raise DemoError if the child has exited (used as the link's check)."""
        if self.proc is not None and self.proc.poll() is not None:
            raise DemoError(f"the SITL process exited with code {self.proc.returncode}; "
                            f"its log {self.log_path}:\n{self.log_tail()}")

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM (the server stops at its next step boundary), SIGKILL after `timeout_s`."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.returncode

    def __enter__(self) -> SitlProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


# =============================================================================================
# Plots
# =============================================================================================
def _plots():
    """`gcs_tools.plots` (matplotlib on the Agg backend), imported only when a plot is made."""
    from gcs_tools import plots
    return plots


def draw_top_view(ax, position: np.ndarray, waypoints=(), reached_ned=()) -> None:
    """Flown path (East right, North up) with the waypoints; `position` rows are
    LOCAL_POSITION_NED ``(t_s, north, east, down, ...)``."""
    if len(position):
        ax.plot(position[:, 2], position[:, 1], lw=1.3, label="flown")
    wps = [w for w in waypoints if w.command != M.MAV_CMD_NAV_RETURN_TO_LAUNCH]
    if wps:
        ax.plot([w.east_m for w in wps], [w.north_m for w in wps], "ks", mfc="none", ms=9, label="waypoints")
        for i, w in enumerate(waypoints):
            if w.command != M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                ax.annotate(f"{i} {w.label}", (w.east_m, w.north_m), textcoords="offset points",
                            xytext=(6, 6), fontsize=8)
    for _seq, (n, e, _d) in reached_ned:
        ax.plot(e, n, "r.", ms=7)
    ax.plot([], [], "r.", label="MISSION_ITEM_REACHED")
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def draw_altitude(ax, position: np.ndarray, waypoints=(), reached=()) -> None:
    """Altitude (-down) [m] against simulation time, waypoint altitudes dashed, each
    MISSION_ITEM_REACHED as a vertical line."""
    if len(position):
        ax.plot(position[:, 0], -position[:, 3], lw=1.3, label="altitude (-D)")
    alts = sorted({-w.down_m for w in waypoints if w.command != M.MAV_CMD_NAV_RETURN_TO_LAUNCH})
    for i, alt in enumerate(alts):
        ax.axhline(alt, color="k", ls="--", lw=0.8, label="waypoint altitude" if i == 0 else None)
    for i, (t, seq) in enumerate(reached):
        ax.axvline(t, color="r", ls=":", lw=0.8, label="MISSION_ITEM_REACHED" if i == 0 else None)
        ax.annotate(f"{int(seq)}", (t, 0), textcoords="offset points", xytext=(2, 2), fontsize=8, color="r")
    ax.set_xlabel("simulation time [s]")
    ax.set_ylabel("altitude above the origin [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _reached_positions(arrays) -> list:
    pos, reached = arrays["position"], arrays["reached"]
    out = []
    for t, seq in reached:
        if len(pos):
            i = min(np.searchsorted(pos[:, 0], t), len(pos) - 1)
            out.append((int(seq), tuple(pos[i, 1:4])))
    return out


def plot_top_view(arrays: dict, path: Path, waypoints=(), title: str = "") -> Path:
    """PNG of the top view (:func:`draw_top_view`) of :meth:`Telemetry.arrays`."""
    plots = _plots()
    fig, ax = plots.plt.subplots(figsize=(6, 6))
    draw_top_view(ax, arrays["position"], waypoints, _reached_positions(arrays))
    ax.set_title(title or "flown path, top view")
    return plots.save_png(fig, path)


def plot_altitude(arrays: dict, path: Path, waypoints=(), title: str = "") -> Path:
    """PNG of altitude against time (:func:`draw_altitude`) of :meth:`Telemetry.arrays`."""
    plots = _plots()
    fig, ax = plots.plt.subplots(figsize=(8, 4))
    draw_altitude(ax, arrays["position"], waypoints, arrays["reached"])
    ax.set_title(title or "altitude")
    return plots.save_png(fig, path)


def plot_flight(arrays: dict, path: Path, waypoints=(), title: str = "") -> Path:
    """One PNG with the top view and the altitude side by side."""
    plots = _plots()
    fig, (a, b) = plots.plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [1, 1.4]})
    draw_top_view(a, arrays["position"], waypoints, _reached_positions(arrays))
    draw_altitude(b, arrays["position"], waypoints, arrays["reached"])
    fig.suptitle(title or "flight")
    return plots.save_png(fig, path)


# =============================================================================================
# The demo
# =============================================================================================
@dataclass
class DemoResult:
    """What a demo flight produced."""

    telemetry: Telemetry
    waypoints: list
    reached: list
    miss_m: np.ndarray
    wall_s: float
    sim_s: float
    files: list


class _Terminated(Exception):
    pass


def _raise_terminated(*_args):
    raise _Terminated()


def run_demo(speed: float = 5.0, controller: str = DEFAULT_CONTROLLER, out: Path = Path("out/demo"),
             gcs_port: int = 0, api_port: int = 0, emit=print) -> DemoResult:
    """Fly the demo mission against a fresh SITL child; see the module docstring.

    Parameters
    ----------
    speed : float
        Speed factor of the simulation (simulation seconds per wall second).
    controller : {"lmi", "ekf_lqr"}
    out : Path
        Output folder (created).
    gcs_port, api_port : int
        Loopback ports for the vehicle's GCS and API links; 0: free ports.
    emit : callable
        ``emit(line)`` for the progress lines.

    Raises
    ------
    DemoError, LinkError
        Any failure, with a message saying which step and why.
    """
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"--speed must be a positive number, got {speed}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_wall0 = time.monotonic()
    waypoints = demo_waypoints()
    api_port = api_port or free_port()
    tel = Telemetry()
    files = []
    # The link binds first (port 0: the OS picks a free one), so the child's GCS port is ours
    # before the child starts sending to it: no race with another program.
    with MavlinkLink(f"udpin:127.0.0.1:{gcs_port}") as link:
        gcs_port = link.local_port
        sitl = SitlProcess(speed, controller, gcs_port, api_port, out / "sitl.log", log_dir=out / "logs")
        link.check = sitl.check
        try:
            sitl.start()
            emit(f"demo: SITL {controller} at {speed:g}x real time (pid {sitl.proc.pid}), GCS link "
                 f"udp 127.0.0.1:{gcs_port}, API link udp 127.0.0.1:{api_port}; log {out / 'sitl.log'}")
            files += _fly(link, waypoints, controller, speed, out, tel, emit)
        finally:
            code = sitl.stop()
            if code not in (None, 0):
                emit(f"demo: warning: the SITL process exited with code {code}")
            files += move_newest_log(sitl.log_dir, out / "flight", remove=True)
            # Whatever was flown, also when the flight failed: the plots show what happened.
            if tel.position:
                files += _write_outputs(tel, waypoints, out, f"gcs demo, {controller}, {speed:g}x")
    wall = time.monotonic() - t_wall0
    arrays = tel.arrays()
    reached = [int(s) for s in arrays["reached"][:, 1]]
    if reached != list(range(len(waypoints))):
        raise DemoError(f"MISSION_ITEM_REACHED out of order: {reached}")
    miss = closest_approach(arrays["position"][:, 1:4], waypoints)
    tilt, t_tilt = peak_tilt(arrays["attitude"])
    emit("demo: closest approach of the path to each waypoint [m]: "
         + ", ".join(f"{i} {m:.2f}" for i, m in enumerate(miss)))
    emit(f"demo: peak tilt {tilt:.1f} deg at t {t_tilt:.1f} s")
    if (miss > PATH_TOLERANCE_M).any():
        raise DemoError(f"the path missed waypoint(s) {list(np.nonzero(miss > PATH_TOLERANCE_M)[0])} "
                        f"by more than {PATH_TOLERANCE_M:g} m: {np.round(miss, 2).tolist()}")
    return DemoResult(tel, waypoints, reached, miss, wall, float(link.t_s), files + [out / "sitl.log"])


def _fly(link, waypoints, controller: str, speed: float, out: Path, tel: Telemetry, emit) -> list:
    """Connect, check, upload, fly and wait for the disarm, recording into `tel`; returns the
    files written (the mission)."""
    hb = link.connect(timeout_s=30.0)
    emit(f"demo: connected to system {link.target_system} (autopilot {hb.autopilot}, type {hb.type}), "
         f"mode {link.mode}")
    params = {name: link.param_get(name) for name in
              (P.QP_CTRL, P.MPC_XY_CRUISE, P.MPC_TKO_SPEED, P.NAV_ACC_RAD, P.RTL_RETURN_ALT)}
    flown = "lmi" if params[P.QP_CTRL] == 0 else "ekf_lqr"
    if flown != controller:
        raise DemoError(f"the vehicle flies {flown}, asked for {controller}")
    emit("demo: parameters " + ", ".join(f"{k} = {v:g}" for k, v in params.items()))
    link.wait_prearm(timeout_s=15.0)
    origin = link.local_origin()
    plan = demo_plan(waypoints, origin)
    files = [write_wpl(out / "mission.waypoints", plan)]
    link.upload_mission(plan)
    emit(f"demo: mission of {len(plan)} items uploaded (origin {origin.lat_deg:.7f}, {origin.lon_deg:.7f}): "
         + "; ".join(f"{i} {w.label}" for i, w in enumerate(waypoints)))
    printer = ProgressPrinter(emit, [w.label for w in waypoints], t_start_s=link.t_s)
    printer(link.heartbeat)
    link.add_listener(printer)

    def where() -> str:
        n, e, d = link.position_ned or (math.nan,) * 3
        return (f", N {n:.2f} E {e:.2f} D {d:.2f} m, after MISSION_ITEM_REACHED {printer.reached}; "
                f"the plots in {out} show the flight")
    link.add_listener(TiltWatch(MAX_TILT_DEG, where))
    with link.recording(tel):
        # AUTO.MISSION first, then arm: the mission starts at arming, so there is no window in
        # which the armed vehicle idles on the ground (COM_DISARM_PRFLT is simulation time:
        # 0.5 s of wall clock at 20x).
        link.set_mode("AUTO.MISSION")
        link.arm()
        emit("demo: AUTO.MISSION, armed")
        budget = MISSION_SIM_BUDGET_S / speed + 20.0
        t_flight, t_s0 = time.monotonic(), link.t_s
        try:
            link.wait_until(lambda: len(printer.reached) >= len(plan), budget,
                            f"all {len(plan)} MISSION_ITEM_REACHED")
            link.wait_disarmed(max(t_flight + budget - time.monotonic(), 10.0))
        except LinkTimeout as err:
            # Where the flight stood: a stuck mission and a slow machine read differently.
            n, e, d = link.position_ned or (math.nan,) * 3
            rate = (link.t_s - t_s0) / max(time.monotonic() - t_flight, 1e-9)
            raise DemoError(f"{err}: items reached {printer.reached}, mode {link.mode}, "
                            f"{'armed' if link.armed else 'disarmed'}, t {link.t_s:.1f} s, "
                            f"N {n:.2f} E {e:.2f} D {d:.2f} m, simulation at {rate:.1f}x "
                            f"(asked {speed:g}x)") from None
    emit(f"demo: landed and disarmed at t {link.t_s:.1f} s")
    return files


def move_newest_log(log_dir: Path, stem: Path, remove: bool = False) -> list:
    """Move the newest .ulg and .tlog under `log_dir` to ``stem.ulg`` and ``stem.tlog`` (replacing
    them), then with `remove` delete `log_dir`; returns the files written (none without a log)."""
    out = []
    for suffix in (".ulg", ".tlog"):
        logs = sorted(Path(log_dir).glob(f"*/*{suffix}"), key=lambda p: (p.stat().st_mtime, str(p)))
        if logs:
            out.append(Path(shutil.move(str(logs[-1]), str(stem.with_suffix(suffix)))))
    if remove:
        shutil.rmtree(log_dir, ignore_errors=True)
    return out


def _write_outputs(tel: Telemetry, waypoints, out: Path, title: str) -> list:
    """telemetry.npz, path_top.png, altitude.png in `out`."""
    arrays = tel.arrays()
    return [tel.save(out / "telemetry.npz"),
            plot_top_view(arrays, out / "path_top.png", waypoints, title + ": top view"),
            plot_altitude(arrays, out / "altitude.png", waypoints, title + ": altitude")]


def cmd_demo(args) -> int:
    """Run the demo; 0 on success, 1 with a message on failure, 130 when interrupted."""
    def emit(line):
        print(line, flush=True)
    previous = None
    with contextlib.suppress(ValueError):  # not the main thread: no handler, Ctrl-C still works
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        result = run_demo(args.speed, args.controller, Path(args.out), args.gcs_port, args.api_port, emit)
    except (KeyboardInterrupt, _Terminated):
        print("gcs demo: interrupted; the SITL process was stopped", file=sys.stderr)
        return 130
    except (DemoError, LinkError, ValueError, OSError) as err:
        print(f"gcs demo: error: {err}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    for f in result.files:
        print(f"demo: wrote {f}")
    print(f"gcs demo done: {len(result.reached)} items reached in order, {result.sim_s:.1f} s simulated "
          f"in {result.wall_s:.1f} s wall ({result.sim_s / result.wall_s:.1f}x)")
    return 0
