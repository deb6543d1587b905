"""The flight plots' fixed layout (`gcs_tools.plots.fixed_layout`, issue 23): every label inside
the figure and clear of the neighbouring axes, at one and two columns, for tick labels as wide
as the paper's flights draw (a diverged flight's 1e6 torques, -400000)."""
import numpy as np
import pytest
from matplotlib.transforms import Bbox

from gcs_tools import plots
from gcs_tools.simulate import FlightLog


class _Hover:
    def sample_grid(self, t):
        z = np.zeros((len(t), 3))
        return z, z, z


def _log(n: int, scale: float, diverged: bool = False) -> FlightLog:
    rng = np.random.default_rng(3)
    t = np.arange(n) * 1e-3
    state = np.cumsum(rng.standard_normal((n, 12)), axis=0) * scale / np.sqrt(n)
    command = np.cumsum(rng.standard_normal((n, 4)), axis=0) * scale / np.sqrt(n)
    command[-1, 1] = -4e5 * scale  # a diverged flight's last torque
    return FlightLog(t=t, state=state, sample=np.zeros((n, 10)), command=command, setpoints=np.zeros((n, 9)),
                     wrench=np.zeros((n, 4)), omega_d=np.zeros(n), estimate=np.zeros((n // 10, 9)),
                     diverged=diverged)


def _layout_of(fig):
    """(figure's bbox, [each axes' bbox with its labels]) in display units, drawn once."""
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)
    return fig.bbox, [ax.get_tightbbox(renderer) for ax in fig.axes]


@pytest.mark.parametrize("controllers", [("lmi",), ("lmi", "ekf_lqr")])
@pytest.mark.parametrize("scale", [1.0, 1e-3, 300.0])
@pytest.mark.parametrize("kind", ["positions", "attitude", "inputs"])
def test_the_fixed_layout_keeps_every_label_inside_and_apart(tmp_path, monkeypatch, controllers, scale, kind):
    seen = {}

    def save_png(fig, path, margins=None):
        assert margins == plots.GRID_MARGINS
        plots.fixed_layout(fig, **margins)
        seen["layout"] = _layout_of(fig)
        plots.plt.close(fig)
        return path

    monkeypatch.setattr(plots, "save_png", save_png)
    logs = {c: _log(5000, scale, diverged=c == "lmi") for c in controllers}
    title = "surveillance with fault, fault free gains (omega_d: acting)"
    if kind == "positions":
        plots.plot_positions(logs, _Hover(), tmp_path / "p.png", title)
    elif kind == "attitude":
        plots.plot_attitude(logs, tmp_path / "p.png", title)
    else:
        plots.plot_inputs(logs, tmp_path / "p.png", title)
    figure, boxes = seen["layout"]
    for box in boxes:
        assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and figure.y0 <= box.y0 and box.y1 <= figure.y1, box
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            overlap = Bbox.intersection(a, b)
            assert overlap is None or overlap.width * overlap.height < 1.0, (a, b)


def test_the_fixed_layout_places_the_grid_at_its_margins_in_inches():
    fig, axes = plots.plt.subplots(3, 2, figsize=(12, 7.2), squeeze=False)
    plots.fixed_layout(fig, left=1.2, right=0.2, bottom=0.6, top=0.7, wgap=1.0, hgap=0.4)
    left, right = axes[0, 0].get_position(), axes[0, 1].get_position()
    assert left.x0 * 12 == pytest.approx(1.2) and (1 - right.x1) * 12 == pytest.approx(0.2)
    assert (right.x0 - left.x1) * 12 == pytest.approx(1.0)
    assert axes[-1, 0].get_position().y0 * 7.2 == pytest.approx(0.6)
    assert (1 - axes[0, 0].get_position().y1) * 7.2 == pytest.approx(0.7)
    assert (axes[0, 0].get_position().y0 - axes[1, 0].get_position().y1) * 7.2 == pytest.approx(0.4)
    plots.plt.close(fig)
