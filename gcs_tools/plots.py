"""PNG plots of flights, like the paper's Figures 4, 5, 7, 8, 9 and 11.

Each function takes flight logs by controller name and writes one PNG; nothing is shown on
screen (the Agg backend), so the plots work on a machine without a display.
"""
from __future__ import annotations

import base64
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs_tools.metrics import position_reference  # noqa: E402

LABELS = {"lmi": "LMI-based", "ekf_lqr": "EKF-based LQR"}


def png_data_uri(path) -> str:
    """A PNG file as a data: URI, for self-contained HTML pages (`gcs report`, `gcs plot --html`)."""
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


PNG_COMPRESS_LEVEL = 1
"""zlib level of the PNGs `save_png` writes (lossless at every level: only the size changes)."""


def save_png(fig, path, margins: dict | None = None) -> Path:
    """Lay out, write `fig` as a PNG at `path` and close it: with `margins` (inches, see
    `fixed_layout`) at those, else with matplotlib's tight layout."""
    if margins is not None:
        fixed_layout(fig, **margins)
    else:
        fig.tight_layout()
        # tight_layout leaves a placeholder layout engine, for which savefig draws the whole figure
        # once more without rendering (a quarter of a plot's CPU); without an engine it draws once
        # (the same PNG to the byte)
        fig.set_layout_engine(None)
    # zlib level 1, not Pillow's default 6: the same pixels, files ~10-20 % larger, and the
    # PNG's compression ~0.2 s of a plot's ~0.7 s CPU less (`gcs paper` writes 19; issue 23)
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    plt.close(fig)
    return Path(path)


GRID_MARGINS = {"left": 1.15, "right": 0.2, "bottom": 0.62, "top": 0.72, "wgap": 1.15, "hgap": 0.4}
"""The flight plots' margins and gaps between axes [in] (`_grid`): what matplotlib's tight layout
chose for the paper's 16 flight plots (at most 1.10, 0.16, 0.59, 0.68, 1.01 and 0.37 in), a
little wider. A tight layout costs a third of a plot's CPU (it lays out every tick label once
more before the drawing does; `gcs paper` draws 16 of them, issue 23)."""
PATH_3D_MARGINS = {"left": 0.16, "right": 0.2, "bottom": 0.27, "top": 0.68, "wgap": 0.0, "hgap": 0.0}
"""The same for the 3-D paths (`plot_path_3d`; the tight layout's at most 0.16, 0.20, 0.27, 0.68,
0.0 in)."""


def fixed_layout(fig, left: float, right: float, bottom: float, top: float, wgap: float, hgap: float) -> None:
    """Place `fig`'s grid of subplots with these margins and gaps [in], whatever the figure's size
    (`save_png`)."""
    width, height = fig.get_size_inches()
    gs = fig.axes[0].get_subplotspec().get_gridspec() if fig.axes else None
    rows, cols = gs.get_geometry() if gs is not None else (1, 1)
    axes_w = (width - left - right - (cols - 1) * wgap) / cols
    axes_h = (height - bottom - top - (rows - 1) * hgap) / rows
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height,
                        wspace=wgap / axes_w, hspace=hgap / axes_h)


DRAWN_POINTS = 1500
"""Runs a long series is cut into for drawing (`envelope`): two points a run, a few per pixel
of a plot column (660 px at 6 in and 110 dpi)."""


def envelope(t: np.ndarray, y: np.ndarray, runs: int = DRAWN_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """The series (t, y) thinned for drawing to the minimum and maximum of each of (at most)
    `runs` consecutive runs of samples, in time order.

    A 65 s flight has 65,000 samples a line, a hundred per pixel: drawn as its envelope it
    looks the same (every peak of the noise stays), and matplotlib draws it and places the
    legend ("best") in a fraction of the time (`gcs paper` spent half its CPU time on plots)."""
    t, y = np.asarray(t), np.asarray(y)
    n = len(y)
    width = -(-n // runs)  # samples a run (the last one may be shorter)
    if width <= 2:
        return t, y
    m = n // width * width
    start = np.arange(0, m, width)
    blocks = y[:m].reshape(-1, width)
    lo, hi = start + np.argmin(blocks, axis=1), start + np.argmax(blocks, axis=1)
    if m < n:
        lo = np.append(lo, m + np.argmin(y[m:]))
        hi = np.append(hi, m + np.argmax(y[m:]))
    idx = np.sort(np.stack([lo, hi], axis=1), axis=1).ravel()
    return t[idx], y[idx]


def _line(ax, t, y, *args, **kwargs):
    """ax.plot of the series' `envelope`."""
    return ax.plot(*envelope(t, y), *args, **kwargs)


def _grid(logs: dict, rows: int, path: Path, title: str, draw, height: float = 3.0) -> Path:
    """A rows x controllers grid; draw(axes_column, name, log) fills one column."""
    cols = list(logs.items())
    fig, axes = plt.subplots(rows, len(cols), figsize=(6 * len(cols), height * rows), sharex=True, squeeze=False)
    for j, (name, log) in enumerate(cols):
        draw(axes[:, j], name, log)
        axes[0, j].set_title(LABELS.get(name, name) + (" (diverged)" if log.diverged else ""))
        axes[-1, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return save_png(fig, path, GRID_MARGINS)


def plot_positions(logs: dict, trajectory, path: Path, title: str) -> Path:
    """Figure 7: x, y, z against the reference, one column per controller."""
    def draw(axes, name, log):
        ref = position_reference(log, trajectory)
        for i, axis in enumerate("xyz"):
            _line(axes[i], log.t, ref[:, i], "k--", lw=1, label=f"{axis}_d")
            _line(axes[i], log.t, log.state[:, i], lw=1.2, label=axis)
            axes[i].set_ylabel(f"{axis} [m]")
    return _grid(logs, 3, path, title, draw, height=2.4)


def plot_attitude(logs: dict, path: Path, title: str, rate_bound: float = 12 * np.pi) -> Path:
    """Figure 4: angles and angular rates (with the polytope's rate bound)."""
    def draw(axes, name, log):
        for i, n in enumerate(("phi", "theta", "psi")):
            _line(axes[0], log.t, log.state[:, 6 + i], lw=1, label=n)
            _line(axes[1], log.t, log.state[:, 9 + i], lw=1, label=f"{n}_dot")
        for b in (rate_bound, -rate_bound):
            axes[1].axhline(b, color="r", ls=":", lw=1)
        axes[0].set_ylabel("angle [rad]")
        axes[1].set_ylabel("rate [rad/s]")
    return _grid(logs, 2, path, title, draw)


def plot_inputs(logs: dict, path: Path, title: str) -> Path:
    """Figure 5: commanded thrust and torques."""
    def draw(axes, name, log):
        _line(axes[0], log.t, log.command[:, 0], lw=1, label="F_t")
        for i, n in enumerate(("tau_phi", "tau_theta", "tau_psi")):
            _line(axes[1], log.t, log.command[:, 1 + i], lw=1, label=n)
        axes[0].set_ylabel("thrust [N]")
        axes[1].set_ylabel("torque [N m]")
    return _grid(logs, 2, path, title, draw)


def plot_path_3d(logs: dict, trajectory, path: Path, title: str) -> Path:
    """Figure 8 (and 11): the path in 3-D against the reference."""
    cols = list(logs.items())
    fig = plt.figure(figsize=(6 * len(cols), 5))
    for j, (name, log) in enumerate(cols):
        ax = fig.add_subplot(1, len(cols), j + 1, projection="3d")
        ref = position_reference(log, trajectory)
        # a path in space: every few samples (about 10 ms) and the last
        idx = np.unique(np.r_[0:len(ref):max(1, len(ref) // (4 * DRAWN_POINTS)), len(ref) - 1])
        r, p = ref[idx], log.state[idx]
        ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1, label="reference")
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.2, label="flown")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(LABELS.get(name, name))
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return save_png(fig, path, PATH_3D_MARGINS)


def plot_sweep(points_by_controller: dict, path: Path, title: str) -> Path:
    """Figure 9: largest rate-bound violation after the fault against the fault scale."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, points in points_by_controller.items():
        s = np.array([100 * p.scale for p in points])
        v = np.array([p.max_violation for p in points])
        d = np.array([p.diverged for p in points])
        line, = ax.plot(s, v, "o-", label=LABELS.get(name, name))
        if d.any():
            ax.plot(s[d], v[d], "x", color=line.get_color(), ms=10, mew=2, label=f"{LABELS.get(name, name)}: diverged")
    ax.set_xlabel("fault magnitude [% of the scenario's fault]")
    ax.set_ylabel("max violation of the rate bound [rad/s]")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_png(fig, path)


def plot_paper_sweep(sweep: dict, path: Path, title: str) -> Path:
    """Figure 9 with its explanation, against the fault scale: the rate-bound violation (top)
    and the omega_d the flights hold against the inner loops' |omega_d| stability limits
    (bottom), one line style per gain set, diverged flights marked x. `sweep` is
    `gcs_tools.paper.run_sweep`'s."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 8), sharex=True)
    s = 100 * np.asarray(sweep["scales"])
    colours = {"lmi": "C0", "ekf_lqr": "C1"}
    for (gain_set, res), style in zip(sweep["gain_sets"].items(), ("o-", "s--", "^:")):
        for name, points in res["points"].items():
            label = f"{LABELS.get(name, name)}, {gain_set.replace('_', ' ')}"
            v = np.array([p["max_violation"] for p in points])
            d = np.array([not p["bounded"] for p in points])
            ax.plot(s, v, style, color=colours.get(name), ms=4, label=label)
            if d.any():
                ax.plot(s[d], v[d], "x", color=colours.get(name), ms=9, mew=2)
            w = np.array([p["omega_d"] if p["bounded"] else np.nan for p in points])
            bx.plot(s, w, style[0], color=colours.get(name), ms=4, label=f"{label}: held (bounded flights)")
    for name, limit in sweep["omega_d_limit"].items():
        if np.isfinite(limit):
            bx.axhline(limit, color=colours.get(name), ls="--", lw=1.2,
                       label=f"{LABELS.get(name, name)} inner-loop stability limit {limit:.0f} rad/s")
    bx.plot(s, sweep["omega_d_needed"], "k-", lw=1, label="needed to compensate the fault, eq. (4)")
    ax.set_ylabel("max violation of the rate bound [rad/s]\n(x: diverged)")
    ax.set_yscale("symlog", linthresh=1.0)
    bx.set_ylabel("|omega_d| [rad/s]")
    bx.set_xlabel("fault magnitude [% of the scenario's fault]")
    for a in (ax, bx):
        a.grid(alpha=0.3)
        a.legend(fontsize=6, loc="best")
    fig.suptitle(title)
    return save_png(fig, path)


def plot_width_sweep(width: dict, path: Path, title: str) -> Path:
    """Max position error of the faulty lemniscate against its half-width n_a, with the
    paper's values and the chosen (reconstructed) width marked. `width` is
    `gcs_tools.paper.run_width_sweep`'s."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    n_a = np.array([p["n_a"] for p in width["points"]])
    for name in ("lmi", "ekf_lqr"):
        e = np.array([p[name]["max_error"] if p[name]["bounded"] else np.nan for p in width["points"]])
        line, = ax.plot(n_a, e, "o-", label=f"{LABELS.get(name, name)} (ours)")
        ax.axhline(width["paper"][name]["max_error"], color=line.get_color(), ls=":", lw=1,
                   label=f"{LABELS.get(name, name)} (paper, n_a unknown)")
    ax.axvline(width["chosen_n_a"], color="k", ls="--", lw=1, label="n_a of the scenario file (reconstruction)")
    ax.set_xlabel("half-width n_a [m]")
    ax.set_ylabel("max position error over x, y, z [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_png(fig, path)
