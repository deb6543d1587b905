"""`gcs report`: the paper reproduction on one self-contained HTML page.

The page holds, in this order: the headline (the paper's procedure: gains tuned fault-free,
then flown with the fault) and its explanation, Table 3 of every gain set beside the paper's
numbers, the cascade checks per gain set (fault-free, with the thrust-fault gain cut of (10),
at the fault's operating point), the LMI design's certificate (the independent numpy check of
`autopilot.control.lmi_design.verify_certificate`), Figure 9 in both omega_d modes, the lemniscate's
half-width sweep, and every plot of `gcs paper` embedded as a PNG. Everything on it comes
from one `gcs_tools.paper.run_paper` run; nothing is fixed text but the headings.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

from gcs_tools.metrics import TABLE3_COLUMNS
from gcs_tools.paper import CONTROLLERS, GAIN_SETS, OMEGA_D_NOTE, PaperRun, figure9_lines, width_lines
from gcs_tools.paper_flights import PAPER_SCENARIOS, load_scenario
from gcs_tools.plots import png_data_uri

_STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:auto;padding:0 1em}"
          "table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #bbb;padding:2px 6px;"
          "text-align:right;font-size:90%}th{background:#eee}td.l{text-align:left}.bad{color:#b00}"
          "img{max-width:100%}pre{white-space:pre-wrap}")


def _esc(x) -> str:
    return html.escape(str(x))


def _table(header: list[str], rows: list[list[str]]) -> str:
    """An HTML table; cells are already escaped HTML."""
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td{' class=l' if i == 0 else ''}>{c}</td>" for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _cell(row: dict, col: str, paper: float) -> str:
    ours = f"{row[col]:.4g}"
    if not row["bounded"]:
        ours = f"<span class=bad>{ours} (diverged)</span>"
    return f"{ours} <small>[{paper:.4g}]</small>"


def table3_html(mode_result: dict, mode: str) -> str:
    """Table 3 of each gain set in one omega_d mode: ours and, in brackets, the paper's."""
    parts = []
    for gain_set in GAIN_SETS:
        res = mode_result[gain_set]
        rows = []
        for name in PAPER_SCENARIOS:
            paper = load_scenario(name).paper_table3
            for with_fault in (True, False):
                key = f"{name}_fault" if with_fault else name
                ref = paper["fault" if with_fault else "no_fault"]
                for c in CONTROLLERS:
                    row = res["flights"][key][c]
                    rows.append([_esc(f"{key} {c}")] + [_cell(row, col, ref[c][i])
                                                       for i, col in enumerate(TABLE3_COLUMNS)])
        parts.append(f"<h3>{_esc(gain_set.replace('_', ' '))} (omega_d from the {_esc(mode)} wrench)</h3>")
        parts.append(_table(["flight"] + [_esc(c) for c in TABLE3_COLUMNS], rows))
    return "".join(parts)


def cascade_html(mode_result: dict) -> str:
    """Spectral radius and verdict of the linearised cascade per gain set, scenario and controller."""
    rows = []
    for gain_set in GAIN_SETS:
        for name in PAPER_SCENARIOS:
            for c in CONTROLLERS:
                g = mode_result[gain_set]["gains"][name][c]
                casc = mode_result[gain_set]["cascade"][name][c]
                cells = [f"{casc[k]['spectral_radius']:.6f} {_esc(casc[k]['verdict'])}"
                         for k in ("fault_free", "thrust_cut", "at_fault")]
                rows.append([_esc(f"{gain_set} {name} {c}"), _esc(", ".join(f"{x:.4g}" for x in g)),
                             *cells, f"{casc['thrust_cut']['thrust_cut']:.4f}",
                             f"{casc['at_fault']['omega_d']:.0f}"])
    return _table(["gain set, scenario, controller", "k_p1, k_p2, k_i2", "fault-free", "with thrust cut",
                   "at the fault", "cut factor", "omega_d at the fault [rad/s]"], rows)


def certificate_html(report) -> str:
    """The LMI design's certificate (a `CertificateReport`) as a table of its vertices."""
    rows = [[_esc(", ".join(f"{c / math.pi:.0f}" for c in v)),
             f"{a:.3e}", f"{rel:.3e}", f"{d:.6f}"]
            for v, a, rel, d in zip(report.vertices, report.residual_min_eig, report.residual_rel,
                                    report.vertex_eig_dist)]
    summary = (f"disk D({report.alpha}, {report.r}): certified rho = {report.rho:.6f}, |alpha| + rho = "
               f"{report.contraction:.6f}; on {report.grid_psi_dot.size} psi_dot values x 3 phi_dot: "
               f"max |eig - alpha| = {report.grid_eig_dist.max():.6f}, max |eig| = {report.max_abs_eig:.6f}; "
               f"check {'passed' if report.ok else 'FAILED'}")
    return (f"<p>{_esc(summary)}</p>"
            + _table(["rate vertex [pi rad/s]", "lambda_min(r^2 P - M^T P M)", "relative", "max |eig - alpha|"],
                     rows) + f"<p>{_esc(report.zeta_note)}</p>")


def report_page(run: PaperRun, certificate) -> str:
    """The whole page for one reproduction run and the flown LMI design's certificate."""
    main = run.omega_d_source
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>quadpilot: the paper reproduced</title>",
             f"<style>{_STYLE}</style></head><body>",
             "<h1>Benzinane &amp; Rauh (2024), reproduced by quadpilot</h1>",
             f"<h2>Headline (omega_d from the {_esc(main)} wrench)</h2><p>{_esc(OMEGA_D_NOTE[main])}</p>",
             "<pre>" + _esc("\n".join(run.main["headline"])) + "</pre>"]
    for mode, res in run.modes.items():
        if mode != main:
            parts.append(f"<h3>The same with omega_d from the {_esc(mode)} wrench</h3>"
                         "<pre>" + _esc("\n".join(res["headline"])) + "</pre>")
    parts.append("<h2>Table 3 (ours, [the paper's])</h2>")
    parts.extend(table3_html(res, mode) for mode, res in run.modes.items())
    parts.append("<h2>Cascade check (spectral radius of the linearised cascade; &lt; 1 stable)</h2>")
    for mode, res in run.modes.items():
        parts.append(f"<h3>omega_d from the {_esc(mode)} wrench</h3>" + cascade_html(res))
    parts.append("<h2>The LMI design's certificate</h2>" + certificate_html(certificate))
    if run.sweep:
        parts.append("<h2>Figure 9: the fault sweep</h2><pre>" + _esc("\n".join(figure9_lines(run.sweep)))
                     + "</pre>")
    if run.lemniscate_width:
        parts.append("<h2>The lemniscate's half-width</h2><pre>"
                     + _esc("\n".join(width_lines(run.lemniscate_width))) + "</pre>")
    if run.plots:
        parts.append("<h2>Plots</h2>")
        parts.extend(f"<h3>{_esc(Path(p).stem)}</h3><img alt='{_esc(Path(p).stem)}' src='{png_data_uri(p)}'>"
                     for p in run.plots)
    parts.append("</body></html>")
    return "".join(parts)


def write_report(run: PaperRun, path: Path) -> Path:
    """Write `report_page` for `run` and the flown design's certificate to `path`."""
    from autopilot.control.lmi_design import flight_design, verify_certificate
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(report_page(run, verify_certificate(flight_design())), encoding="utf-8")
    return path
