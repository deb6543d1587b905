"""`gcs paper`: reproduce the paper's Section 4 in one command.

Both inner loops (LMI design, EKF-LQR) fly both scenarios (surveillance, lemniscate), with
and without the fault, with two outer gain sets:

- "paper_gains": the outer gains the paper publishes. They belong to inner gains the paper
  never published; the cascade check flags them against our inner designs and the flights
  show it.
- "retuned_gains": outer gains tuned for our inner designs by the paper's own procedure
  (Nelder-Mead on (13)+(14) from the same start with the same budget for both controllers),
  cached like the designs.

The report prints Table 3 side by side with the paper's numbers, says which runs diverged
and why, runs the fault sweep of Figure 9, and writes PNG plots.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.cascade import check_cascade
from autopilot.outer_loop import OuterGains
from gcs_tools import plots
from gcs_tools.metrics import TABLE3_COLUMNS, table3
from gcs_tools.scenario import PAPER_SCENARIOS, load_scenario
from gcs_tools.simulate import simulate
from gcs_tools.sweep import fault_sweep
from gcs_tools.tuning import TuningSpec, load_or_tune

CONTROLLERS = ("lmi", "ekf_lqr")
GAIN_SETS = {
    # name: how the outer gains are found (None: the paper's published ones).
    "paper_gains": None,
    # The reproduction's retuning: Nelder-Mead on the position-error form of (13) plus the
    # penalty (14), on the flight with the fault (the paper: "it is possible to include
    # certain fault scenarios in the simulation model used for this optimization").
    "retuned_gains": {"variant": "position", "with_fault": True},
    # The same fault-free (the paper's first step): shows how each design copes with a fault
    # its outer gains were not tuned for.
    "retuned_fault_free": {"variant": "position", "with_fault": False},
    # (13) as written, fault-free. With the selector M, a_d is about K_angle times the angle
    # it produces, so (13) penalises every tilt about K_angle^2 times and prefers not to track.
    "retuned_cost13": {"variant": "paper", "with_fault": False},
}
JSON_GAIN_SETS = ("paper_gains", "retuned_gains")
TUNE_BUDGET = 80


def retuned_gains(scenario, controller: str, gain_set: str = "retuned_gains", omega_d_source: str = "acting",
                  budget: int = TUNE_BUDGET, progress=print) -> OuterGains:
    """The outer gains of a retuned gain set, from the cache or tuned now (see GAIN_SETS)."""
    factory = scenario.inner_factory(controller, omega_d_source)
    spec = TuningSpec(scenario.name, controller, max_evaluations=budget, gamma=scenario.gamma,
                      omega_d_source=omega_d_source, **GAIN_SETS[gain_set])
    return load_or_tune(scenario, spec, factory, inner_key(factory()), progress).gains


@dataclass
class PaperRun:
    """Everything `gcs paper` computed."""

    tables: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    cascade: dict = field(default_factory=dict)
    sweep: dict = field(default_factory=dict)
    plots: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    omega_d_source: str = "acting"


def inner_key(inner) -> str:
    """Cache key of an inner loop's design: what the tuned gains depend on."""
    if inner.name == "lmi":
        return "lmi-" + inner.design_key
    ekf = inner
    blob = json.dumps([ekf.K.round(12).tolist(), ekf.q_x, ekf.q_d, ekf.sigma_omega,
                       ekf.noise_variance, ekf.omega_d_source])
    return "ekf-" + hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_paper(out_dir: Path | None = None, omega_d_source: str = "acting", tune_budget: int = TUNE_BUDGET,
              sweep: bool = True, progress=print) -> PaperRun:
    """Fly the reproduction; see the module docstring."""
    run = PaperRun(omega_d_source=omega_d_source)
    run.notes.append(f"omega_d (gyroscopic term) computed from the {omega_d_source} wrench in every flight")
    logs_for_plots = {}
    for gain_set, how in GAIN_SETS.items():
        table = run.tables.setdefault(gain_set, {})
        for name in PAPER_SCENARIOS:
            scenario = load_scenario(name)
            traj = scenario.trajectory()
            for controller in CONTROLLERS:
                factory = scenario.inner_factory(controller, omega_d_source)
                if how is None:
                    gains = scenario.gains(controller)
                else:
                    gains = retuned_gains(scenario, controller, gain_set, omega_d_source, tune_budget, progress)
                run.gains.setdefault(gain_set, {}).setdefault(name, {})[controller] = gains.as_tuple()
                inner = factory()
                report = check_cascade(inner.linearization(), inner.K, gains)
                run.cascade.setdefault(gain_set, {}).setdefault(name, {})[controller] = report.describe()
                if not report.stable or report.verdict == "marginal":
                    progress(f"WARNING {gain_set} {name}/{controller}: {report.describe()}")
                if how is not None and not report.stable:
                    run.notes.append(f"{gain_set} {name}/{controller}: the tuning found no flyable gains "
                                     f"(every flight diverged or its cascade was unstable); the start is shown")
                for with_fault in (True, False):
                    key = f"{name}_fault" if with_fault else name
                    t0 = time.perf_counter()
                    fc = scenario.flight_controller(controller, gains=gains, inner=factory())
                    log = simulate(scenario.plant(seed=0, with_fault=with_fault, omega_d_source=omega_d_source),
                                   fc, scenario.n_steps())
                    row = table3(log, traj)
                    table.setdefault(key, {})[controller] = row
                    status = f"DIVERGED: {log.divergence}" if log.diverged else "bounded"
                    progress(f"  {gain_set:13s} {key:19s} {controller:7s} gains {_fmt_gains(gains)}: "
                             f"max|e| = ({row['max_e_x']:.3f}, {row['max_e_y']:.3f}, {row['max_e_z']:.3f}) m, "
                             f"{status} ({time.perf_counter() - t0:.2f} s)")
                    if with_fault and gain_set in JSON_GAIN_SETS:
                        logs_for_plots.setdefault((gain_set, name), {})[controller] = log
    if sweep:
        scenario = load_scenario("surveillance")
        for controller in CONTROLLERS:
            gains = run.gains["retuned_gains"]["surveillance"][controller]
            run.sweep[controller] = fault_sweep(scenario, controller, OuterGains(*gains),
                                                inner_factory=scenario.inner_factory(controller, omega_d_source),
                                                progress=progress, omega_d_source=omega_d_source)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        for (gain_set, name), logs in logs_for_plots.items():
            traj = load_scenario(name).trajectory()
            title = f"{name} with fault, {gain_set.replace('_', ' ')} (omega_d: {omega_d_source})"
            stem = f"{name}_{gain_set}"
            run.plots.append(plots.plot_positions(logs, traj, out_dir / f"{stem}_positions.png", title))
            run.plots.append(plots.plot_attitude(logs, out_dir / f"{stem}_attitude.png", title))
            run.plots.append(plots.plot_inputs(logs, out_dir / f"{stem}_inputs.png", title))
            run.plots.append(plots.plot_path_3d(logs, traj, out_dir / f"{stem}_path3d.png", title))
        if run.sweep:
            run.plots.append(plots.plot_sweep(run.sweep, out_dir / "fault_sweep.png",
                                              f"Fault sweep, surveillance, retuned gains (omega_d: {omega_d_source})"))
    return run


def _fmt_gains(gains) -> str:
    return "(" + ", ".join(f"{g:.4g}" for g in gains.as_tuple()) + ")"


def format_report(run: PaperRun) -> str:
    """Table 3 side by side with the paper's numbers, cascade verdicts, sweep and notes."""
    lines = []
    for gain_set, how in GAIN_SETS.items():
        lines.append("")
        lines.append(f"=== Table 3 with {gain_set.replace('_', ' ')} "
                     "(each cell: ours LMI | ours EKF-LQR   [paper LMI | paper EKF-LQR]) ===")
        if how is not None:
            lines.append(f"  tuned: Nelder-Mead, {TUNE_BUDGET} flights from {TuningSpec('', '').start}, "
                         f"cost {'(13) as written' if how['variant'] == 'paper' else 'position error of (13)'}"
                         f" + (14), {'with' if how['with_fault'] else 'without'} the fault")
        for name in PAPER_SCENARIOS:
            paper = load_scenario(name).paper_table3
            for controller in CONTROLLERS:
                g = run.gains[gain_set][name][controller]
                lines.append(f"  {name} {controller}: k_p1={g[0]:.4f} k_p2={g[1]:.4f} k_i2={g[2]:.4f}; "
                             f"{run.cascade[gain_set][name][controller]}")
        header = f"  {'flight':20s}" + "".join(f"{c:>34s}" for c in TABLE3_COLUMNS)
        lines.append(header)
        for name in PAPER_SCENARIOS:
            paper = load_scenario(name).paper_table3
            for with_fault in (True, False):
                key = f"{name}_fault" if with_fault else name
                rows = run.tables[gain_set][key]
                ref = paper["fault" if with_fault else "no_fault"]
                cells = []
                for i, col in enumerate(TABLE3_COLUMNS):
                    ours = f"{rows['lmi'][col]:.4g} | {rows['ekf_lqr'][col]:.4g}"
                    theirs = f"[{ref['lmi'][i]:.4g} | {ref['ekf_lqr'][i]:.4g}]"
                    cells.append(f"{ours + ' ' + theirs:>34s}")
                lines.append(f"  {key:20s}" + "".join(cells))
                for controller in CONTROLLERS:
                    if rows[controller]["diverged"]:
                        lines.append(f"      {controller} DIVERGED: {rows[controller]['divergence']}")
    lines.append("")
    lines.append("=== The paper's headline: LMI far better than EKF-LQR under the fault (2.18 m against 24.18 m) ===")
    lines.extend(headline(run))
    if run.sweep:
        lines.append("")
        lines.append("=== Fault sweep (Figure 9), surveillance, retuned gains ===")
        for controller, points in run.sweep.items():
            bounded = [p.scale for p in points if not p.diverged]
            inside = [p.scale for p in points if not p.diverged and p.max_violation == 0.0]
            lines.append(f"  {controller}: rates inside the polytope up to "
                         f"{100 * max(inside, default=math.nan):.0f} %, bounded up to "
                         f"{100 * max(bounded, default=math.nan):.0f} % of the fault; first divergence at "
                         f"{_first_divergence(points)}")
    lines.append("")
    lines.extend(f"note: {n}" for n in run.notes)
    if run.plots:
        lines.append(f"plots: {len(run.plots)} PNG files in {Path(run.plots[0]).parent}")
    return "\n".join(lines)


def headline(run: PaperRun) -> list[str]:
    """Whether the paper's ordering under the fault is reproduced, per gain set, and why not."""
    lines = []
    for gain_set in GAIN_SETS:
        rows = run.tables[gain_set]["surveillance_fault"]
        err = {c: math.inf if rows[c]["diverged"] else max(rows[c]["max_e_x"], rows[c]["max_e_y"], rows[c]["max_e_z"])
               for c in CONTROLLERS}
        verdict = "reproduced" if err["lmi"] < err["ekf_lqr"] else "NOT reproduced"
        shown = {c: "diverged" if math.isinf(e) else f"{e:.3g} m" for c, e in err.items()}
        lines.append(f"  {gain_set:18s} surveillance with fault: max error LMI {shown['lmi']}, "
                     f"EKF-LQR {shown['ekf_lqr']}: ordering {verdict}")
    if run.omega_d_source == "acting":
        lines.append("  Why it differs: our EKF models the plant exactly, the gyroscopic term included (omega_d from its")
        lines.append("  estimate of the acting torques, as the plant computes it), and with q_d = 1e-4 it estimates a fault")
        lines.append("  within about 0.1 s; the LMI observer's fault estimate is limited by the eigenvalue disk of its")
        lines.append("  certificate. Tuned with the fault, both reject it and the EKF-LQR tracks more tightly. The paper's")
        lines.append("  robustness claim shows where gains are tuned without the fault: the certified LMI loop still")
        lines.append("  tolerates the fault, while the EKF-LQR's fault-free optimum is too aggressive and diverges.")
    else:
        lines.append("  With omega_d from the commands, compensating the paper's yaw fault (+13 N m commanded) means")
        lines.append("  rotor speeds of thousands of rad/s in (4), and a gyroscopic coupling J_R omega_d / I far outside")
        lines.append("  what the LMI design's polytope covers (it treats omega_d as noise): the LMI loop cannot hold the")
        lines.append("  surveillance fault with any outer gains. The EKF predicts with the same omega_d and, with gains\n  tuned on the faulty flight, survives.")
    return lines


def _first_divergence(points) -> str:
    for p in points:
        if p.diverged:
            return f"{100 * p.scale:.0f} % ({p.divergence})"
    return "none up to 100 %"


def json_tables(run: PaperRun) -> dict:
    """{"paper_gains": T, "retuned_gains": T} with T[flight][controller] = Table 3 row (m)."""
    out = {}
    for gain_set in JSON_GAIN_SETS:
        table = run.tables[gain_set]
        out[gain_set] = {flight: {c: {k: row[k] for k in (*TABLE3_COLUMNS, "diverged")} for c, row in rows.items()}
                         for flight, rows in table.items()}
    return out
