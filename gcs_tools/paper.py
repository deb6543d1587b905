"""`gcs paper`: reproduce the paper's Section 4 in one command, and say why it comes out so.

Both inner loops (LMI design, EKF-LQR) fly both scenarios (surveillance, lemniscate), with
and without the fault, in three outer gain sets (`GAIN_SETS`):

- "paper_gains": the outer gains the paper publishes. They belong to inner gains the paper
  never published; the cascade check flags them against our inner designs and the flights
  show it.
- "fault_free_gains": the paper's procedure (section 3.3: tuned "firstly ... for a
  fault-free system model", gamma = 0 in the first scenario), then flown with the fault.
  This is the headline.
- "retuned_gains": the same Nelder-Mead search on the flight with the fault.

Everything runs in both omega_d modes (`OMEGA_D_MODES`): the gyroscopic term from the wrench
acting on the plant (our default) or from the commands (method.md section 1). Per gain set
the cascade is checked fault-free, with the thrust fault's cut of the horizontal gain
(`autopilot.control.cascade.thrust_cut`) and at the compensated fault's operating point; the
headline's explanation is assembled from those checks and from the headline flight with
each part of the fault alone. Figure 9 is swept in both modes against the inner loop's
|omega_d| stability limit, and the lemniscate against its free half-width n_a.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from autopilot.control.cascade import check_at_fault, check_cascade, fault_operating_point, omega_d_limit, thrust_cut
from autopilot.control.outer_loop import OuterGains
from gcs_tools import plots
from gcs_tools.metrics import TABLE3_COLUMNS, table3
from gcs_tools.paper_flights import PAPER_SCENARIOS, load_scenario
from gcs_tools.paper_pool import FigureTask, FlightPool, PlotTask, PointTask, RowTask, scenario_key
from gcs_tools.simulate import simulate
from gcs_tools.sweep import fault_sweep
from gcs_tools.tuning import TuningResult, TuningSpec, load_or_tune
from quadwire.airframe import TABLE2

CONTROLLERS = ("lmi", "ekf_lqr")
OMEGA_D_MODES = ("acting", "command")
"""How the plant computes omega_d: from the acting wrench (faults included; our default) or
from the commands (method.md section 1). The main tables use one (`PaperRun.omega_d_source`),
and every part of the report is also run in the other."""
GAIN_SETS = {
    # name: how the outer gains are found (None: the paper's published ones).
    "paper_gains": None,
    # The paper's procedure (section 3.3, "firstly used for a fault-free system model";
    # section 4, gamma = 0 in the first scenario): Nelder-Mead on the position-error form of
    # (13) plus (14), on the flight without the fault; then flown with the fault. The headline.
    "fault_free_gains": {"variant": "position", "with_fault": False},
    # The same on the flight with the fault (the paper: "it is possible to include certain
    # fault scenarios in the simulation model used for this optimization").
    "retuned_gains": {"variant": "position", "with_fault": True},
}
HEADLINE_SET = "fault_free_gains"
"""The gain set of the headline, of Figure 9 and of the lemniscate width sweep."""
TUNE_BUDGET = 80
LEMNISCATE_WIDTHS = (0.5, 0.75, 1.0, 1.35)
"""Half-widths n_a [m] of the lemniscate sweep; the scenario file's is a reconstruction."""
GROWTH_TO_DIVERGE = 1e6
"""Growth that takes a mode from the noise level (about 1e-3 m or rad) to a divergence."""
SLOW_GROWTH_TIME = (65.0 - 22.0) / math.log(GROWTH_TO_DIVERGE)
"""e-folding time [s] above which an unstable cascade mode cannot diverge in the 43 s after
the fault (it grows less than GROWTH_TO_DIVERGE): 3.1 s."""


def tuned(scenario, controller: str, gain_set: str, omega_d_source: str = "acting",
          budget: int = TUNE_BUDGET, progress=print) -> TuningResult:
    """The tuning result of a tuned gain set (`GAIN_SETS`), from the cache or tuned now."""
    memo_key = (scenario_key(scenario), controller, gain_set, omega_d_source, budget)
    if _TUNED_IN_RUN is not None and memo_key in _TUNED_IN_RUN:
        return _TUNED_IN_RUN[memo_key]
    factory = scenario.inner_factory(controller, omega_d_source)
    spec = TuningSpec(scenario.name, controller, max_evaluations=budget, gamma=scenario.gamma,
                      omega_d_source=omega_d_source, **GAIN_SETS[gain_set])
    result = load_or_tune(scenario, spec, factory, inner_key(factory()), progress)
    if _TUNED_IN_RUN is not None:
        _TUNED_IN_RUN[memo_key] = result
    return result


_TUNED_IN_RUN: dict | None = None
"""The tunings looked up during a `run_paper` (each is asked for twice: for the flights flown
ahead and for the report; a look-up builds the inner loop and checks the cascade, ~30 ms)."""


def retuned_gains(scenario, controller: str, gain_set: str = "retuned_gains", omega_d_source: str = "acting",
                  budget: int = TUNE_BUDGET, progress=print) -> OuterGains:
    """The outer gains of a tuned gain set (see GAIN_SETS), from the cache or tuned now."""
    return tuned(scenario, controller, gain_set, omega_d_source, budget, progress).gains


@dataclass
class PaperRun:
    """Everything `gcs paper` computed.

    Attributes
    ----------
    omega_d_source : str
        The omega_d mode of the main tables.
    modes : dict
        {mode: `run_mode` result} for every mode flown.
    sweep : dict
        {mode: `run_sweep` result} (Figure 9).
    lemniscate_width : dict
        `run_width_sweep` result, in the main mode.
    """

    omega_d_source: str = "acting"
    modes: dict = field(default_factory=dict)
    sweep: dict = field(default_factory=dict)
    lemniscate_width: dict = field(default_factory=dict)
    plots: list = field(default_factory=list)
    flights: FlightPool = field(default_factory=FlightPool)
    """The flights' results (flown ahead in parallel processes, or one by one as asked for)."""

    @property
    def main(self) -> dict:
        return self.modes[self.omega_d_source]


def inner_key(inner) -> str:
    """Cache key of an inner loop's design: what the tuned gains depend on."""
    if inner.name == "lmi":
        return "lmi-" + inner.design_key
    ekf = inner
    # K to 9 significant digits: LAPACK builds differ in its last bits (K.round(12) gave another
    # key on a fresh install, and every shipped EKF-LQR tuning was missed and re-tuned).
    gain = [float(f"{g:.8e}") for g in ekf.K.ravel()]
    blob = json.dumps([gain, ekf.q_x, ekf.q_d, ekf.sigma_omega, ekf.noise_variance, ekf.omega_d_source])
    return "ekf-" + hashlib.sha256(blob.encode()).hexdigest()[:16]


def fly(scenario, controller: str, gains: OuterGains, omega_d_source: str, with_fault: bool = True):
    """One flight; returns (Table 3 row with `bounded` and `max_error` [m], log)."""
    fc = scenario.flight_controller(controller, gains=gains, inner=scenario.inner_factory(controller, omega_d_source)())
    log = simulate(scenario.plant(seed=0, with_fault=with_fault, omega_d_source=omega_d_source), fc,
                   scenario.n_steps())
    return row_of_flight(scenario, log), log


def row_of_flight(scenario, log) -> dict:
    """The Table 3 row of a flight of `scenario` (`fly`), with `bounded` and `max_error` [m]."""
    row = table3(log, scenario.trajectory())
    row["bounded"] = not log.diverged
    row["max_error"] = max(row["max_e_x"], row["max_e_y"], row["max_e_z"])
    if log.diverged:
        row["diverged_at"] = float(log.t[-1])
    return row


def _report_json(report, omega_d: float = 0.0) -> dict:
    return {"verdict": report.verdict, "spectral_radius": report.spectral_radius,
            "slowest_decay_rate": report.slowest_decay_rate, "thrust_cut": report.thrust_cut,
            "omega_d": omega_d, "text": report.describe()}


def cascade_checks(scenario, controller: str, gains: OuterGains, omega_d_source: str) -> dict:
    """The cascade check of a gain set: fault-free, with the thrust fault's cut of k_p1
    (`thrust_cut`), and at the compensated full fault's operating point in this omega_d mode
    (cut and gyroscopic coupling, `check_at_fault`)."""
    inner = scenario.inner_factory(controller, omega_d_source)()
    lin = inner.linearization()
    cut = thrust_cut(scenario.fault.d_thrust)
    _, omega_d = fault_operating_point(scenario.fault, 1.0, omega_d_source)
    return {"fault_free": _report_json(check_cascade(lin, inner.K, gains)),
            "thrust_cut": _report_json(check_cascade(lin, inner.K, gains, thrust_cut=cut)),
            "at_fault": _report_json(check_at_fault(inner, gains, scenario.fault, 1.0, omega_d_source), omega_d)}


def _tuning_json(result) -> dict | None:
    if result is None:
        return None
    return {"found": result.found, "outcome": result.outcome(), "cost": result.cost,
            "evaluations": result.evaluations}


def run_gain_set(gain_set: str, omega_d_source: str, budget: int, progress, flights: FlightPool) -> dict:
    """Table 3 of one gain set in one mode: gains, tuning outcome, cascade checks, flights."""
    out = {"gains": {}, "tuning": {}, "cascade": {}, "flights": {}}
    for name in PAPER_SCENARIOS:
        scenario = load_scenario(name)
        for controller in CONTROLLERS:
            result = None
            if GAIN_SETS[gain_set] is None:
                gains = scenario.gains(controller)
            else:
                result = tuned(scenario, controller, gain_set, omega_d_source, budget, progress)
                gains = result.gains
            out["gains"].setdefault(name, {})[controller] = list(gains.as_tuple())
            out["tuning"].setdefault(name, {})[controller] = _tuning_json(result)
            out["cascade"].setdefault(name, {})[controller] = cascade_checks(scenario, controller, gains,
                                                                             omega_d_source)
            for with_fault in (True, False):
                key = f"{name}_fault" if with_fault else name
                row, seconds = flights.get(RowTask(scenario, controller, gains, omega_d_source, with_fault))
                out["flights"].setdefault(key, {})[controller] = row
                status = f"DIVERGED: {row.get('divergence')}" if row["diverged"] else "bounded"
                progress(f"  [{omega_d_source:7s}] {gain_set:16s} {key:19s} {controller:7s} gains {_fmt_gains(gains)}: "
                         f"max|e| = {row['max_error']:.3f} m, {status} ({seconds:.2f} s)")
    return out


def fault_parts(fault) -> dict:
    """The fault split into its thrust part and its torque part (for the headline's why)."""
    return {"thrust_only": replace(fault, d_tau_phi=0.0, d_tau_theta=0.0, d_tau_psi=0.0),
            "torques_only": replace(fault, d_thrust=0.0)}


def run_decomposition(mode_result: dict, omega_d_source: str, progress, flights: FlightPool) -> dict:
    """The headline flight (surveillance, HEADLINE_SET) with each part of the fault alone."""
    base = load_scenario("surveillance")
    out = {}
    for part, fault in fault_parts(base.fault).items():
        scenario = replace(base, fault=fault)
        for controller in CONTROLLERS:
            gains = OuterGains(*mode_result[HEADLINE_SET]["gains"]["surveillance"][controller])
            row, _ = flights.get(RowTask(scenario, controller, gains, omega_d_source))
            out.setdefault(part, {})[controller] = {k: row[k] for k in ("max_error", "bounded", "diverged_at")
                                                    if k in row}
            progress(f"  [{omega_d_source:7s}] {HEADLINE_SET} surveillance, {part:12s} {controller:7s}: "
                     f"max|e| = {row['max_error']:.3f} m, {'bounded' if row['bounded'] else 'DIVERGED'}")
    return out


def run_mode(omega_d_source: str, budget: int = TUNE_BUDGET, progress=print, flights: FlightPool | None = None) -> dict:
    """Table 3 in every gain set, the fault decomposition and the headline, in one omega_d mode."""
    flights = FlightPool() if flights is None else flights
    out = {gain_set: run_gain_set(gain_set, omega_d_source, budget, progress, flights) for gain_set in GAIN_SETS}
    out["decomposition"] = run_decomposition(out, omega_d_source, progress, flights)
    out["headline"] = headline(out, omega_d_source)
    return out


# --- the headline: derived from the numbers of one mode ---------------------------------

LABEL = {"lmi": "LMI", "ekf_lqr": "EKF-LQR"}


def _err(row: dict) -> float:
    return row["max_error"] if row["bounded"] else math.inf


def _shown(row: dict) -> str:
    if row["bounded"]:
        return f"{row['max_error']:.3g} m"
    return f"diverged at {row['diverged_at']:.1f} s" if "diverged_at" in row else "diverged"


def _winner(rows: dict) -> str:
    e = {c: _err(rows[c]) for c in CONTROLLERS}
    if all(math.isinf(v) for v in e.values()):
        return "neither"
    return LABEL[min(e, key=e.get)]


def _growth(rep: dict) -> str:
    """The cascade check in a few words: verdict, radius and, if unstable, how fast."""
    text = f"{rep['verdict']}, rho = {rep['spectral_radius']:.6f}"
    if rep["verdict"] == "unstable":
        text += f", e-folding {-1 / rep['slowest_decay_rate']:.3g} s"
    return text


def _fast(rep: dict) -> bool:
    """Unstable and growing fast enough to show in the 43 s after the fault."""
    return rep["verdict"] == "unstable" and -1 / rep["slowest_decay_rate"] < SLOW_GROWTH_TIME


def explain(controller: str, gain_set: dict, decomposition: dict, omega_d_source: str) -> str:
    """Why one controller's headline flight ended as it did, from the checks and flights."""
    casc = gain_set["cascade"]["surveillance"][controller]
    row = gain_set["flights"]["surveillance_fault"][controller]
    thrust, torques = decomposition["thrust_only"][controller], decomposition["torques_only"][controller]
    cut, free, at = casc["thrust_cut"], casc["fault_free"], casc["at_fault"]
    hover = TABLE2.m * TABLE2.g
    parts = f"the thrust fault alone: {_shown(thrust)}, the torque faults alone: {_shown(torques)}"
    cut_text = (f"the z loop then commands {hover / cut['thrust_cut']:.1f} N while {hover:.1f} N act, and (10) divides "
                f"by the commanded thrust, so k_p1 is cut to {cut['thrust_cut']:.2f}x; the cascade check with that "
                f"cut: {_growth(cut)} (fault-free: {_growth(free)})")
    at_text = f"at the compensated fault's omega_d = {at['omega_d']:.0f} rad/s: {_growth(at)}"
    if not row["bounded"]:
        causes = []
        if _fast(cut) and not thrust["bounded"]:
            causes.append(f"the thrust fault through the gain cut: {cut_text}")
        if _fast(at) and not torques["bounded"]:
            causes.append(f"the torque faults through the gyroscopic coupling they command: {at_text}")
        if causes:
            why = f"{parts}; " + "; and ".join(causes) + "."
        else:
            why = f"the linear checks do not explain it ({parts}; {cut_text}; {at_text}): a nonlinear effect."
        return f"{LABEL[controller]} {_shown(row)}: {why}"
    why = f"bounded ({parts}); {cut_text}"
    if cut["verdict"] == "unstable" and not _fast(cut):
        why += f", too slow to diverge in the 43 s after the fault (e-folding above {SLOW_GROWTH_TIME:.1f} s)"
    if omega_d_source == "command":
        why += f"; {at_text}"
    return f"{LABEL[controller]} {_shown(row)}: {why}."


def headline(mode_result: dict, omega_d_source: str) -> list[str]:
    """The headline paragraph of one omega_d mode: the paper's procedure, why, and how the
    answer depends on the gain set. Every clause is chosen from the numbers in `mode_result`."""
    paper = load_scenario("surveillance").paper_table3
    ref = {k: {c: max(paper[k][c][:3]) for c in CONTROLLERS} for k in ("fault", "no_fault")}
    hs = mode_result[HEADLINE_SET]
    fault, free = hs["flights"]["surveillance_fault"], hs["flights"]["surveillance"]
    lmi_wins = _err(fault["lmi"]) < _err(fault["ekf_lqr"])
    lines = [f"The paper's procedure (gains tuned without the fault, gamma = 0, then flown with it; omega_d from "
             f"the {omega_d_source} wrench): with the fault LMI {_shown(fault['lmi'])}, EKF-LQR "
             f"{_shown(fault['ekf_lqr'])} [paper {ref['fault']['lmi']:.3g} | {ref['fault']['ekf_lqr']:.3g} m]: "
             f"the paper's ordering is {'reproduced' if lmi_wins else 'NOT reproduced'}."]
    same = (_err(free["lmi"]) < _err(free["ekf_lqr"])) == (ref["no_fault"]["lmi"] < ref["no_fault"]["ekf_lqr"])
    lines.append(f"Without the fault: LMI {_shown(free['lmi'])}, EKF-LQR {_shown(free['ekf_lqr'])} "
                 f"[paper {ref['no_fault']['lmi']:.3g} | {ref['no_fault']['ekf_lqr']:.3g} m]: "
                 f"{'the paper order' if same else 'the order is reversed against the paper'}.")
    lines.extend(explain(c, hs, mode_result["decomposition"], omega_d_source) for c in CONTROLLERS)
    torques_ok = all(mode_result["decomposition"]["torques_only"][c]["bounded"] for c in CONTROLLERS)
    if lmi_wins and torques_ok and not fault["ekf_lqr"]["bounded"]:
        lines.append("So the difference is the outer loops' margin under the thrust fault's gain cut, not the LMI "
                     "certificate: both inner loops hold the torque faults alone.")
    winners = {gs: _winner(mode_result[gs]["flights"]["surveillance_fault"]) for gs in GAIN_SETS if GAIN_SETS[gs]}
    if len(set(winners.values())) > 1:
        lines.append("Which controller wins under the fault depends on where the tuner lands: "
                     + "; ".join(f"{gs.replace('_', ' ')}: {w}" for gs, w in winners.items()) + ".")
    else:
        lines.append(f"Every tuned gain set gives the same winner under the fault: {next(iter(winners.values()))}.")
    for gs in GAIN_SETS:
        for name, per in mode_result[gs]["tuning"].items():
            for c, t in per.items():
                if t is not None and not t["found"]:
                    lines.append(f"{gs.replace('_', ' ')} {name}/{LABEL[c]}: the search is {t['outcome']}; "
                                 "its row flies the start and is not a verdict on what gains could do.")
    return lines


# --- Figure 9 in both modes --------------------------------------------------------------

SWEEP_SCALES = tuple(float(s) for s in np.linspace(0.0, 1.0, 21))
RATE_BOUND = 12 * math.pi
"""The polytope's bound on each Euler rate [rad/s] (section 4)."""


def _first_scale(flags: list, scales) -> float | None:
    return next((s for s, f in zip(scales, flags) if f), None)


SWEEP_SETS = (HEADLINE_SET, "retuned_gains")
"""Gain sets of Figure 9: the paper's procedure and, for contrast, the gains tuned with the fault."""


def run_sweep(mode_result: dict, omega_d_source: str, scales=SWEEP_SCALES, progress=print,
              flights: FlightPool | None = None) -> dict:
    """Figure 9 in one omega_d mode, per gain set of SWEEP_SETS, and what the design predicts.

    Returns
    -------
    dict
        scales; omega_d_needed [rad/s per scale] (`fault_operating_point`); omega_d_limit
        {controller: rad/s} (`omega_d_limit`) and limit_scale {controller: first scale whose
        needed omega_d exceeds it}; gain_sets {gain set: {gains, points [SweepPoint.to_json()],
        first_divergence {controller: scale or None}, cascade_scale {controller: first scale
        whose check at the fault's operating point grows fast enough to diverge (`_fast`)}}}.
    """
    flights = FlightPool() if flights is None else flights
    scenario = load_scenario("surveillance")
    needed = [fault_operating_point(scenario.fault, s, omega_d_source)[1] for s in scales]
    out = {"scales": list(scales), "omega_d_needed": needed, "rate_bound": RATE_BOUND,
           "omega_d_limit": {}, "limit_scale": {}, "gain_sets": {}}
    for controller in CONTROLLERS:
        limit = omega_d_limit(scenario.inner_factory(controller, omega_d_source)())
        out["omega_d_limit"][controller] = limit
        out["limit_scale"][controller] = _first_scale([w > limit for w in needed], scales)
    for gain_set in SWEEP_SETS:
        res = out["gain_sets"][gain_set] = {"gains": {}, "points": {}, "first_divergence": {}, "cascade_scale": {}}
        for controller in CONTROLLERS:
            gains = OuterGains(*mode_result[gain_set]["gains"]["surveillance"][controller])
            factory = scenario.inner_factory(controller, omega_d_source)

            def point(scale, controller=controller, gains=gains):
                return flights.get(PointTask(scenario, controller, gains, omega_d_source, scale, RATE_BOUND))[0]
            points = fault_sweep(scenario, controller, gains, scales=scales, rate_bound=RATE_BOUND,
                                 inner_factory=factory, progress=progress, point=point, omega_d_source=omega_d_source)
            res["gains"][controller] = list(gains.as_tuple())
            res["points"][controller] = [p.to_json() for p in points]
            res["first_divergence"][controller] = _first_scale([p.diverged for p in points], scales)
            inner = factory()
            checks = [_report_json(check_at_fault(inner, gains, scenario.fault, s, omega_d_source)) for s in scales]
            res["cascade_scale"][controller] = _first_scale([_fast(r) for r in checks], scales)
    return out


def _pct(scale) -> str:
    return "none up to 100 %" if scale is None else f"{100 * scale:.0f} %"


def figure9_lines(sweeps: dict) -> list[str]:
    """Per mode, gain set and controller what the sweep shows and what the design predicted,
    then the paragraph on the paper's regimes; every number from `sweeps`."""
    lines = []
    for mode, sw in sweeps.items():
        lines.append(f"  omega_d from the {mode} wrench; inner-loop |omega_d| limits "
                     + ", ".join(f"{LABEL[c]} {sw['omega_d_limit'][c]:.0f} rad/s (needed from "
                                 f"{_pct(sw['limit_scale'][c])})" for c in CONTROLLERS))
        for gain_set, res in sw["gain_sets"].items():
            for c in CONTROLLERS:
                bounded = [p for p in res["points"][c] if p["bounded"]]
                max_rate = max((p["max_rate"] for p in bounded), default=math.nan)
                inside = all(p["max_violation"] == 0.0 for p in bounded)
                lines.append(f"    {gain_set:16s} {LABEL[c]:7s}: diverges from {_pct(res['first_divergence'][c])}; "
                             f"cascade at the fault predicts {_pct(res['cascade_scale'][c])}; bounded flights' max "
                             f"rate {max_rate:.1f} rad/s ({'inside' if inside else 'outside'} the "
                             f"{sw['rate_bound']:.1f} rad/s polytope)")
    lines.append("")
    lines.extend(_regimes_paragraph(sweeps))
    return lines


def _regimes_paragraph(sweeps: dict) -> list[str]:
    """Why the paper's three regimes (0-70 % stable, 70-74 % slow loss, 80-100 % divergence)
    do and do not appear."""
    text = []
    for mode, sw in sweeps.items():
        div = {gs: res["first_divergence"]["lmi"] for gs, res in sw["gain_sets"].items()}
        full, limit = sw["omega_d_needed"][-1], sw["omega_d_limit"]["lmi"]
        if all(d is None for d in div.values()):
            text.append(f"With omega_d from the {mode} wrench the LMI sweep is flat (bounded up to 100 % in every "
                        f"gain set): the compensated fault leaves omega_d at {full:.0f} rad/s, far below the inner "
                        f"loop's limit of {limit:.0f} rad/s, so no threshold appears.")
            continue
        needed = {gs: sw["omega_d_needed"][sw["scales"].index(d)] for gs, d in div.items() if d is not None}
        text.append(f"With omega_d from the {mode} wrench the LMI loop diverges from "
                    + ", ".join(f"{_pct(d)} ({gs.replace('_', ' ')}, omega_d needed {needed[gs]:.0f} rad/s)"
                                for gs, d in div.items() if d is not None)
                    + f": compensating the fault needs omega_d up to {full:.0f} rad/s, and the inner loop, whose "
                    f"observer does not model the gyroscopic term, is unstable above {limit:.0f} rad/s (needed from "
                    f"{_pct(sw['limit_scale']['lmi'])}). Faster outer loops lose stability earlier, as the cascade "
                    "check at the fault predicts. The threshold comes from omega_d, not from the rate polytope "
                    "the paper names (the bounded flights stay inside it).")
    paper = load_scenario("surveillance").paper_table3["fault"]["lmi"]
    # Per mode: does the LMI loop hold the full fault (Table 3) and show a threshold (Figure 9)?
    holds = {m: sw["gain_sets"][HEADLINE_SET]["points"]["lmi"][-1]["bounded"] for m, sw in sweeps.items()}
    threshold = {m: sw["gain_sets"][HEADLINE_SET]["first_divergence"]["lmi"] is not None for m, sw in sweeps.items()}
    if not any(holds[m] and threshold[m] for m in sweeps):
        text.append("No mode gives both of the paper's results: its Figure 9 has the full fault diverging (80-100 %), "
                    f"its Table 3 has the LMI loop bounded under the full fault (max e_x {paper[0]:.2f} m), which "
                    "contradict each other. Here "
                    + "; ".join(f"omega_d from the {m} wrench: {'holds' if holds[m] else 'loses'} the full fault, "
                                f"{'a' if threshold[m] else 'no'} threshold" for m in sweeps)
                    + ". The paper's 70-74 % regime (a slow loss of stability) has no counterpart.")
    return text


# --- the lemniscate's free width ---------------------------------------------------------

def lemniscate_with_width(scenario, n_a: float):
    """The lemniscate scenario with half-width n_a [m] (centre and altitude kept)."""
    climb, lem = scenario.segments
    cx, cy = lem.get("center", (0.0, 0.0))
    climb = {**climb, "to": [cx + n_a, cy, lem.get("altitude", climb["to"][2])]}
    return replace(scenario, segments=(climb, {**lem, "half_width": n_a}))


def run_width_sweep(mode_result: dict, omega_d_source: str, widths=LEMNISCATE_WIDTHS, progress=print,
                    flights: FlightPool | None = None) -> dict:
    """Max errors and RMS columns of the faulty lemniscate against n_a, headline gains."""
    flights = FlightPool() if flights is None else flights
    base = load_scenario("lemniscate")
    paper = base.paper_table3["fault"]
    out = {"gain_set": HEADLINE_SET, "chosen_n_a": base.segments[1]["half_width"], "points": [],
           "paper": {c: {"max_error": max(paper[c][:3]), "rms": paper[c][3:]} for c in CONTROLLERS}}
    for n_a in widths:
        scenario = lemniscate_with_width(base, n_a)
        point = {"n_a": n_a}
        for c in CONTROLLERS:
            gains = OuterGains(*mode_result[HEADLINE_SET]["gains"]["lemniscate"][c])
            row, _ = flights.get(RowTask(scenario, c, gains, omega_d_source))
            point[c] = {k: row[k] for k in (*TABLE3_COLUMNS, "max_error", "bounded")}
        progress(f"  lemniscate n_a = {n_a:.2f} m: max|e| LMI {point['lmi']['max_error']:.3f} m, "
                 f"EKF-LQR {point['ekf_lqr']['max_error']:.3f} m")
        out["points"].append(point)
    return out


def width_lines(width: dict) -> list[str]:
    """The n_a sweep, the chosen width as a reconstruction, the RMS columns as a check."""
    lines = [f"  {'n_a [m]':>8s} {'LMI max|e| [m]':>15s} {'EKF-LQR max|e| [m]':>19s}   RMS x, y, z LMI [m]"]
    for p in width["points"]:
        lines.append(f"  {p['n_a']:8.2f} {_shown(p['lmi']):>15s} {_shown(p['ekf_lqr']):>19s}   "
                     + ", ".join(f"{p['lmi'][f'rms_{a}']:.3f}" for a in "xyz"))
    ref = width["paper"]
    chosen = next(p for p in width["points"] if p["n_a"] == width["chosen_n_a"])
    lines.append(f"  paper: LMI {ref['lmi']['max_error']:.3g} m, EKF-LQR {ref['ekf_lqr']['max_error']:.3g} m, "
                 f"RMS LMI " + ", ".join(f"{r:.3f}" for r in ref["lmi"]["rms"]))
    lo, hi = width["points"][0], width["points"][-1]
    lines.append(f"  The paper gives no n_a. Ours, {width['chosen_n_a']} m, is a reconstruction, and the max errors "
                 f"scale with it (LMI {lo['lmi']['max_error']:.2f} m at {lo['n_a']} m, {hi['lmi']['max_error']:.2f} m "
                 f"at {hi['n_a']} m). The centre and altitude were fitted to the paper's RMS columns at the chosen "
                 f"width, so those columns agree by construction (LMI "
                 + ", ".join(f"{chosen['lmi'][f'rms_{a}']:.3f}" for a in "xyz")
                 + " m): a consistency check, not evidence.")
    return lines


# --- the whole run -----------------------------------------------------------------------

def run_paper(out_dir: Path | None = None, omega_d_source: str = "acting", tune_budget: int = TUNE_BUDGET,
              sweep: bool = True, progress=print, modes=OMEGA_D_MODES, width: bool = True, jobs: int = 1,
              scheduler: str | None = None) -> PaperRun:
    """Fly the reproduction in every omega_d mode of `modes`; see the module docstring.

    With jobs > 1 (local processes) or a Dask `scheduler` address, every flight (and the flight
    plots) is flown ahead in parallel (`gcs_tools.paper_pool`), once the gains are known
    (tuned first where the cache lacks them); the report is then assembled in its usual order
    from the same results it would have flown one by one."""
    global _TUNED_IN_RUN
    _TUNED_IN_RUN = {}
    try:
        return _run_paper(out_dir, omega_d_source, tune_budget, sweep, progress, modes, width, jobs, scheduler)
    finally:
        _TUNED_IN_RUN = None


def _run_paper(out_dir, omega_d_source, tune_budget, sweep, progress, modes, width, jobs, scheduler) -> PaperRun:
    modes = (omega_d_source,) + tuple(m for m in modes if m != omega_d_source)
    run = PaperRun(omega_d_source=omega_d_source)
    ahead = jobs > 1 or bool(scheduler)
    if ahead:  # the report is assembled here while they fly (`FlightPool.start`)
        run.flights.warm_up(CONTROLLERS, jobs, scheduler)  # they compile while the gains are looked up
        tasks = paper_tasks(modes, tune_budget, progress, sweep, width, out_dir)
        run.flights.start(tasks, jobs, scheduler, progress)
    try:
        for mode in modes:
            if sweep and _sweep_first(mode, modes):
                # the last mode's Figure 9 before its Table 3: drawn here while the processes fly
                # those rows (sent last, `paper_tasks`), not after the last flight
                run.sweep[mode] = run_sweep(_sweep_gains(mode, tune_budget, progress), mode, progress=progress,
                                            flights=run.flights)
                if out_dir is not None:
                    run.flights.run_here(figure_tasks(run, Path(out_dir)))
            run.modes[mode] = run_mode(mode, tune_budget, progress, run.flights)
            if sweep and mode not in run.sweep:
                run.sweep[mode] = run_sweep(run.modes[mode], mode, progress=progress, flights=run.flights)
            if width and mode == modes[0]:  # its flights are flown before the next mode's
                run.lemniscate_width = run_width_sweep(run.main, omega_d_source, progress=progress,
                                                       flights=run.flights)
            if out_dir is not None and mode != modes[-1]:
                # drawn here while the processes fly the next mode (Figure 9 and the n_a sweep),
                # so that only the last mode's Figure 9 is left after the last flight
                run.flights.run_here(figure_tasks(run, Path(out_dir)))
        if out_dir is not None:
            write_plots(run, Path(out_dir))
    finally:
        run.flights.close()
    if ahead and run.flights.flown_here:
        progress(f"  {run.flights.flown_here} flights were not in paper_tasks and were flown one by one")
    return run


def _sweep_first(mode: str, modes: tuple) -> bool:
    """Whether `mode`'s Figure 9 is swept before its Table 3 (the last of two or more modes)."""
    return len(modes) > 1 and mode == modes[-1]


def _sweep_gains(omega_d_source: str, budget: int, progress) -> dict:
    """The gains `run_sweep` reads from a `run_mode` result, without flying it."""
    scenario = load_scenario("surveillance")
    gains = {gs: {c: list(_gains(gs, scenario, c, omega_d_source, budget, progress).as_tuple()) for c in CONTROLLERS}
             for gs in SWEEP_SETS}
    return {gs: {"gains": {"surveillance": per}} for gs, per in gains.items()}


def _gains(gain_set: str, scenario, controller: str, omega_d_source: str, budget: int, progress) -> OuterGains:
    """The outer gains `run_gain_set` flies (tuned now if not cached)."""
    if GAIN_SETS[gain_set] is None:
        return scenario.gains(controller)
    return tuned(scenario, controller, gain_set, omega_d_source, budget, progress).gains


def paper_tasks(modes, budget: int, progress, sweep: bool, width: bool, out_dir: Path | None) -> list:
    """Every flight `run_paper` will ask for (`gcs_tools.paper_pool` tasks), in the order of the
    report: Table 3 per mode and gain set, the fault decomposition, Figure 9, the n_a sweep, the
    flight plots. A flight missing here is only flown later, one by one."""
    tasks = []
    scenarios = {name: load_scenario(name) for name in PAPER_SCENARIOS}
    for mode in modes:
        gains = {(gs, name, c): _gains(gs, scenarios[name], c, mode, budget, progress)
                 for gs in GAIN_SETS for name in PAPER_SCENARIOS for c in CONTROLLERS}
        rows = [RowTask(scenarios[name], c, g, mode, with_fault) for (_gs, name, c), g in gains.items()
                for with_fault in (True, False)]
        for fault in fault_parts(scenarios["surveillance"].fault).values():
            scenario = replace(scenarios["surveillance"], fault=fault)
            rows += [RowTask(scenario, c, gains[(HEADLINE_SET, "surveillance", c)], mode) for c in CONTROLLERS]
        points = []
        if sweep:  # the full fault's point is that row's flight, the point of none the row's without it:
            # each measures both
            points = [PointTask(scenarios["surveillance"], c, gains[(gs, "surveillance", c)], mode, s, RATE_BOUND,
                                row=s in (0.0, 1.0))
                      for gs in SWEEP_SETS for c in CONTROLLERS for s in SWEEP_SCALES]
        # in the order `_run_paper` asks for them (a controller's flights stay in this order)
        tasks += points + rows if _sweep_first(mode, modes) else rows + points
        if mode == modes[0] and width:
            tasks += [RowTask(lemniscate_with_width(scenarios["lemniscate"], n_a), c,
                              gains[(HEADLINE_SET, "lemniscate", c)], mode)
                      for n_a in LEMNISCATE_WIDTHS for c in CONTROLLERS]
        if mode == modes[0] and out_dir is not None:  # the plots' flights are those rows' (and points') too
            tasks += [PlotTask(name, gs, mode, tuple((c, gains[(gs, name, c)]) for c in CONTROLLERS), str(out_dir),
                               rows=True, point=(1.0, RATE_BOUND) if sweep and gs in SWEEP_SETS
                               and name == "surveillance" else ())
                      for gs in PLOTTED_SETS for name in PAPER_SCENARIOS]
    return _without_carried(tasks)


def _without_carried(tasks: list) -> list:
    """`tasks` without those whose result another returns from the same flight (`carries`): a
    carrier carried itself (a sweep point a plot's flight measures too) gives way to the other."""
    carriers = [t for t in tasks if getattr(t, "carries", tuple)()]
    inner = {k for t in carriers for k in t.carries()}
    carried = {k for t in carriers if t.key() not in inner for k in t.carries()}
    return [t for t in tasks if t.key() not in carried]


PLOTTED_SETS = (HEADLINE_SET, "retuned_gains")
"""Gain sets whose flights with the fault are plotted (positions, attitude, inputs, 3-D path)."""


def plot_flights(name: str, gain_set: str, omega_d_source: str, gains: dict, out_dir: Path,
                 logs: dict | None = None) -> list[Path]:
    """The four plots of one scenario's flights with the fault in one gain set, both controllers
    (flown here: a flight is cheaper to fly again than its log to ship between processes);
    `logs`, if given, gets the flights' logs by controller (to measure them too)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(name)
    logs = {} if logs is None else logs
    for c in CONTROLLERS:
        fc = scenario.flight_controller(c, gains=gains[c], inner=scenario.inner_factory(c, omega_d_source)())
        logs[c] = simulate(scenario.plant(seed=0, with_fault=True, omega_d_source=omega_d_source), fc,
                           scenario.n_steps())
    traj = scenario.trajectory()
    title = f"{name} with fault, {gain_set.replace('_', ' ')} (omega_d: {omega_d_source})"
    stem = out_dir / f"{name}_{gain_set}"
    return [plots.plot_positions(logs, traj, Path(f"{stem}_positions.png"), title),
            plots.plot_attitude(logs, Path(f"{stem}_attitude.png"), title),
            plots.plot_inputs(logs, Path(f"{stem}_inputs.png"), title),
            plots.plot_path_3d(logs, traj, Path(f"{stem}_path3d.png"), title)]


def write_plots(run: PaperRun, out_dir: Path) -> None:
    """Flight plots of the headline and retuned gains (main mode), Figure 9 per mode, n_a sweep."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mode = run.omega_d_source
    figures = figure_tasks(run, out_dir)
    # drawn here while the processes may still draw the flight plots: this process drew the
    # first mode's figures already, and a process's first symlog axis costs ~0.5 s more
    # (matplotlib builds its mathtext parser and finds its fonts once a process)
    run.flights.run_here(figures)
    for gain_set in PLOTTED_SETS:
        for name in PAPER_SCENARIOS:
            gains = tuple((c, OuterGains(*run.main[gain_set]["gains"][name][c])) for c in CONTROLLERS)
            paths, _ = run.flights.get(PlotTask(name, gain_set, mode, gains, str(out_dir)))
            run.plots.extend(paths)
    run.plots.extend(run.flights.get(f)[0] for f in figures)


def figure_tasks(run: PaperRun, out_dir: Path) -> list:
    """The figures drawn from the results so far: Figure 9 per mode swept, the n_a sweep."""
    figures = [FigureTask("plot_paper_sweep", (sw, str(out_dir / f"fault_sweep_{m}.png"),
                                               f"Figure 9, surveillance (omega_d: {m})"))
               for m, sw in run.sweep.items()]
    if run.lemniscate_width:
        figures.append(FigureTask("plot_width_sweep", (run.lemniscate_width, str(out_dir / "lemniscate_width.png"),
                                                       f"Lemniscate with fault against n_a (omega_d: "
                                                       f"{run.omega_d_source})")))
    return figures


def _fmt_gains(gains) -> str:
    return "(" + ", ".join(f"{g:.4g}" for g in gains.as_tuple()) + ")"


def table_lines(mode_result: dict, mode: str) -> list[str]:
    """Table 3 of every gain set in one mode, side by side with the paper's numbers."""
    lines = []
    for gain_set, how in GAIN_SETS.items():
        res = mode_result[gain_set]
        lines.append("")
        lines.append(f"=== Table 3, {gain_set.replace('_', ' ')}, omega_d from the {mode} wrench "
                     "(each cell: ours LMI | ours EKF-LQR   [paper LMI | paper EKF-LQR]) ===")
        if how is not None:
            lines.append(f"  tuned: Nelder-Mead, {TUNE_BUDGET} flights, position error of (13) + (14), "
                         f"{'with' if how['with_fault'] else 'without'} the fault")
        for name in PAPER_SCENARIOS:
            for c in CONTROLLERS:
                g, casc, t = res["gains"][name][c], res["cascade"][name][c], res["tuning"][name][c]
                lines.append(f"  {name} {c}: k_p1={g[0]:.4f} k_p2={g[1]:.4f} k_i2={g[2]:.4f}"
                             + (f"; tuning {t['outcome']}" if t else ""))
                lines.append(f"      cascade fault-free {_growth(casc['fault_free'])}; with the thrust cut "
                             f"{casc['thrust_cut']['thrust_cut']:.3f} {_growth(casc['thrust_cut'])}; at the fault "
                             f"(omega_d {casc['at_fault']['omega_d']:.0f} rad/s) {_growth(casc['at_fault'])}")
        lines.append(f"  {'flight':20s}" + "".join(f"{col:>34s}" for col in TABLE3_COLUMNS))
        for name in PAPER_SCENARIOS:
            paper = load_scenario(name).paper_table3
            for with_fault in (True, False):
                key = f"{name}_fault" if with_fault else name
                rows, ref = res["flights"][key], paper["fault" if with_fault else "no_fault"]
                cells = [f"{rows['lmi'][col]:.4g} | {rows['ekf_lqr'][col]:.4g} [{ref['lmi'][i]:.4g} | "
                         f"{ref['ekf_lqr'][i]:.4g}]" for i, col in enumerate(TABLE3_COLUMNS)]
                lines.append(f"  {key:20s}" + "".join(f"{cell:>34s}" for cell in cells))
                lines.extend(f"      {c} DIVERGED at {rows[c]['diverged_at']:.2f} s" for c in CONTROLLERS
                             if not rows[c]["bounded"])
    return lines


OMEGA_D_NOTE = {
    "acting": "omega_d from the wrench acting on the plant (faults included): our default, a departure from "
              "method.md section 1 (omega_d from the commands). A real rotor's speed follows the thrust it "
              "makes; with the paper's fault sizes the commands imply rotor speeds no motor reaches.",
    "command": "omega_d from the commanded wrench by eq. (4), as method.md section 1 specifies.",
}


def format_report(run: PaperRun) -> str:
    """Headline first, then Table 3 per mode, Figure 9, the lemniscate width."""
    lines = [f"=== Headline (omega_d from the {run.omega_d_source} wrench; {OMEGA_D_NOTE[run.omega_d_source]}) ==="]
    lines.extend(f"  {line}" for line in run.main["headline"])
    for mode, res in run.modes.items():
        if mode != run.omega_d_source:
            lines.append("")
            lines.append(f"=== The same with omega_d from the {mode} wrench ===")
            lines.extend(f"  {line}" for line in res["headline"])
    for mode, res in run.modes.items():
        lines.extend(table_lines(res, mode))
    if run.sweep:
        lines.append("")
        lines.append("=== Figure 9 (fault sweep, surveillance) in both omega_d modes ===")
        lines.extend(figure9_lines(run.sweep))
    if run.lemniscate_width:
        lines.append("")
        lines.append(f"=== The lemniscate's half-width n_a (with fault, {HEADLINE_SET.replace('_', ' ')}) ===")
        lines.extend(width_lines(run.lemniscate_width))
    if run.plots:
        lines.append("")
        lines.append(f"plots: {len(run.plots)} PNG files in {Path(run.plots[0]).parent}")
    return "\n".join(lines)


def _json_gain_set(res: dict) -> dict:
    flights = {key: {c: {k: row[k] for k in (*TABLE3_COLUMNS, "max_error", "diverged", "bounded")}
                     for c, row in rows.items()} for key, rows in res["flights"].items()}
    return {"gains": res["gains"], "tuning": res["tuning"], "flights": flights}


def _json_mode(res: dict) -> dict:
    out = {gs: _json_gain_set(res[gs]) for gs in GAIN_SETS}
    out["cascade"] = {gs: res[gs]["cascade"] for gs in GAIN_SETS}
    out["decomposition"] = res["decomposition"]
    out["headline"] = res["headline"]
    return out


def json_report(run: PaperRun) -> dict:
    """Everything in `gcs paper --json`: the main mode's sections at the top level (`omega_d`
    names the mode), every mode under `modes`, `sweep` per mode, `lemniscate_width`."""
    main = _json_mode(run.main)
    return {"omega_d": run.omega_d_source, "omega_d_note": OMEGA_D_NOTE[run.omega_d_source], **main,
            "modes": {m: {"omega_d_note": OMEGA_D_NOTE[m], **_json_mode(r)} for m, r in run.modes.items()},
            "sweep": run.sweep, "lemniscate_width": run.lemniscate_width}


json_tables = json_report
"""The name `gcs_tools.cli` calls."""
