"""The summary plot of a sweep: each check's measured value against the sweep's first axis,
one marker a run (filled: passed, open: failed)."""
from __future__ import annotations

from pathlib import Path

__all__ = ["plot_sweep"]


def plot_sweep(results: list[dict], path: str | Path) -> Path | None:
    if not results:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    axes = list(results[0].get("point", {}))
    x_axis = next((a for a in axes if isinstance(results[0]["point"][a], int | float)), None)
    names = [c["name"] for c in results[0]["checks"] if isinstance(c.get("value"), int | float)]
    if not names:
        return None
    fig, axs = plt.subplots(len(names), 1, figsize=(7, 2.2 * len(names)), squeeze=False, sharex=True)
    groups: dict[str, list] = {}
    for r in results:
        tag = ",".join(f"{a}={r['point'][a]}" for a in axes if a != x_axis) or "runs"
        groups.setdefault(tag, []).append(r)
    for ax, name in zip(axs[:, 0], names):
        for tag, rs in groups.items():
            xs, ys, ok = [], [], []
            for i, r in enumerate(rs):
                c = next((c for c in r["checks"] if c["name"] == name), None)
                if c is None or not isinstance(c.get("value"), int | float):
                    continue
                xs.append(r["point"][x_axis] if x_axis else i)
                ys.append(c["value"])
                ok.append(c["passed"])
            line = ax.plot(xs, ys, "-", lw=0.8, label=tag)[0]
            for x, y, good in zip(xs, ys, ok):
                ax.plot([x], [y], "o", color=line.get_color(), mfc=line.get_color() if good else "none")
        lim = next((c.get("limit") for c in results[0]["checks"] if c["name"] == name), None)
        if isinstance(lim, int | float):
            ax.axhline(lim, color="k", ls="--", lw=0.8)
        ax.set_ylabel(name, fontsize=8)
        ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=7)
    axs[-1, 0].set_xlabel(x_axis or "run")
    fig.suptitle(f"sweep {Path(results[0]['file']).stem}: filled passed, open failed, dashed the limit", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
