"""Search QP_TUNING 3's EKF-LQR weights for the pi rate box at 30 ms (issue 22, docs/fault_tilt.md sec. 4).

    python bench/ekf_tuning3_search.py [--samples 120] [--refine 40] [--seed 0]

The handles (`Weights`): the EKF's measurement noise R, the fault process noises q_d, q_d_psi,
q_x, the LQR weights Q_u (angle, rate) of roll/pitch and yaw (R_u = I) and the model delay D_m.
Each candidate is checked cheaply first, then flown:

1. frozen linear loop (`EkfLqrPredictor.delayed_loop_matrix`, the plant at constant psi_dot, the
   filter at hover): spectral radius of the roll/pitch block at psi_dot in {0, pi/2, pi} (the
   block at -v is similar to that at +v) and of the yaw block, every constant delay 0..30 ms:
   < 1 at hover and for yaw to be flown, < `RHO_MAX` over the pi box to count as feasible
   (slack for the common-P certificate over the segment, eq. (C1)); `box30` the largest
   |psi_dot| with the roll/pitch block stable at 30 ms;
2. the linearised cascade (`cascade.check_cascade`, TUNING_3's outer gains) stable at 0, 8, 30 ms;
3. the paper's full fault in a 10 m hold (`gcs_tools.fault_delay.hover_fault`, rotors unlimited,
   seed 0): peak tilt [deg] (the objective) and position error;
4. the rotor-limited 30 ms hover (`hover_delay`, seed 0): peak tilt (must stay < `HOVER_MAX`).

Stage 1 samples log-uniformly around QP_TUNING 3's shipped weights; stage 2 refines the best
feasible point by Nelder-Mead on the log weights (D_m fixed) with the checks as penalties.
Prints the feasible points and the Pareto front (hold tilt against the largest rate box at 30 ms
where the frozen roll/pitch loop is stable). Every evaluation is one process, one core (`nice`).
"""
from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

RHO_MAX = 0.9998
"""Largest frozen roll/pitch spectral radius accepted at any delay 0..30 ms and |psi_dot| <= pi
(slack for one P over the segment, eq. (C1)); the yaw block (no rate) and the hover loop need < 1."""
HOVER_MAX = 4.5
"""Largest peak tilt [deg] of the 30 ms rotor-limited hover accepted (issue 22: < 5)."""
DELAYS = range(0, 31)
RATES = (0.0, 0.5 * math.pi, math.pi)


@dataclass(frozen=True)
class Weights:
    """The EKF-LQR's handles (docs/fault_tilt.md sec. 4); units as `ekf_predictor.TUNING3_*`."""

    R: float = 1.0e-7
    q_d: float = 1.5e-4
    q_d_psi: float = 1.0e-3
    q_x: float = 1.44e-6
    qa: float = 1.0e5
    qr: float = 30.0
    qa_psi: float = 1.276e4
    qr_psi: float = 10.42
    D_m: int = 18

    LOG_NAMES = ("R", "q_d", "q_d_psi", "q_x", "qa", "qr", "qa_psi", "qr_psi")

    def log(self) -> np.ndarray:
        return np.log10([getattr(self, n) for n in self.LOG_NAMES])

    def with_log(self, x) -> Weights:
        return replace(self, **{n: float(10.0 ** v) for n, v in zip(self.LOG_NAMES, x)})

    def build(self, prefilter: bool = True):
        """The EKF-LQR of these weights as the vehicle flies QP_TUNING 3's (omega_d 'acting')."""
        from autopilot.control.ekf_predictor import delay_line_ekf_lqr
        return delay_line_ekf_lqr(self.D_m, (self.qa, self.qr, self.qa, self.qr, self.qa_psi, self.qr_psi), prefilter,
                                  q_d=self.q_d, q_d_psi=self.q_d_psi, q_x=self.q_x, noise_variance=self.R,
                                  omega_d_source="acting")

    def factory(self):
        """An inner loop factory for `gcs_tools.fault_delay` flights (the LMI loop the vehicle's)."""
        from autopilot.vehicle.controller_assembly import default_inner_loop_factory

        def make(kind, prefilter, tuning):
            return self.build(prefilter) if kind == "ekf_lqr" else default_inner_loop_factory(kind, prefilter, tuning)
        return make


def frozen_radii(inner, delays=DELAYS, rates=RATES) -> tuple[float, float, float]:
    """Largest spectral radius of the frozen roll/pitch block at hover, of it over delays x rates,
    and of the yaw block (no rate), over the delays."""
    blocks = inner.line_blocks()
    hover, rp_max, yaw_max = 0.0, 0.0, 0.0
    for tau in delays:
        for v in rates:
            rp, yaw, _, _ = blocks(tau, v)
            rho = float(np.abs(np.linalg.eigvals(rp)).max())
            rp_max = max(rp_max, rho)
            if v == 0.0:
                hover = max(hover, rho)
                yaw_max = max(yaw_max, float(np.abs(np.linalg.eigvals(yaw)).max()))
    return hover, rp_max, yaw_max


def stable_box(inner, tau: int = 30, r_max: float = 2 * math.pi, steps: int = 6) -> float:
    """Largest |psi_dot| [rad/s] (bisection on [0, r_max]) with the frozen roll/pitch block stable
    at `tau` for every rate on a 9-point grid of [0, r] (0 if unstable at hover)."""
    blocks = inner.line_blocks()

    def ok(r):
        return all(np.abs(np.linalg.eigvals(blocks(tau, v)[0])).max() < 1.0 for v in np.linspace(0, r, 9))
    if not ok(0.0):
        return 0.0
    if ok(r_max):
        return r_max
    lo, hi = 0.0, r_max
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def cascade_radius(inner, delays=(0, 8, 30)) -> float:
    """Largest spectral radius of the linearised cascade (TUNING_3's outer gains) at the delays."""
    from autopilot.control.cascade import check_cascade
    from gcs_tools.fault_delay import TUNING_3, tuning_gains
    lin, g = inner.linearization(), tuning_gains("ekf_lqr", 3, TUNING_3)
    return max(check_cascade(lin, inner.K, g, inner.model, delay_steps=d).spectral_radius for d in delays)


@dataclass
class Result:
    w: Weights
    rho_hover: float
    rho_rp: float
    rho_yaw: float
    box30: float = math.nan
    rho_cascade: float = math.nan
    tilt: float = math.nan
    error: float = math.nan
    failsafe: bool = False
    hover30: float = math.nan

    @property
    def feasible(self) -> bool:
        return (self.rho_rp < RHO_MAX and self.rho_yaw < 1.0 and self.rho_cascade < 1.0
                and self.hover30 < HOVER_MAX and not self.failsafe and self.error <= 1.0)

    def cost(self) -> float:
        """Hold tilt [deg] plus penalties for the checks (for Nelder-Mead)."""
        pen = 1e4 * max(0.0, self.rho_rp - RHO_MAX) + 1e5 * max(0.0, self.rho_yaw - 0.99995)
        if math.isnan(self.tilt):
            return 100.0 + pen
        pen += 10.0 * max(0.0, self.hover30 - HOVER_MAX) + 50.0 * max(0.0, self.error - 1.0) + 50.0 * self.failsafe
        return self.tilt + pen


def evaluate(w: Weights, fly: bool = True) -> Result:
    """Checks 1-2, then (when the loop is stable at hover at every delay and `fly`) flights 3-4,
    also for loops unstable at the pi vertex (the Pareto front: tilt against `box30`)."""
    from gcs_tools.fault_delay import TUNING_3, hover_delay, hover_fault
    try:
        inner = w.build()
    except (ValueError, np.linalg.LinAlgError):
        return Result(w, math.inf, math.inf, math.inf)
    res = Result(w, *frozen_radii(inner))
    if res.rho_hover >= 1.0 or res.rho_yaw >= 1.0:
        return res
    res.box30 = stable_box(inner)
    res.rho_cascade = cascade_radius(inner)
    if res.rho_cascade >= 1.0 or not fly:
        return res
    f = hover_fault(1, TUNING_3, inner=w.factory())
    res.tilt, res.error, res.failsafe = f.peak_tilt_deg, f.position_error_m, f.failsafe
    if res.tilt < 26.0:
        res.hover30 = hover_delay(1, 30, TUNING_3, inner=w.factory())
    return res


SPAN = dict(R=(-8.0, -6.0), q_d=(-4.3, -3.3), q_d_psi=(-3.5, -2.5), q_x=(-7.0, -5.0), qa=(4.5, 5.7),
            qr=(1.0, 2.1), qa_psi=(3.6, 4.6), qr_psi=(0.5, 1.5))
"""log10 ranges of the stage-1 samples."""


def sample(n: int, seed: int, d_ms=(17, 18, 19), start: Weights | None = None, spread: float = 0.1):
    """n candidates: log-uniform over `SPAN` with D_m from `d_ms`, or, from `start`, normal in
    log10 with std `spread` (D_m of start)."""
    rng = np.random.default_rng(seed)
    lo = np.array([SPAN[k][0] for k in Weights.LOG_NAMES])
    hi = np.array([SPAN[k][1] for k in Weights.LOG_NAMES])
    for _ in range(n):
        if start is not None:
            yield start.with_log(start.log() + spread * rng.standard_normal(len(lo)))
        else:
            yield replace(Weights().with_log(lo + (hi - lo) * rng.random(len(lo))), D_m=int(rng.choice(d_ms)))


def row(r: Result) -> str:
    w = r.w
    return (f"R {w.R:.2e} qd {w.q_d:.2e} qdpsi {w.q_d_psi:.2e} qx {w.q_x:.2e} Qu {w.qa:.3g},{w.qr:.3g},"
            f"{w.qa_psi:.4g},{w.qr_psi:.3g} Dm {w.D_m} | rho_pi {r.rho_rp:.6f} yaw {r.rho_yaw:.6f} "
            f"box30 {r.box30:.2f} "
            f"casc {r.rho_cascade:.5f} | tilt {r.tilt:.2f} err {r.error:.3f} fs {int(r.failsafe)} "
            f"h30 {r.hover30:.1f}")


def refine(start: Result, n: int, results: list, progress) -> Result:
    """Nelder-Mead on the log weights from `start` (D_m fixed), `n` evaluations."""
    from scipy.optimize import minimize
    best = [start]

    def f(x):
        r = evaluate(start.w.with_log(x))
        results.append(r)
        progress.update(1)
        if r.feasible and r.tilt < best[0].tilt:
            best[0] = r
            progress.write("refine best: " + row(r))
        return r.cost()
    minimize(f, start.w.log(), method="Nelder-Mead",
             options=dict(maxfev=n, initial_simplex=start.w.log() + np.vstack([np.zeros(8), 0.15 * np.eye(8)])))
    return best[0]


def main(argv=None) -> None:
    from tqdm import tqdm
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=120)
    parser.add_argument("--refine", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write every evaluation as JSON lines here")
    parser.add_argument("--start", default=None, help="JSON file of Weights fields: sample around it")
    parser.add_argument("--spread", type=float, default=0.1, help="log10 std of the samples around --start")
    parser.add_argument("--rho-max", type=float, default=RHO_MAX, help="frozen pi-box radius accepted")
    parser.add_argument("--d-m", default="17,18,19", help="model delays sampled without --start")
    args = parser.parse_args(argv)
    globals()["RHO_MAX"] = args.rho_max
    start = None
    if args.start:
        import json
        with open(args.start) as fh:
            start = Weights(**json.load(fh))
    results = [evaluate(Weights())] + ([evaluate(start)] if start else [])
    for r in results:
        print("start: " + row(r), flush=True)
    d_ms = tuple(int(d) for d in args.d_m.split(","))
    with tqdm(total=args.samples + args.refine, desc="candidates") as bar:
        for w in sample(args.samples, args.seed, d_ms, start, args.spread):
            r = evaluate(w)
            results.append(r)
            bar.update(1)
            if r.feasible:
                bar.write("feasible: " + row(r))
        feas = sorted((r for r in results if r.feasible), key=lambda r: r.tilt)
        best = refine(feas[0], args.refine, results, bar) if feas and args.refine else None
    if args.out:
        import json
        with open(args.out, "w") as fh:
            for r in results:
                fh.write(json.dumps({**asdict(r.w), **{k: v for k, v in asdict(r).items() if k != "w"}}) + "\n")
    flown = [r for r in results if not math.isnan(r.tilt)]
    print(f"\n{len(results)} candidates: {sum(r.rho_rp < RHO_MAX and r.rho_yaw < RHO_MAX for r in results)} "
          f"frozen-stable over the pi box 0..30 ms, {len(flown)} flown, {sum(r.feasible for r in results)} feasible")
    print("feasible, by hold tilt:")
    for r in sorted((r for r in results if r.feasible), key=lambda r: r.tilt)[:10]:
        print("  " + row(r))
    if best is not None:
        print("best: " + row(best))


if __name__ == "__main__":
    main()
