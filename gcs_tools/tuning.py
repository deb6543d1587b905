"""Outer-gain tuning by the paper's procedure (Figure 3): Nelder-Mead on the cost (13)+(14).

Each cost evaluation flies the scenario in process. A gain set whose linearised cascade is
unstable against the inner design is not flown: it gets a large cost at once, which keeps
the simplex out of the region where flights would diverge slowly and waste time.

The search must not start inside that penalty: a simplex whose vertices all score the same
large cost has nothing to compare and collapses where it started. So every vertex of the
initial simplex is checked with the cascade check first (`checked_start`), and a search that
never scored below the penalty is reported as "no result" (`TuningResult.found`), not as
evidence that no gains exist.
Tuned gains are cached on disk, keyed by everything that determines them (the checked start
included).
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from autopilot.control.cascade import check_cascade
from autopilot.control.outer_loop import OuterGains
from gcs_tools.metrics import cost_J
from gcs_tools.paper_flights import Scenario
from gcs_tools.simulate import simulate

UNSTABLE_COST = 1e6
"""Cost of a gain set that is not flown (unstable cascade) or that diverged."""

TUNED_DIR = Path(__file__).with_name("tuned")
"""Shipped cache of tuned gains (committed, so `gcs paper` need not re-tune)."""
USER_CACHE = Path.home() / ".cache" / "quadpilot" / "tuned"

DEFAULT_START = OuterGains(k_p1=20.0, k_p2=2.0, k_i2=0.5)
"""Common requested start for both controllers. Its cascade is stable with the EKF-LQR design
but not with our LMI design (spectral radius 1.000027 per T_o): `checked_start` moves it."""

MAX_START_HALVINGS = 8
"""How often `checked_start` may halve k_i2 before giving up."""


@dataclass(frozen=True)
class TuningSpec:
    """What a tuning run depends on (all of it goes into the cache key).

    Attributes
    ----------
    scenario : str
    controller : {"lmi", "ekf_lqr"}
    start : tuple
        (k_p1, k_p2, k_i2) to start the simplex from.
    max_evaluations : int
        Budget of flights.
    with_fault : bool
        Tune on the faulty flight (the paper tunes fault-free first).
    variant : {"paper", "position"}
        Cost (13) as written, or the position-error-only variant.
    gamma : float
        Weight of the rate-bound penalty (14).
    seed : int
        Noise seed of the tuning flights.
    omega_d_source : {"acting", "command"}
        How the plant computes the gyroscopic term in the tuning flights.
    """

    scenario: str
    controller: str
    start: tuple = DEFAULT_START.as_tuple()
    max_evaluations: int = 80
    with_fault: bool = True
    variant: str = "position"
    gamma: float = 0.0
    seed: int = 0
    omega_d_source: str = "acting"

    def checked(self, inner) -> TuningSpec:
        """This spec with its start moved by `checked_start` against the inner loop `inner`."""
        return replace(self, start=checked_start(self.start, inner))

    def key(self, inner_key: str, scenario_hash: str) -> str:
        blob = json.dumps([asdict(self), inner_key, scenario_hash], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass
class TuningResult:
    """Outcome of a tuning run.

    Attributes
    ----------
    gains : OuterGains
        Best gains seen (the start when nothing scored below the penalty).
    cost : float
        Their cost (UNSTABLE_COST if nothing was flyable).
    evaluations, seconds : int, float
    history : list
        One entry per evaluation: [k_p1, k_p2, k_i2, J] and, in runs since the start check,
        the evaluation's status ("flown", "not flown", "diverged").
    """

    gains: OuterGains
    cost: float
    evaluations: int
    seconds: float
    history: list

    @property
    def found(self) -> bool:
        """Whether any evaluation scored below the penalty: otherwise the search is no result."""
        return any(h[3] < UNSTABLE_COST for h in self.history)

    def penalty_counts(self) -> dict:
        """How many evaluations scored the penalty, by why ("penalty" in runs before statuses)."""
        counts = {}
        for h in self.history:
            if h[3] >= UNSTABLE_COST:
                why = h[4] if len(h) > 4 else "penalty"
                counts[why] = counts.get(why, 0) + 1
        return counts

    def outcome(self) -> str:
        """One line: the best cost, or "no result" with what the penalties were."""
        pens = ", ".join(f"{n} {why}" for why, n in sorted(self.penalty_counts().items())) or "none"
        if not self.found:
            return f"no result: all {self.evaluations} evaluations scored the penalty ({pens})"
        return f"J = {self.cost:.4g} after {self.evaluations} evaluations (penalties: {pens})"

    def to_json(self) -> dict:
        return {"gains": self.gains.as_tuple(), "cost": self.cost, "evaluations": self.evaluations,
                "seconds": self.seconds, "history": self.history}

    @classmethod
    def from_json(cls, raw: dict) -> TuningResult:
        return cls(OuterGains(*raw["gains"]), raw["cost"], raw["evaluations"], raw["seconds"], raw["history"])


def flight_cost(scenario: Scenario, controller: str, gains: OuterGains, spec: TuningSpec,
                inner_factory) -> float:
    """Cost (13)+(14) of one flight with these gains (UNSTABLE_COST if not flyable)."""
    return evaluate(scenario, controller, gains, spec, inner_factory)[0]


def evaluate(scenario: Scenario, controller: str, gains: OuterGains, spec: TuningSpec,
             inner_factory) -> tuple[float, str]:
    """(J, status) of one tuning evaluation; status "flown", "not flown" (cascade unstable)
    or "diverged" (both of the latter cost UNSTABLE_COST)."""
    inner = inner_factory()
    report = check_cascade(inner.linearization(), inner.K, gains)
    if not report.stable:
        return UNSTABLE_COST, "not flown"
    fc = scenario.flight_controller(controller, gains=gains, inner=inner)
    fc.inner = inner
    plant = scenario.plant(seed=spec.seed, with_fault=spec.with_fault, omega_d_source=spec.omega_d_source)
    log = simulate(plant, fc, scenario.n_steps())
    if log.diverged:
        return UNSTABLE_COST, "diverged"
    J = cost_J(log, scenario.trajectory(), gamma=spec.gamma, variant=spec.variant)
    return (J, "flown") if math.isfinite(J) else (UNSTABLE_COST, "diverged")


def tune(scenario: Scenario, spec: TuningSpec, inner_factory, progress=print) -> TuningResult:
    """Nelder-Mead over (k_p1, k_p2, k_i2) from spec.start with a budget of flights.

    The simplex moves in log(k): gains stay positive, and a step scales a gain rather than
    adding to it, so one simplex reaches gains several times the start (with the paper's
    plain selector M the velocity gain must be about K_angle times larger than with a
    unit-gain inner loop).

    The start is first moved by `checked_start` if any vertex of the initial simplex has an
    unstable cascade against the inner design (the spec's start is replaced by the start used).

    Parameters
    ----------
    inner_factory : callable
        Returns a fresh inner loop of the controller to tune for (one per flight).
    progress : callable
        Receives a line per evaluation.
    """
    spec = spec.checked(inner_factory())
    history = []
    t0 = time.perf_counter()

    def objective(log_k):
        k = np.exp(log_k)
        gains = OuterGains(*map(float, k))
        J, status = evaluate(scenario, spec.controller, gains, spec, inner_factory)
        history.append([*gains.as_tuple(), J, status])
        best = min(h[3] for h in history)
        progress(f"  tune {spec.scenario}/{spec.controller} [{len(history):3d}/{spec.max_evaluations}] "
                 f"k_p1={k[0]:8.4f} k_p2={k[1]:8.4f} k_i2={k[2]:8.4f}  J={J:.6g}  best={best:.6g}")
        return J

    import scipy.optimize  # here: a run whose gains are all cached never tunes (0.3 s of gcs paper's start)

    scipy.optimize.minimize(objective, np.log(spec.start), method="Nelder-Mead",
                            options={"maxfev": spec.max_evaluations, "xatol": 1e-3, "fatol": 1e-9,
                                     "initial_simplex": _initial_simplex(spec.start)})
    best = min(history, key=lambda h: h[3])
    return TuningResult(OuterGains(*best[:3]), best[3], len(history), time.perf_counter() - t0, history)


def _initial_simplex(start) -> np.ndarray:
    # Each gain doubled in turn: scipy's default 5 % steps are too timid for gains that may
    # need to change severalfold.
    x0 = np.log(np.array(start, dtype=float))
    return np.array([x0] + [x0 + np.log(2.0) * np.eye(3)[i] for i in range(3)])


def checked_start(start, inner) -> tuple:
    """The start, with k_i2 halved until every vertex of the initial simplex has a stable
    cascade against `inner` (`check_cascade`).

    Why k_i2: with the plain selector M the x/y loops need roughly K_angle < k_p1 k_p2 / k_i2
    (method.md section 9a), and the simplex doubles each gain in turn, so the vertex with
    k_i2 doubled is the one that fails first.

    Raises
    ------
    ValueError
        If MAX_START_HALVINGS halvings do not get there.
    """
    lin = inner.linearization()
    k = tuple(float(g) for g in start)
    for _ in range(MAX_START_HALVINGS + 1):
        vertices = np.exp(_initial_simplex(k))
        if all(check_cascade(lin, inner.K, OuterGains(*map(float, v))).stable for v in vertices):
            return k
        k = (k[0], k[1], k[2] / 2.0)
    raise ValueError(f"no start near {tuple(start)} has a stable cascade on every simplex vertex")


def scenario_hash(scenario: Scenario) -> str:
    blob = json.dumps([scenario.name, scenario.duration, scenario.start, scenario.segments,
                       asdict(scenario.fault), scenario.angle_noise_var], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def load_or_tune(scenario: Scenario, spec: TuningSpec, inner_factory, inner_key: str,
                 progress=print) -> TuningResult:
    """Tuned gains from the shipped or user cache, or tune and store them in the user cache.

    The key holds the start the search uses (`checked_start`), not the one requested.
    """
    spec = spec.checked(inner_factory())
    key = spec.key(inner_key, scenario_hash(scenario))
    name = f"{spec.scenario}_{spec.controller}_{key}.json"
    for folder in (TUNED_DIR, USER_CACHE):
        path = folder / name
        if path.exists():
            return TuningResult.from_json(json.loads(path.read_text()))
    progress(f"tuning outer gains for {spec.scenario}/{spec.controller} "
             f"({spec.max_evaluations} flights from {spec.start}; cached afterwards as {name})")
    result = tune(scenario, spec, inner_factory, progress)
    USER_CACHE.mkdir(parents=True, exist_ok=True)
    (USER_CACHE / name).write_text(json.dumps({"spec": asdict(spec), **result.to_json()}, indent=1))
    return result
