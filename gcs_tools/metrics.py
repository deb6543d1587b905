"""Flight metrics: Table 3's columns, the cost (13) with the penalty (14), rate-bound violations.

All positions in the paper's frame [m]; errors are reference minus ground truth at every
1 ms step. The reference is the planner's, sampled at the step's time.
"""
from __future__ import annotations

import math
import pickle

import numpy as np

from gcs_tools.simulate import FlightLog

TABLE3_COLUMNS = ("max_e_x", "max_e_y", "max_e_z", "rms_x", "rms_y", "rms_z")


def position_reference(log: FlightLog, trajectory) -> np.ndarray:
    """The planner's position at every logged step, shape (N, 3) [m] (read-only).

    Sampling a 65 s trajectory at 1 kHz costs more than flying it, and `gcs paper` measures a
    few hundred flights of a handful of trajectories on the same grids: the samples are kept
    by the trajectory's pickled bytes with their grid (`_REFERENCE_CACHE`, a few entries). A
    flight whose grid is the start of a kept one (a flight stopped early: a third of the paper's
    sweep points) gets the start of its samples: each time's position is computed from that time
    alone, so the same numbers to the bit (`tests/gcs_tools/test_metrics.py` checks the paper's
    trajectories); a grid is compared element by element, cheaper than hashing it."""
    t = np.ascontiguousarray(log.t, dtype=float)
    key = pickle.dumps(trajectory)
    kept = _REFERENCE_CACHE.pop(key, None)
    n = len(t)
    if kept is not None and n <= len(kept[0]) and np.array_equal(kept[0][:n], t):
        P = kept[1][:n]
    else:
        P = trajectory.positions(t) if hasattr(trajectory, "positions") else trajectory.sample_grid(t)[0]
        P.flags.writeable = False
        kept = (t.copy() if t is log.t else t, P)  # the kept grid is ours (log.t may be written later)
    _REFERENCE_CACHE[key] = kept  # the newest last
    while len(_REFERENCE_CACHE) > _REFERENCE_CACHE_SIZE:
        del _REFERENCE_CACHE[next(iter(_REFERENCE_CACHE))]
    return P


_REFERENCE_CACHE: dict = {}
_REFERENCE_CACHE_SIZE = 8


def _max_abs_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| of two series [same unit], NaN if either holds one (as np.max(np.abs(a - b)),
    to the bit: one column at a time is ~10x cheaper than the (N, 3) difference of a strided log)."""
    d = np.subtract(a, b)
    return float(np.abs(d, out=d).max())


def table3(log: FlightLog, trajectory) -> dict:
    """Table 3's columns for one flight.

    Returns
    -------
    dict
        max_e_x, max_e_y, max_e_z: max over the flight of |p_d - p| per axis [m];
        rms_x, rms_y, rms_z: RMS of the position itself per axis [m] (as in the paper, whose
        RMS columns are nearly the same for both controllers: they measure the path, not the
        error); diverged and divergence. A diverged flight is measured over the steps it
        flew before it was stopped.
    """
    p = log.state[:, 0:3]
    ref = position_reference(log, trajectory)
    row = {}
    for i, axis in enumerate("xyz"):
        row[f"max_e_{axis}"] = _max_abs_difference(ref[:, i], p[:, i])
    for i, axis in enumerate("xyz"):
        row[f"rms_{axis}"] = float(np.sqrt(np.mean(p[:, i] ** 2)))
    row["diverged"] = bool(log.diverged)
    if log.diverged:
        row["divergence"] = log.divergence
    return row


def rate_excess(log: FlightLog, rate_bound: float) -> np.ndarray:
    """Excess of each Euler rate over the interval [-rate_bound, rate_bound], shape (N, 3) [rad/s]."""
    rates = log.state[:, 9:12]
    return np.maximum(np.abs(rates) - rate_bound, 0.0)


def cost_J(log: FlightLog, trajectory, kappa: float = 1.0, beta: float = 1.0,
           gamma: float = 0.0, rate_bound: float = 12 * math.pi, variant: str = "paper") -> float:
    """Cost (13) with the penalty (14), averaged over steps and components.

        J = sum_k (|e_p,k|^2 + kappa |e_a,k|^2 + beta |u_q,k|^2 + Delta J_k) / (T_f N_v)

    e_p = p_d - p (position error), e_a = a_d - a (angle set-point minus angle), u_q = the
    command [F_t, tau] (N_v = 3 + 3 + 4 = 10 components); Delta J_k = gamma times the squared
    excess of each rate over its bound, eq. (14).

    Parameters
    ----------
    variant : {"paper", "position"}
        "paper": (13) as written. It is dominated by the thrust term and by e_a (with the
        plain selector M, a_d is about K_angle times the angle it produces), so it judges
        tracking weakly. "position": the position term alone (N_v = 3), plus the penalty.

    Returns
    -------
    float
        J; inf for a flight that diverged.
    """
    if log.diverged:
        return math.inf
    e_p = position_reference(log, trajectory) - log.state[:, 0:3]
    penalty = gamma * np.sum(rate_excess(log, rate_bound) ** 2)
    if variant == "position":
        return float((np.sum(e_p ** 2) + penalty) / (log.n * 3))
    if variant != "paper":
        raise ValueError(f"variant must be 'paper' or 'position', not {variant!r}")
    e_a = log.setpoints[:, 0:3] - log.state[:, 6:9]
    total = np.sum(e_p ** 2) + kappa * np.sum(e_a ** 2) + beta * np.sum(log.command ** 2) + penalty
    return float(total / (log.n * 10))


def max_rate_violation(log: FlightLog, rate_bound: float, t_from: float = 0.0) -> float:
    """Largest excess of any Euler rate over its bound after t_from [rad/s] (Figure 9)."""
    return excess_of(max_abs_rate(log, t_from), rate_bound)


def max_abs_rate(log: FlightLog, t_from: float = 0.0) -> float | None:
    """Largest |Euler rate| at the steps from t_from on [rad/s] (NaN if one is; None if no step
    is), as np.abs(rates[mask]).max() to the bit: the steps after t_from are the log's last ones
    (a slice, not a copy), and max |x| = max(max x, -min x)."""
    mask = log.t >= t_from
    if not np.any(mask):
        return None
    k = int(np.argmax(mask))
    if not mask[k:].all():  # times out of order: the steps by the mask
        return float(np.abs(log.state[mask, 9:12]).max())
    rates = log.state[k:, 9:12]
    # NaN propagates through both; + 0.0 makes the -0.0 of all-zero rates the 0.0 abs gives
    return max(float(rates.max()), -float(rates.min())) + 0.0


def excess_of(max_rate: float | None, rate_bound: float) -> float:
    """max(max_rate - rate_bound, 0) [rad/s], 0 for None (no steps): the largest of the excesses
    `rate_excess` gives, to the bit (a rounded difference grows with its first term)."""
    if max_rate is None:
        return 0.0
    return float(np.maximum(np.float64(max_rate) - rate_bound, 0.0))
