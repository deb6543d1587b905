"""``gcs plot LOG``: the paper's figures from a flight log (.ulg, or a .tlog for what it holds).

    gcs plot flight.ulg [--out DIR] [--html]

From a ULog written by the vehicle (:mod:`autopilot.logs.ulog`): positions against their references
(Figure 7), angles and angular rates with the polytope's bounds +-12 pi rad/s (Figure 4,
method.md section 2), inputs demanded and applied (Figure 5), the 3-D path (Figure 8), and the
estimated against the true faults; all in the paper's core frame (x East, y North, z Up, ZYX
Euler angles), from the ``quadpilot_*`` topics, or from PX4's ``vehicle_local_position`` /
``vehicle_attitude`` when those are all a log has (a log of PX4 itself). From a .tlog:
LOCAL_POSITION_NED, ATTITUDE (body rates turned into Euler-angle rates) and
POSITION_TARGET_LOCAL_NED as the reference, when present. ``--html`` writes one self-contained
page with the PNGs embedded (base64).

The ULog reader here is small and numpy-based (the vehicle's files and PX4's, nested types
included); a file cut mid-message (a killed process) is read up to its last whole message.
"""
from __future__ import annotations

import html
import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs_tools.plots import png_data_uri, save_png  # noqa: E402

__all__ = ["ULogFile", "read_ulog", "FlightData", "from_ulog", "from_tlog", "load_flight", "euler_rates",
           "plot_flight_log", "html_page", "RATE_BOUND"]

RATE_BOUND = 12 * math.pi
"""The polytope's bound on the Euler-angle rates [rad/s] (method.md section 2)."""

_ULOG_MAGIC = b"ULog\x01\x12\x35"
_BASIC = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
          "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8",
          "bool": "u1", "char": "S1"}
_SCALAR = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
           "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?"}


# =============================================================================================
# Reading ULog
# =============================================================================================
@dataclass
class ULogFile:
    """What a .ulg holds: topics as structured arrays (by name, multi_id 0 unless several),
    info, parameters, logged strings ``(timestamp_us, level, text)``."""

    start_us: int
    topics: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)

    def column(self, topic: str, name: str) -> np.ndarray:
        """One field of a topic as a flat float array (sub-array fields: ``"q[0]"``)."""
        base, _, idx = name.partition("[")
        col = self.topics[topic][base]
        return (col[:, int(idx[:-1])] if idx else col).astype(float)


def _key_value(data: bytes):
    n = data[0]
    ctype, name = data[1:1 + n].decode().rsplit(" ", 1)
    raw = data[1 + n:]
    if ctype.startswith("char"):
        return name, raw.decode("utf-8", "replace")
    return name, struct.unpack("<" + _SCALAR[ctype], raw[:struct.calcsize(_SCALAR[ctype])])[0]


def _dtype(name: str, formats: dict, cache: dict) -> np.dtype:
    if name in cache:
        return cache[name]
    fields = []
    for spec in formats[name]:
        ctype, fname = spec.rsplit(" ", 1)
        count = 1
        if ctype.endswith("]"):
            ctype, _, n = ctype[:-1].partition("[")
            count = int(n)
        base = np.dtype(_BASIC[ctype]) if ctype in _BASIC else _dtype(ctype, formats, cache)
        if ctype == "char":
            fields.append((fname, f"S{count}"))
        else:
            fields.append((fname, base) if count == 1 else (fname, base, (count,)))
    cache[name] = np.dtype(fields)
    return cache[name]


def read_ulog(path: str | os.PathLike) -> ULogFile:
    """Read a ULog file (PX4's published format, version 1).

    Raises
    ------
    ValueError
        Not a ULog file.
    """
    data = Path(path).read_bytes()
    if data[:7] != _ULOG_MAGIC:
        raise ValueError(f"{path}: not a ULog file (no ULog magic)")
    if len(data) < 16:
        raise ValueError(f"{path}: a ULog file cut inside its header ({len(data)} bytes)")
    try:
        return _parse_ulog(data)
    except (struct.error, IndexError, KeyError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: a damaged ULog file ({type(e).__name__}: {e})") from None


def _parse_ulog(data: bytes) -> ULogFile:
    """The messages of a ULog file's bytes (header checked), up to a message cut by the end."""
    out = ULogFile(start_us=struct.unpack("<Q", data[8:16])[0])
    formats: dict[str, list[str]] = {}
    subs: dict[int, tuple[str, int]] = {}
    chunks: dict[int, list[bytes]] = {}
    pos, end = 16, len(data)
    while pos + 3 <= end:
        size, kind = struct.unpack_from("<HB", data, pos)
        body = pos + 3
        if body + size > end:
            break                                   # cut mid-message: read up to here
        msg = data[body:body + size]
        pos = body + size
        if kind == 0x44:                            # 'D'
            msg_id = msg[0] | msg[1] << 8
            if msg_id in chunks:
                chunks[msg_id].append(msg[2:])
        elif kind == 0x46:                          # 'F'
            name, _, rest = msg.decode().partition(":")
            formats[name] = [f for f in rest.split(";") if f]
        elif kind == 0x41:                          # 'A'
            multi_id, msg_id = struct.unpack_from("<BH", msg)
            subs[msg_id] = (msg[3:].decode(), multi_id)
            chunks[msg_id] = []
        elif kind == 0x4C:                          # 'L'
            level, ts = struct.unpack_from("<BQ", msg)
            out.messages.append((ts, level - ord("0"), msg[9:].decode("utf-8", "replace")))
        elif kind == 0x43:                          # 'C' tagged string
            level, _tag, ts = struct.unpack_from("<BHQ", msg)
            out.messages.append((ts, level - ord("0"), msg[11:].decode("utf-8", "replace")))
        elif kind == 0x49:                          # 'I'
            k, v = _key_value(msg)
            out.info[k] = v
        elif kind == 0x4D:                          # 'M'
            k, v = _key_value(msg[1:])
            out.info.setdefault(k, [])
            if isinstance(out.info[k], list):
                out.info[k].append(v)
        elif kind == 0x50:                          # 'P'
            k, v = _key_value(msg)
            out.parameters[k] = v
    cache: dict[str, np.dtype] = {}
    multi = {}
    for name, _ in subs.values():
        multi[name] = multi.get(name, 0) + 1
    for msg_id, (name, multi_id) in subs.items():
        dt = _dtype(name, formats, cache)
        rows = b"".join(c[:dt.itemsize] for c in chunks[msg_id] if len(c) >= dt.itemsize)
        key = name if multi[name] == 1 else f"{name}_{multi_id}"
        out.topics[key] = np.frombuffer(rows, dtype=dt)
    return out


# =============================================================================================
# A flight in the core frame
# =============================================================================================
@dataclass
class FlightData:
    """The series the figures draw, core frame (x East, y North, z Up), times [s].

    Any series may be missing (None): a figure that needs it is skipped.
    """

    source: str
    t: np.ndarray
    position: np.ndarray                   # (n, 3) [m]
    angles: np.ndarray | None = None       # (n, 3) phi, theta, psi [rad]
    rates: np.ndarray | None = None        # (n, 3) Euler-angle rates [rad/s]
    truth: bool = True                     # the true state (else measured)
    t_ref: np.ndarray | None = None
    reference: np.ndarray | None = None    # (m, 3) [m]
    angle_sp: np.ndarray | None = None     # (m, 3) [rad]
    t_cmd: np.ndarray | None = None
    command: np.ndarray | None = None      # (k, 4) F_t [N], torques [N m]
    applied: np.ndarray | None = None      # (k, 4)
    t_est: np.ndarray | None = None
    d_hat: np.ndarray | None = None        # (j, 3) [N m]
    t_fault: np.ndarray | None = None
    fault: np.ndarray | None = None        # (i, 4) thrust, torques
    texts: list = field(default_factory=list)


def euler_rates(phi, theta, p_frd, q_frd, r_frd) -> np.ndarray:
    """ZYX Euler-angle rates (n, 3) of FRD body rates: the inverse of
    :func:`autopilot.frames.body_rates_flu` (FLU = (p, -q, -r) of FRD)."""
    p, q, r = np.asarray(p_frd, float), -np.asarray(q_frd, float), -np.asarray(r_frd, float)
    sphi, cphi = np.sin(phi), np.cos(phi)
    psi_dot = (q * sphi + r * cphi) / np.cos(theta)
    return np.column_stack([p + psi_dot * np.sin(theta), q * cphi - r * sphi, psi_dot])


def _wrap(a):
    return np.fmod(np.fmod(a + math.pi, 2 * math.pi) + 2 * math.pi, 2 * math.pi) - math.pi


def _euler_of_quaternion(q: np.ndarray) -> np.ndarray:
    """Core (phi, theta, psi) of FRD->NED quaternions (w, x, y, z)."""
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, -pitch, _wrap(0.5 * math.pi - yaw)])


def from_ulog(log: ULogFile) -> FlightData:
    """The figures' series of a ULog: quadpilot's topics if present, else PX4's."""
    T = log.topics

    def ts(name):
        return T[name]["timestamp"].astype(float) * 1e-6

    def cols(name, *fields):
        return np.column_stack([log.column(name, f) for f in fields])

    if "quadpilot_truth" in T:
        tr = "quadpilot_truth"
        data = FlightData("ulog", ts(tr), cols(tr, "x", "y", "z"), cols(tr, "phi", "theta", "psi"),
                          cols(tr, "phi_dot", "theta_dot", "psi_dot"))
    elif "vehicle_local_position" in T:
        lp = "vehicle_local_position"
        n, e, d = (log.column(lp, f) for f in ("x", "y", "z"))
        data = FlightData("ulog", ts(lp), np.column_stack([e, n, -d]), truth=False)
        if "vehicle_attitude" in T:
            att = "vehicle_attitude"
            ang = _euler_of_quaternion(cols(att, "q[0]", "q[1]", "q[2]", "q[3]"))
            data.angles = np.column_stack([np.interp(data.t, ts(att), ang[:, i]) for i in range(3)])
        if "vehicle_angular_velocity" in T and data.angles is not None:
            av = "vehicle_angular_velocity"
            body = [np.interp(data.t, ts(av), log.column(av, f"xyz[{i}]")) for i in range(3)]
            data.rates = euler_rates(data.angles[:, 0], data.angles[:, 1], *body)
    else:
        raise ValueError("the log has neither quadpilot_truth nor vehicle_local_position")
    if "quadpilot_reference" in T:
        r = "quadpilot_reference"
        data.t_ref, data.reference = ts(r), cols(r, "x_d", "y_d", "z_d")
        data.angle_sp = cols(r, "phi_d", "theta_d", "psi_d")
    if "quadpilot_wrench" in T:
        w = "quadpilot_wrench"
        data.t_cmd = ts(w)
        data.command = cols(w, "thrust", "tau_phi", "tau_theta", "tau_psi")
        data.applied = cols(w, "thrust_applied", "tau_phi_applied", "tau_theta_applied", "tau_psi_applied")
    if "quadpilot_fault_estimate" in T and len(T["quadpilot_fault_estimate"]):
        fe = "quadpilot_fault_estimate"
        data.t_est, data.d_hat = ts(fe), cols(fe, "d_hat[0]", "d_hat[1]", "d_hat[2]")
    if "quadpilot_fault" in T and len(T["quadpilot_fault"]):
        f = "quadpilot_fault"
        data.t_fault, data.fault = ts(f), cols(f, "thrust", "tau_phi", "tau_theta", "tau_psi")
    data.texts = [(t * 1e-6, lvl, text) for t, lvl, text in log.messages]
    return data


def from_tlog(path: str | os.PathLike) -> FlightData:
    """The series a .tlog holds: LOCAL_POSITION_NED, ATTITUDE, POSITION_TARGET_LOCAL_NED,
    STATUSTEXT (times: the messages' time_boot_ms)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path), dialect="common")
    pos, att, ref, texts = [], [], [], []
    t_last = 0.0
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_LOCAL_NED",
                                     "STATUSTEXT"])) is not None:
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            t_last = m.time_boot_ms * 1e-3
            pos.append((t_last, m.y, m.x, -m.z))
        elif kind == "ATTITUDE":
            att.append((m.time_boot_ms * 1e-3, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed))
        elif kind == "POSITION_TARGET_LOCAL_NED":
            ref.append((m.time_boot_ms * 1e-3, m.y, m.x, -m.z))
        else:
            text = m.text.decode("ascii", "replace") if isinstance(m.text, bytes) else m.text
            texts.append((t_last, m.severity, text.split("\x00", 1)[0]))
    if not pos:
        raise ValueError(f"{path}: no LOCAL_POSITION_NED in the .tlog")
    p = np.array(pos)
    data = FlightData("tlog", p[:, 0], p[:, 1:4], truth=False, texts=texts)
    if att:
        a = np.array(att)
        phi, theta, psi = a[:, 1], -a[:, 2], _wrap(0.5 * math.pi - a[:, 3])
        rates = euler_rates(phi, theta, a[:, 4], a[:, 5], a[:, 6])
        data.angles = np.column_stack([np.interp(data.t, a[:, 0], v) for v in (phi, theta, psi)])
        data.rates = np.column_stack([np.interp(data.t, a[:, 0], rates[:, i]) for i in range(3)])
    if ref:
        r = np.array(ref)
        data.t_ref, data.reference = r[:, 0], r[:, 1:4]
    return data


def load_flight(path: str | os.PathLike) -> FlightData:
    """A .ulg or .tlog file's series (by extension; .ulog is a .ulg)."""
    suffix = Path(path).suffix.lower()
    if suffix in (".ulg", ".ulog"):
        return from_ulog(read_ulog(path))
    if suffix == ".tlog":
        return from_tlog(path)
    raise ValueError(f"{path}: expected a .ulg or a .tlog file")


# =============================================================================================
# Figures
# =============================================================================================
def _stairs(t, v, t_end):
    """A piecewise-constant series (the fault from each switch on) as step-plot arrays."""
    return np.append(t, t_end), np.append(v, v[-1])


def _figure_positions(data: FlightData, out: Path, stem: str, title: str, kind: str) -> Path:
    """Figure 7: x, y, z against their references."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, axis in enumerate("xyz"):
        if data.reference is not None:
            axes[i].plot(data.t_ref, data.reference[:, i], "k--", lw=1, label=f"{axis}_d")
        axes[i].plot(data.t, data.position[:, i], lw=1.2, label=f"{axis} ({kind})")
        axes[i].set_ylabel(f"{axis} [m]")
        axes[i].grid(alpha=0.3)
        axes[i].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title}: positions (x East, y North, z Up)")
    return save_png(fig, out / f"{stem}_positions.png")


def _figure_attitude(data: FlightData, out: Path, stem: str, title: str, kind: str) -> Path | None:
    """Figure 4: the angles (and their setpoints) and the Euler-angle rates with the polytope's bounds."""
    if data.angles is None:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, n in enumerate(("phi", "theta", "psi")):
        line, = axes[0].plot(data.t, data.angles[:, i], lw=1, label=n)
        if data.angle_sp is not None:
            axes[0].plot(data.t_ref, data.angle_sp[:, i], "--", lw=0.8, color=line.get_color(), label=f"{n}_d")
        if data.rates is not None:
            axes[1].plot(data.t, data.rates[:, i], lw=1, label=f"{n}_dot")
    for b in (RATE_BOUND, -RATE_BOUND):
        axes[1].axhline(b, color="r", ls=":", lw=1)
    axes[1].plot([], [], "r:", label="polytope bound +-12 pi")  # one legend entry for both bounds
    axes[0].set_ylabel("angle [rad]")
    axes[1].set_ylabel("Euler rate [rad/s]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{title}: attitude ({kind})")
    return save_png(fig, out / f"{stem}_attitude.png")


def _figure_inputs(data: FlightData, out: Path, stem: str, title: str, kind: str) -> Path | None:
    """Figure 5: thrust and torques, demanded against applied."""
    if data.command is None:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(data.t_cmd, data.command[:, 0], lw=1, label="F_t demanded")
    axes[0].plot(data.t_cmd, data.applied[:, 0], "--", lw=1, label="F_t applied")
    for i, n in enumerate(("tau_phi", "tau_theta", "tau_psi")):
        line, = axes[1].plot(data.t_cmd, data.command[:, 1 + i], lw=1, label=f"{n} demanded")
        axes[1].plot(data.t_cmd, data.applied[:, 1 + i], "--", lw=0.8, color=line.get_color(),
                     label=f"{n} applied")
    axes[0].set_ylabel("thrust [N]")
    axes[1].set_ylabel("torque [N m]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(f"{title}: inputs")
    return save_png(fig, out / f"{stem}_inputs.png")


def _figure_path3d(data: FlightData, out: Path, stem: str, title: str, kind: str) -> Path:
    """Figure 8: the 3-D path flown against the reference."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    if data.reference is not None:
        ax.plot(*data.reference.T, "k--", lw=1, label="reference")
    ax.plot(*data.position.T, lw=1.2, label=f"flown ({kind})")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    fig.suptitle(f"{title}: 3-D path")
    return save_png(fig, out / f"{stem}_path3d.png")


def _figure_faults(data: FlightData, out: Path, stem: str, title: str, kind: str) -> Path | None:
    """The estimated torque faults against the true ones (a step series from each switch-on)."""
    if data.d_hat is None:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t_end = max(data.t[-1], data.t_est[-1])
    for i, n in enumerate(("phi", "theta", "psi")):
        axes[i].plot(data.t_est, data.d_hat[:, i], lw=1, label=f"d^_{n} (estimated)")
        if data.fault is not None:
            t, v = _stairs(data.t_fault, data.fault[:, 1 + i], t_end)
            axes[i].step(t, v, "k--", where="post", lw=1, label=f"tau_{n} fault (true)")
        axes[i].set_ylabel("[N m]")
        axes[i].grid(alpha=0.3)
        axes[i].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title}: fault estimates against the true faults")
    return save_png(fig, out / f"{stem}_faults.png")


_FIGURES = (_figure_positions, _figure_attitude, _figure_inputs, _figure_path3d, _figure_faults)
"""The figures in the order of the returned paths; each gives None when the data lack its series."""


def plot_flight_log(data: FlightData, out: Path, stem: str, title: str = "") -> list[Path]:
    """Write the figures the data allow as ``<out>/<stem>_<figure>.png``.

    Parameters
    ----------
    data : FlightData
        The flight; a figure whose series are missing is skipped.
    out : Path
        The folder for the PNGs (made if missing).
    stem : str
        The start of each PNG's name.
    title : str
        The start of each figure's title (default: `stem`).

    Returns
    -------
    list of Path
        The PNGs written, in the order of `_FIGURES`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    title = title or stem
    kind = "true" if data.truth else "measured"
    paths = (figure(data, out, stem, title, kind) for figure in _FIGURES)
    return [p for p in paths if p is not None]


def html_page(paths: list[Path], title: str, texts: list | None = None) -> str:
    """One self-contained HTML page: the PNGs embedded as base64, the logged strings below."""
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             "<style>body{font-family:sans-serif;max-width:960px;margin:auto}img{max-width:100%}</style>"
             f"</head><body><h1>{html.escape(title)}</h1>"]
    for p in paths:
        parts.append(f"<h2>{html.escape(Path(p).stem)}</h2><img alt='{html.escape(Path(p).stem)}' "
                     f"src='{png_data_uri(p)}'>")
    if texts:
        parts.append("<h2>Messages</h2><pre>")
        parts.extend(html.escape(f"{t:9.3f} s  [{lvl}] {text}") + "\n" for t, lvl, text in texts)
        parts.append("</pre>")
    parts.append("</body></html>")
    return "".join(parts)


def plot_log(path: str | os.PathLike, out: str | os.PathLike, with_html: bool = False) -> list[Path]:
    """``gcs plot``: the figures of one log into `out`, and the HTML page with `with_html`."""
    path = Path(path)
    data = load_flight(path)
    stem = path.stem
    paths = plot_flight_log(data, Path(out), stem, title=path.name)
    if with_html:
        page = Path(out) / f"{stem}.html"
        page.write_text(html_page(paths, f"{path.name} ({data.source})", data.texts))
        paths.append(page)
    return paths
