"""Offline joint LMI design of the inner attitude loop: K and H_e with a disk certificate.

Implements method.md sections 4-7 (Benzinane & Rauh 2024, Section 3.1, with eq. (8)
re-derived): the state feedback K (3x6) of law (7) and the observer gain H_e = [H_i; H_f]
(9x3) of observer (6) are designed jointly, so that one Lyapunov matrix P (15x15) of the
loop w- = [x; e_x; e_d] certifies all closed-loop eigenvalues in the disk |z - alpha| < r at
the 8 vertices of the rate box |phi_dot|, |theta_dot|, |psi_dot| <= 12 pi rad/s, hence on
the whole polytope (P-norm of cal_A - alpha I convex in cal_A).

Entry points: `LmiDesignSpec` (inputs, `key()`), `design_lmi` (solve), `verify_certificate`
(plain-numpy check), `load_or_design` / `default_design` (cache: autopilot/control/designs/ is
shipped, ~/.cache/quadpilot is the user cache), `closed_loop_matrix` / `closed_loop_noise_matrix`
(cal_A, cal_G).

Result for the default spec (alpha = 0.9, r = 0.097, Table 2, Ts = 1 ms, G_y = 0.01,
sigma_omega = 1 rad/s, zeta = 1; cvxpy 1.9.3 + Clarabel 0.11.1 on 2 shared cores; file
designs/lmi_79bca90bbeed.npz):

- certified radius rho = 0.09689 (|alpha| + rho = 0.99689: w-^T P w- decreases by at least
  that factor per step inside the rate box); relative LMI margin 1 - (rho / r)^2 = 2.2e-3
  at every vertex; max |eig - alpha| = 0.09674 at the vertices and on a 401-point psi_dot
  grid (x phi_dot in {-b, 0, b}); max |eig| = 0.99638; cond(P) = 2.5e6.
- per-axis gains (structure "per_axis", roll = pitch tied):

  ==========  =======  ======  =======  ======  =======
  axis        K_angle  K_rate  H_angle  H_rate  H_fault
  ==========  =======  ======  =======  ======  =======
  roll/pitch  46.84    3.772   0.1992   8.382   0.9136
  yaw         9.848    0.9745  0.0685   2.532   1.176
  ==========  =======  ======  =======  ======  =======

  (method.md sec. 7 prototype: roll/pitch 54.25, 3.315, 0.2048, 8.766, 0.9366; yaw 14.06,
  0.478, 0.1465, 1.588, 0.7734.)
- solve: start LMIs + analysis 1.7 s, disk stage 8 steps 0.1150 -> 0.0969 (5 s), noise
  stage 9 steps (tr objective 4.71e-5 -> 4.55e-5), 20 s in all.
- covariance bound of the noise stage (W = diag(1, I3), G_y = 0.01): std of the angles
  4.1e-3 / 4.1e-3 / 2.0e-3 rad, of the torque noise 0.71 / 0.71 / 0.13 N m.

Findings worth knowing:

- Separation fails (method.md sec. 7): K and H designed apart, each in D(0.9, 0.09) at
  hover, give max |eig| = 1.0033 at psi_dot = +-12 pi (test_separation_fails...).
- The re-derived eq. (8) matches a step-by-step simulation of plant (5), observer (6) and
  law (7) (and the flying `ObserverStateFeedback`); the printed one does not.
- The floor of the certified radius at alpha = 0.9 is below 0.0955 (0.09540 reached after
  160 disk steps from the default start), lower than method.md's 0.096; the prototype's
  gains certify at 0.0961 with this analysis (method.md: 0.0971).
- The start matters: it selects the local solution. Minimum-gain K0 and H0 (H0 for the
  slightly smaller disk 0.085) lead in 8 steps to the gains above, close to the prototype.
  Centred (feasibility) starts converge as fast but to observer gains 10-20 times larger.
- The convex-concave step posed at a trial radius (feasibility of rho_c - step, the step
  adapted; method.md sec. 6 step 4 read literally) needed 85 steps (42 s) from the default
  start and stalled at 0.098 from the minimum-gain H0 of r = 0.09; minimising the radius
  change t in one solve per step (`_disk_step`) needs 8 and 55 steps.
- The per-axis structure costs nothing: structure="full" (45 free gains) converges from
  the same start to an essentially per-axis solution (cross-axis entries below 5e-4,
  noise objective 1 % lower, 24 steps, 37 s).
- Clarabel's equilibration breaks the noise-stage SDP (NumericalError); it is switched off
  there, and round-off entries of the whitened data are zeroed (`_clean`).
- zeta = 1 lies outside the disk (|1 - 0.9| = 0.1 > r): it is the exogenous fault mode
  d+ = zeta d, which no gain can move and which does not drive the loop for zeta = 1; the
  certificate is on the 15-state loop that holds the estimate's error e_d.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from autopilot.control.attitude_model import (
    ANGLE_INDEX,
    N_U,
    N_X,
    N_Y,
    AttitudeModel,
    discrete_A,
    discrete_Gp,
    rate_vertices,
)
from quadwire.airframe import TABLE2, QuadrotorParams

N_W = 2 * N_X + N_U
"""States of the design loop w- = [x; e_x; e_d] (15)."""
N_NOISE = 1 + N_Y
"""Noise inputs of the design loop [omega_d; v] (4)."""

DESIGN_DIR = Path(__file__).resolve().parent / "designs"
"""The shipped (committed) design cache."""
USER_CACHE_DIR = Path(os.path.expanduser("~/.cache/quadpilot"))
"""Default user cache for designs not shipped with the package."""

# --------------------------------------------------------------------------------------------
# Specification and result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LmiDesignSpec:
    """All inputs of the joint design; `key()` hashes them for the design cache.

    Attributes
    ----------
    alpha : float
        Centre of the eigenvalue disk D(alpha, r) in the z-plane [-].
    r : float
        Target radius of the disk [-]; the design iterates until the certified radius
        rho <= r. With the Table 2 model and the 12 pi rad/s rate box a closed-loop mode near
        z = 0.996 remains (method.md sec. 7), so alpha + r must nearly reach 1.
    rate_bound : float
        Half-width of the box of (phi_dot, theta_dot, psi_dot) that spans the polytope of
        eq. (5) [rad/s].
    Ts : float
        Sampling time of the inner loop [s].
    G_y : float
        Output-noise gain, G_y = G_y I3 in eq. (5) [rad].
    sigma_omega : float
        Standard deviation of the fictitious noise omega_d in the synthesis [rad/s].
    zeta : float
        Fault model d_{k+1} = zeta d_k [-]; 1 is the integrator of the observer (6).
    params : QuadrotorParams
        Physical parameters (Table 2).
    structure : str
        "per_axis": K and H_e act axis by axis (K[i] only on the angle and rate of axis i,
        H_e column j only on axis j's states and fault); "full": every entry free.
    tie_roll_pitch : bool
        With "per_axis" and I_x = I_y: one gain set for roll and pitch (the problem is
        symmetric under swapping them together with psi_dot -> -psi_dot).
    r_start_K, r_start_H : float
        Disk radii about alpha for the separate start designs K0 and H0 (sec. 6 steps 1-2).
    K0_objective, H0_objective : str
        Which point of the start LMI's feasible set is taken, see `_start_objective`.
        The start decides which local solution the joint stages reach. Minimum-gain starts
        give the quietest designs; with a minimum-gain H0 for r_start_H = 0.085 the disk
        stage needs about 7 steps, for 0.09 about 55 (slightly quieter result). Centred
        starts converge in 2-6 steps but to observer gains 10-20 times larger (torque
        noise bound about 1 N m instead of 0.7).
    max_iter : int
        Cap on the convex-concave iterations of the disk stage (sec. 6 step 4).
    noise_iter : int
        Cap on the convex-concave iterations of the noise stage (sec. 6 step 5); 0 skips it.
    noise_tol : float
        The noise stage stops once a step lowers the objective by less than this fraction.
    noise_objective : str
        What the noise stage minimises, see `_objective_weights`.
    input_weight : float
        Weight of the torque covariance tr(Ku S Ku^T) [1/(N m)^2] added to the noise
        objective (not in method.md; 0 keeps the method's objective).
    r_margin : float
        Relative margin below r at which the disk stage stops and the noise stage holds the
        disk, so that the certificate at r is strict.
    prox_weight : float
        Weight of the (relative) change of the gains in the noise-stage objective.
    disk_prox : float
        The same in the disk stage, against the radius decrease t.
    method_version : int
        Version of this algorithm; bump it to invalidate cached designs.
    fault_gain_scale : float
        Factor on the fault rows H_f of H_e after the noise stage, then certified anew
        (`analyse`; the design fails if the radius exceeds r). Below 1 the fault estimate is
        slower: a command delay between autopilot and plant looks to the observer like a
        fault, and a fast estimator compensating it is what sets the cascade's delay margin
        (`autopilot.control.cascade.delay_margin`). 1 (the default, the method's design) leaves the
        design and its key as they were.
    """

    alpha: float = 0.9
    r: float = 0.097
    rate_bound: float = 12.0 * np.pi
    Ts: float = 1e-3
    G_y: float = 0.01
    sigma_omega: float = 1.0
    zeta: float = 1.0
    params: QuadrotorParams = TABLE2
    structure: str = "per_axis"
    tie_roll_pitch: bool = True
    r_start_K: float = 0.09
    r_start_H: float = 0.085
    K0_objective: str = "min_gain"
    H0_objective: str = "min_gain"
    max_iter: int = 150
    noise_iter: int = 20
    noise_tol: float = 3e-3
    noise_objective: str = "attitude_scaled"
    input_weight: float = 0.0
    r_margin: float = 1e-3
    prox_weight: float = 0.1
    disk_prox: float = 1e-3
    method_version: int = 1
    fault_gain_scale: float = 1.0

    def to_dict(self) -> dict:
        """Plain-data form (floats, ints, strings), used for the key and the cache file.

        Fields added after designs were cached are left out at their default, so the keys
        (and files) of those designs stay valid.
        """
        d = dataclasses.asdict(self)
        if d["fault_gain_scale"] == 1.0:
            del d["fault_gain_scale"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> LmiDesignSpec:
        d = dict(d)
        d["params"] = QuadrotorParams(**d["params"])
        return cls(**d)

    def key(self) -> str:
        """Stable short hash of every input (12 hex digits), the cache key.

        Floats are written with `float.hex`, so the key is exact and independent of
        printing precision.
        """
        def canon(v):
            if isinstance(v, dict):
                return {k: canon(v[k]) for k in sorted(v)}
            if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
                return float(v).hex()          # alpha=1 and alpha=1.0 hash alike
            return v
        text = json.dumps(canon(self.to_dict()), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def model(self) -> AttitudeModel:
        """The nominal observer model (6) at Ts."""
        return AttitudeModel.from_params(self.Ts, self.params)

    def vertices(self) -> np.ndarray:
        """The 8 vertices of the rate box, shape (8, 3) [rad/s]."""
        return rate_vertices(self.rate_bound)


_LOADED: dict = {}
"""Designs read by `LmiDesign.load`: (path, size, mtime) -> LmiDesign."""


@dataclass
class LmiDesign:
    """A certified joint design and its certificate.

    Attributes
    ----------
    spec : LmiDesignSpec
    K : ndarray, shape (3, 6)
        State feedback of (7) [N m/rad, N m s/rad].
    H_e : ndarray, shape (9, 3)
        Observer gain [H_i; H_f] of (6) [-, 1/s, N m/rad].
    P : ndarray, shape (15, 15)
        Common Lyapunov matrix of the loop w- = [x; e_x; e_d] (original units, scaled to
        lambda_min(P) = 1): (cal_A_i - alpha I)^T P (cal_A_i - alpha I) < rho^2 P at all vertices.
    rho : float
        Certified disk radius, max over the vertices of the P-induced norm of cal_A_i - alpha I.
    vertex_margins : ndarray, shape (8,)
        Relative residual of the disk LMI at radius spec.r per vertex,
        lambda_min(P^-1/2 (r^2 P - M_i^T P M_i) P^-1/2) / r^2 = 1 - (||M_i||_P / r)^2.
    solve_time_s : float
        Wall time of `design_lmi` [s].
    iterations : int
        Convex-concave iterations (disk and noise stages together).
    S : ndarray, shape (15, 15) or None
        Covariance bound of the noise stage, S > cal_A S cal_A^T + cal_G W cal_G^T.
    history : list of dict
        One entry per iteration: stage, rho, trace of the attitude block of S, time.
    """

    spec: LmiDesignSpec
    K: np.ndarray
    H_e: np.ndarray
    P: np.ndarray
    rho: float
    vertex_margins: np.ndarray
    solve_time_s: float
    iterations: int
    S: np.ndarray | None = None
    history: list = field(default_factory=list)

    def save(self, path: str | os.PathLike) -> None:
        """Write the design to an npz file (no pickles: spec and history as JSON)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = dict(K=self.K, H_e=self.H_e, P=self.P, rho=np.float64(self.rho),
                      vertex_margins=self.vertex_margins,
                      solve_time_s=np.float64(self.solve_time_s),
                      iterations=np.int64(self.iterations),
                      spec_json=np.array(json.dumps(self.spec.to_dict(), sort_keys=True)),
                      key=np.array(self.spec.key()),
                      history_json=np.array(json.dumps(self.history)))
        if self.S is not None:
            arrays["S"] = self.S
        # write then rename, so a concurrent reader never sees half a file
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> LmiDesign:
        """Read a design written by `save`; checks that the stored key matches the spec. A file
        read before (same path, size and modification time) comes from memory, as a copy: the
        vehicle rebuilds its controller at each arming, inside a step boundary, and the .npz
        read took 15 ms idle, 140 ms on a loaded machine (issue 24: a real-time arming cut)."""
        st = os.stat(path)
        memo = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
        if memo not in _LOADED:
            if len(_LOADED) >= 8:  # a few designs are in use at once
                _LOADED.clear()
            _LOADED[memo] = cls._read(path)
        return copy.deepcopy(_LOADED[memo])

    @classmethod
    def _read(cls, path: str | os.PathLike) -> LmiDesign:
        with np.load(path, allow_pickle=False) as f:
            spec = LmiDesignSpec.from_dict(json.loads(str(f["spec_json"])))
            if str(f["key"]) != spec.key():
                raise ValueError(f"{path}: stored key {f['key']} does not match its spec "
                                 f"({spec.key()}); the spec format changed")
            return cls(spec=spec, K=f["K"].copy(), H_e=f["H_e"].copy(), P=f["P"].copy(),
                       rho=float(f["rho"]), vertex_margins=f["vertex_margins"].copy(),
                       solve_time_s=float(f["solve_time_s"]),
                       iterations=int(f["iterations"]),
                       S=f["S"].copy() if "S" in f.files else None,
                       history=json.loads(str(f["history_json"])))


# --------------------------------------------------------------------------------------------
# The closed loop, eq. (8) re-derived (method.md sec. 4)
# --------------------------------------------------------------------------------------------
def closed_loop_matrix(K: np.ndarray, H_e: np.ndarray, rates: np.ndarray,
                       model_spec: LmiDesignSpec | None = None) -> np.ndarray:
    """cal_A(x) of the 15-state loop w- = [x; e_x; e_d] (method.md sec. 4, not the printed (8)).

    With e = z - z^ and the law (7) at x_d = 0, u + d = -K x + K e_x + e_d, and

        x+   = (A(x) - B K) x + B K e_x + B e_d
        e_x+ = A31 x + A33 e_x + B e_d,       A31 = A(x) - A~ - (B - B~) K
                                              A33 = A~ - H_i C + (B - B~) K
        e_d+ = -H_f C e_x + e_d  (+ (zeta - 1) d, which vanishes for zeta = 1)

    B is constant in eq. (5), so B~ = B and the (B - B~) K terms are zero. The fault d itself
    has the row [0, zeta I, 0, 0] and is left out: it is the exogenous fault generator.

    Parameters
    ----------
    K : ndarray, shape (3, 6)
    H_e : ndarray, shape (9, 3)
    rates : array_like, shape (3,)
        (phi_dot, theta_dot, psi_dot) at which A(x) is evaluated [rad/s].
    model_spec : LmiDesignSpec, optional
        Supplies Ts and params (default spec if None).

    Returns
    -------
    cal_A : ndarray, shape (15, 15)
    """
    spec = model_spec if model_spec is not None else LmiDesignSpec()
    m = spec.model()
    A = discrete_A(np.asarray(rates, dtype=float), spec.Ts, spec.params)
    B, B_nom, A_nom, C = m.B, m.B, m.A_nom, m.C
    H_i, H_f = H_e[:N_X], H_e[N_X:]
    A31 = A - A_nom - (B - B_nom) @ K
    A33 = A_nom - H_i @ C + (B - B_nom) @ K
    Z = np.zeros
    return np.block([[A - B @ K, B @ K, B],
                     [A31, A33, B],
                     [Z((N_U, N_X)), -H_f @ C, np.eye(N_U)]])


def closed_loop_noise_matrix(K: np.ndarray, H_e: np.ndarray, rates: np.ndarray,
                             model_spec: LmiDesignSpec | None = None) -> np.ndarray:
    """cal_G(x) of the 15-state loop: input matrix of [omega_d; v] (method.md sec. 4).

        cal_G = [[G_p, 0], [G_p, -H_i G_y], [0, -H_f G_y]]

    K does not enter (the noise does not reach u except through the estimate); it is
    accepted for a signature symmetric with `closed_loop_matrix`.

    Returns
    -------
    cal_G : ndarray, shape (15, 4)
    """
    spec = model_spec if model_spec is not None else LmiDesignSpec()
    Gp = discrete_Gp(np.asarray(rates, dtype=float), spec.Ts, spec.params)
    Gy = spec.G_y * np.eye(N_Y)
    H_i, H_f = H_e[:N_X], H_e[N_X:]
    return np.block([[Gp, np.zeros((N_X, N_Y))],
                     [Gp, -H_i @ Gy],
                     [np.zeros((N_U, 1)), -H_f @ Gy]])


def noise_weight(spec: LmiDesignSpec) -> np.ndarray:
    """W = diag(sigma_omega^2, I3), covariance of [omega_d; v] in the synthesis."""
    return np.diag([spec.sigma_omega ** 2] + [1.0] * N_Y)


# --------------------------------------------------------------------------------------------
# Gain structure: (K, H_e) = linear map of a parameter vector theta
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GainStructure:
    """Linear parametrisation K = sum_l theta_l EK_l, H_e = sum_l theta_l EH_l.

    Attributes
    ----------
    EK : ndarray, shape (n, 3, 6)
    EH : ndarray, shape (n, 9, 3)
    names : tuple of str
    """

    EK: np.ndarray
    EH: np.ndarray
    names: tuple

    @property
    def n(self) -> int:
        return len(self.names)

    def gains(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        theta = np.asarray(theta, dtype=float)
        return (np.tensordot(theta, self.EK, axes=1), np.tensordot(theta, self.EH, axes=1))

    def theta(self, K: np.ndarray, H_e: np.ndarray) -> np.ndarray:
        """Least-squares projection of (K, H_e) on the structure (exact if it conforms)."""
        Amat = np.concatenate([self.EK.reshape(self.n, -1), self.EH.reshape(self.n, -1)], axis=1).T
        b = np.concatenate([K.ravel(), H_e.ravel()])
        return np.linalg.lstsq(Amat, b, rcond=None)[0]


def gain_structure(spec: LmiDesignSpec) -> GainStructure:
    """The parametrisation selected by spec.structure and spec.tie_roll_pitch."""
    EK, EH, names = [], [], []

    def add(entries_K, entries_H, name):
        ek, eh = np.zeros((N_U, N_X)), np.zeros((N_X + N_U, N_Y))
        for i, j in entries_K:
            ek[i, j] = 1.0
        for i, j in entries_H:
            eh[i, j] = 1.0
        EK.append(ek), EH.append(eh), names.append(name)

    if spec.structure == "full":
        for i in range(N_U):
            for j in range(N_X):
                add([(i, j)], [], f"K[{i},{j}]")
        for i in range(N_X + N_U):
            for j in range(N_Y):
                add([], [(i, j)], f"H_e[{i},{j}]")
    elif spec.structure == "per_axis":
        tie = spec.tie_roll_pitch
        if tie and not np.isclose(spec.params.I_x, spec.params.I_y):
            raise ValueError("tie_roll_pitch needs I_x = I_y")
        groups = [("rp", (0, 1)), ("yaw", (2,))] if tie else [("roll", (0,)), ("pitch", (1,)),
                                                                ("yaw", (2,))]
        for gname, axes in groups:
            add([(a, 2 * a) for a in axes], [], f"k_angle_{gname}")
            add([(a, 2 * a + 1) for a in axes], [], f"k_rate_{gname}")
            add([], [(2 * a, a) for a in axes], f"h_angle_{gname}")
            add([], [(2 * a + 1, a) for a in axes], f"h_rate_{gname}")
            add([], [(N_X + a, a) for a in axes], f"h_fault_{gname}")
    else:
        raise ValueError(f"unknown structure {spec.structure!r}")
    return GainStructure(np.array(EK), np.array(EH), tuple(names))


# --------------------------------------------------------------------------------------------
# Numerical helpers (plain numpy)
# --------------------------------------------------------------------------------------------
def _sym(Z):
    return 0.5 * (Z + Z.T)


def p_norm(P: np.ndarray, M: np.ndarray) -> float:
    """The P-induced norm ||M||_P = max_w sqrt(w^T M^T P M w / w^T P w) [-]."""
    R = np.linalg.cholesky(_sym(P)).T          # P = R^T R
    return float(np.linalg.norm(R @ M @ np.linalg.inv(R), 2))


def _unique(mats: list[np.ndarray]) -> list[int]:
    """Indices of the first occurrence of each distinct matrix (exact equality)."""
    keep: list[int] = []
    for i, Mi in enumerate(mats):
        if not any(np.array_equal(Mi, mats[j]) for j in keep):
            keep.append(i)
    return keep


class _Problem:
    """Vertex data of one spec, shared by the solver stages.

    All cal_A_i(theta) - alpha I = M0_i + sum_l theta_l N_il are kept in original units;
    every stage maps them into its own working coordinates.
    """

    def __init__(self, spec: LmiDesignSpec):
        self.spec = spec
        self.model = spec.model()
        self.gs = gain_structure(spec)
        self.V = spec.vertices()
        zK, zH = np.zeros((N_U, N_X)), np.zeros((N_X + N_U, N_Y))
        I = np.eye(N_W)
        M0 = [closed_loop_matrix(zK, zH, v, spec) - spec.alpha * I for v in self.V]
        # cal_A is affine in (K, H_e): its linear part does not depend on the vertex except
        # through A(x), which sits in M0, so N_l is the same at every vertex
        self.N = np.array([closed_loop_matrix(ek, eh, self.V[0], spec)
                           - closed_loop_matrix(zK, zH, self.V[0], spec)
                           for ek, eh in zip(self.gs.EK, self.gs.EH)])
        # only distinct vertex matrices need an LMI (for I3 = 0, A depends on psi_dot only)
        self.disk_idx = _unique(M0)
        self.M0 = M0
        G0 = [closed_loop_noise_matrix(zK, zH, v, spec) for v in self.V]
        self.G0 = G0
        self.NG = np.array([closed_loop_noise_matrix(zK, eh, self.V[0], spec) - G0[0]
                            for eh in self.gs.EH])
        # the noise LMI depends on (cal_A_i, g_i g_i^T), g the omega_d column; +-g is one LMI
        keys = [np.concatenate([M0[i].ravel(), (G0[i][:, :1] @ G0[i][:, :1].T).ravel()])
                for i in range(len(self.V))]
        self.noise_idx = _unique(keys)
        self.W = noise_weight(spec)

    def M(self, theta, i):
        """cal_A_i(theta) - alpha I, numpy."""
        return self.M0[i] + np.tensordot(theta, self.N, axes=1)

    def calA(self, theta, i):
        return self.M(theta, i) + self.spec.alpha * np.eye(N_W)

    def calG(self, theta, i):
        return self.G0[i] + np.tensordot(theta, self.NG, axes=1)

    def rho(self, P, theta) -> float:
        """Certified radius of (P, theta): max over vertices of ||cal_A_i - alpha I||_P."""
        return max(p_norm(P, self.M(theta, i)) for i in self.disk_idx)

    def spectral_bound(self, theta) -> float:
        """max_i max |eig(cal_A_i) - alpha|: a lower bound of any certified radius."""
        return max(np.abs(np.linalg.eigvals(self.M(theta, i))).max() for i in self.disk_idx)

    def cov_residual(self, S, theta) -> float:
        """min over the noise vertices of lambda_min(S^-1/2 (S - A S A^T - G W G^T) S^-1/2)."""
        worst = np.inf
        for i in self.noise_idx:
            A, G = self.calA(theta, i), self.calG(theta, i)
            Rm = S - A @ S @ A.T - G @ self.W @ G.T
            Li = np.linalg.inv(np.linalg.cholesky(_sym(S)))
            worst = min(worst, np.linalg.eigvalsh(_sym(Li @ Rm @ Li.T))[0])
        return float(worst)


# --------------------------------------------------------------------------------------------
# cvxpy stages
# --------------------------------------------------------------------------------------------
def _solve(prob, **opts) -> bool:
    """Solve with Clarabel; False on a solver failure or a non-optimal status.

    'optimal_inaccurate' is accepted here: every result is checked in numpy afterwards
    (method.md sec. 7), which is what decides whether it is used.
    """
    import warnings

    import cvxpy as cp
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": judged by the numpy check instead
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=cp.CLARABEL, **opts)
    except cp.error.SolverError:
        return False
    return prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def _block_structure_constraints(X, blocks, tie_pairs):
    """Zero every entry of X outside the diagonal blocks; tie blocks in tie_pairs."""
    cons = []
    n = X.shape[0]
    owner = np.full(n, -1)
    for b, idx in enumerate(blocks):
        owner[list(idx)] = b
    for i in range(n):
        for j in range(i + 1, n):
            if owner[i] != owner[j]:
                cons.append(X[i, j] == 0)
    for a, b in tie_pairs:
        ia, ib = list(blocks[a]), list(blocks[b])
        cons.append(X[np.ix_(ia, ia)] == X[np.ix_(ib, ib)])
    return cons


def _state_scale(spec: LmiDesignSpec) -> np.ndarray:
    """Diagonal scaling t of w- = [x; e_x; e_d] (w~ = t w) that makes the entries comparable.

    A mode at z ~ alpha decays over about 1 / (1 - alpha) steps, so a rate of
    angle (1 - alpha) / Ts moves the angle as much: rates are scaled by tau = Ts / (1 - alpha).
    A fault error e_d changes the rate by b e_d per step (b = Ts l / I), about
    b e_d / (1 - alpha) over a decay time: e_d is scaled by tau b / (1 - alpha).
    """
    tau = spec.Ts / (1.0 - spec.alpha)
    b = spec.model().B[[1, 3, 5], [0, 1, 2]]
    sx = np.array([1.0, tau] * 3)
    return np.concatenate([sx, sx, tau * b / (1.0 - spec.alpha)])


def _start_objective(cp, v, kind: str):
    """Objective of a start LMI: "center" (pure feasibility, the solver returns a point
    deep inside the set, i.e. eigenvalues near alpha) or "min_gain" (min ||Y||^2 or
    ||Z||^2, gentle gains whose eigenvalues sit near the rim of the disk)."""
    if kind == "center":
        return 0
    if kind == "min_gain":
        return cp.sum_squares(v)
    raise ValueError(f"unknown start objective {kind!r}")


def start_feedback(spec: LmiDesignSpec, vertices: np.ndarray | None = None,
                   r: float | None = None, return_lmi: bool = False):
    """Step 1 of sec. 6: polytopic disk state feedback K0 = Y X^-1.

    Solves X >= I, [[r X, (A_i X - B Y - alpha X)^T], [., r X]] >= 0 at every vertex, in
    states scaled so that angles and rates have comparable size (rates by Ts / (1 - alpha)).
    With spec.structure = "per_axis", X is block diagonal per axis and Y has K's pattern,
    so K0 = Y X^-1 has the per-axis pattern.

    Parameters
    ----------
    spec : LmiDesignSpec
    vertices : ndarray, shape (n, 3), optional
        Rate vertices [rad/s]; default the 8 vertices of spec. Pass [[0, 0, 0]] for a
        design at hover only.
    r : float, optional
        Disk radius, default spec.r_start_K.
    return_lmi : bool
        Also return (X, Y, the scaled A_i, B, T) for an independent check.

    Returns
    -------
    K0 : ndarray, shape (3, 6)
    """
    import cvxpy as cp
    r = spec.r_start_K if r is None else r
    V = spec.vertices() if vertices is None else np.atleast_2d(vertices)
    m = spec.model()
    gs = gain_structure(spec)
    T = np.diag(_state_scale(spec)[:N_X])
    Ti = np.linalg.inv(T)
    As = [T @ discrete_A(v, spec.Ts, spec.params) @ Ti for v in V]
    As = [As[i] for i in _unique(As)]
    Bt = T @ m.B
    X = cp.Variable((N_X, N_X), symmetric=True)
    y = cp.Variable(gs.n)
    EK = gs.EK.reshape(gs.n, -1)
    keepK = np.abs(EK).sum(axis=1) > 0
    Y = cp.reshape(EK[keepK].T @ y[np.flatnonzero(keepK)], (N_U, N_X), order="C")
    cons = [X >> np.eye(N_X)]
    if spec.structure == "per_axis":
        blocks = [(0, 1), (2, 3), (4, 5)]
        cons += _block_structure_constraints(X, blocks, [(0, 1)] if spec.tie_roll_pitch else [])
    for A in As:
        Nm = A @ X - Bt @ Y - spec.alpha * X
        cons.append(_sym(cp.bmat([[r * X, Nm.T], [Nm, r * X]])) >> 0)
    prob = cp.Problem(cp.Minimize(_start_objective(cp, y, spec.K0_objective)), cons)
    if not _solve(prob):
        raise RuntimeError(f"start feedback LMI: {prob.status}")
    Xv, Yv = X.value, Y.value
    K0 = np.linalg.solve(Xv.T, Yv.T).T @ T      # K in original units: u = -K x = -(Y X^-1) T x
    if return_lmi:
        return K0, dict(X=Xv, Y=Yv, A=As, B=Bt, T=T, r=r, alpha=spec.alpha)
    return K0


def start_observer(spec: LmiDesignSpec, r: float | None = None) -> np.ndarray:
    """Step 2 of sec. 6: disk observer on (A~_e, C_e), H0 = P_o^-1 Z.

    Solves P_o >= I, [[r P_o, (P_o A~_e - Z C_e - alpha P_o)^T], [., r P_o]] >= 0 in scaled
    states. With "per_axis", P_o is block diagonal per axis and Z has H_e's pattern.

    Returns
    -------
    H0 : ndarray, shape (9, 3)
    """
    import cvxpy as cp
    r = spec.r_start_H if r is None else r
    m = spec.model()
    gs = gain_structure(spec)
    T = np.diag(_state_scale(spec)[N_X:])
    Ti = np.linalg.inv(T)
    Ae = T @ m.A_e @ Ti
    Ce = m.C_e @ Ti
    Po = cp.Variable((N_X + N_U, N_X + N_U), symmetric=True)
    z = cp.Variable(gs.n)
    EH = gs.EH.reshape(gs.n, -1)
    keep = np.abs(EH).sum(axis=1) > 0
    # Z = P_o T H: Z has H's pattern when P_o is block diagonal per axis
    Z = cp.reshape(EH[keep].T @ z[np.flatnonzero(keep)], (N_X + N_U, N_Y), order="C")
    cons = [Po >> np.eye(N_X + N_U)]
    if spec.structure == "per_axis":
        blocks = [(0, 1, 6), (2, 3, 7), (4, 5, 8)]
        cons += _block_structure_constraints(Po, blocks, [(0, 1)] if spec.tie_roll_pitch else [])
    Nm = Po @ Ae - Z @ Ce - spec.alpha * Po
    cons.append(_sym(cp.bmat([[r * Po, Nm.T], [Nm, r * Po]])) >> 0)
    prob = cp.Problem(cp.Minimize(_start_objective(cp, z, spec.H0_objective)), cons)
    if not _solve(prob):
        raise RuntimeError(f"start observer LMI: {prob.status}")
    # in scaled coordinates H~ = P_o^-1 Z; the original gain is T^-1 H~
    return Ti @ np.linalg.solve(Po.value, Z.value)


def analyse(prob: _Problem, theta: np.ndarray, tol: float = 1e-5) -> tuple[float, np.ndarray]:
    """Step 3 of sec. 6: for fixed gains, the smallest certified radius by bisection.

    Solves P >= I, [[rho P, M_i^T P], [P M_i, rho P]] >= 0 (M_i = cal_A_i - alpha I) at the
    distinct vertices, bisecting rho between the spectral lower bound and a feasible value.
    The returned radius is the exact P-norm of the best P, computed in numpy.

    Returns
    -------
    rho : float
    P : ndarray, shape (15, 15), original units, lambda_min(P) = 1
    """
    import cvxpy as cp
    Ms = [prob.M(theta, i) for i in prob.disk_idx]
    lo = prob.spectral_bound(theta)
    # diagonal scaling from the Lyapunov matrix of the worst vertex (method.md sec. 7)
    P0 = sla.solve_discrete_lyapunov((Ms[0] / (1.02 * lo)).T, np.eye(N_W))
    t = np.sqrt(np.diag(P0))
    t = t / t.min()
    Mw = [(M * t[:, None]) / t[None, :] for M in Ms]
    P = cp.Variable((N_W, N_W), symmetric=True)
    rho_p = cp.Parameter(nonneg=True)
    cons = [P >> np.eye(N_W)]
    cons += [_sym(cp.bmat([[rho_p * P, M.T @ P], [P @ M, rho_p * P]])) >> 0 for M in Mw]
    cp_prob = cp.Problem(cp.Minimize(0), cons)

    def attempt(rho_try):
        rho_p.value = rho_try
        if not _solve(cp_prob) or P.value is None:
            return None
        Po = t[:, None] * P.value * t[None, :]
        try:
            return prob.rho(Po, theta), Po
        except np.linalg.LinAlgError:
            return None

    best = None
    hi = 1.01 * lo
    while best is None:
        best = attempt(hi)
        if best is None:
            lo, hi = hi, hi * 1.25
            if hi > 10.0:
                raise RuntimeError("analysis: no common Lyapunov matrix found")
    hi = best[0]
    while hi - lo > tol:
        res = attempt(0.5 * (lo + hi))
        if res is not None and res[0] < hi:
            best, hi = res, res[0]
        else:
            lo = 0.5 * (lo + hi)
    rho, Po = best
    return rho, Po / np.linalg.eigvalsh(Po)[0]


_COV_SLACK = 1e-3
"""Relative slack kappa of the covariance bound, S >= A S A^T / (1 - kappa) + G W G^T."""


def _clean(X: np.ndarray, rel: float = 1e-12) -> np.ndarray:
    """Zero the round-off entries of a transformed matrix (|x| < rel max|x|).

    Products like R N R^-1 leave 1e-17-sized entries where N is structurally zero; rows made
    of them derail Clarabel's equilibration (NumericalError in the noise stage).
    """
    X = np.array(X, dtype=float)
    X[np.abs(X) < rel * np.abs(X).max()] = 0.0
    return X


def _whiten(Pc):
    """R with Pc = R^T R, and R^-1 (working coordinates in which Pc = I)."""
    R = np.linalg.cholesky(_sym(Pc)).T
    return R, np.linalg.inv(R)


def _disk_constraints(cp, prob, theta, Pw, Pc, radius):
    """Linearised disk LMIs of sec. 6 step 4 in coordinates where Pc = I.

    [[r P, M_i^T], [M_i, r (2 Pc^-1 - Pc^-1 P Pc^-1)]] >= 0; with w~ = R w (Pc = R^T R)
    it reads [[r P~, M~_i^T], [M~_i, r (2 I - P~)]] >= 0, M~_i = R M_i R^-1.
    """
    R, Ri = _whiten(Pc)
    I = np.eye(N_W)
    Nw = _clean(np.array([R @ Nl @ Ri for Nl in prob.N]).reshape(prob.gs.n, -1).T)
    cons = []
    for i in prob.disk_idx:
        Mw = _clean(R @ prob.M0[i] @ Ri) + cp.reshape(Nw @ theta, (N_W, N_W), order="C")
        cons.append(_sym(cp.bmat([[radius * Pw, Mw.T], [Mw, radius * (2 * I - Pw)]])) >> 0)
    # P is homogeneous in the exact condition; fix its scale near Pc, where the
    # linearisation of P^-1 is tightest
    cons += [Pw >> 1e-4 * I, cp.trace(Pw) == N_W]
    return cons, R


def _disk_step(prob, Pc, theta_c, rho_c, r_goal, scale, prox):
    """One convex-concave step of the disk stage (sec. 6 step 4); None if the solver fails.

    In coordinates where Pc = I, minimise t + prox ||delta||^2 over (P~, delta, t) with

        [[rho_c P~ + t I, M~_i(theta)^T], [M~_i(theta), rho_c (2 I - P~) + t I]] >= 0,

    theta = theta_c + scale * delta, t >= r_goal - rho_c. The shift t I stands for the
    change of the radius, (rho_c + t) P~ linearised about P~ = I; the tangent of P^-1 is the
    lower bound of step 4. Neither makes the step exactly conservative in t, so the new
    radius is recomputed exactly in numpy (`_Problem.rho`) and the step is accepted only if
    it decreased: the accepted iterates are certified and monotone. One solve per step,
    no search over trial radii: several times faster than bisecting rho in each step.
    """
    import cvxpy as cp
    Pw = cp.Variable((N_W, N_W), symmetric=True)
    # the solver sees the relative change delta, theta = theta_c + scale * delta: the gains
    # span four decades (h_angle ~ 0.1 to k_angle ~ 100)
    delta = cp.Variable(prob.gs.n)
    t = cp.Variable()
    theta = theta_c + cp.multiply(scale, delta)
    R, Ri = _whiten(Pc)
    I = np.eye(N_W)
    Nw = _clean(np.array([R @ Nl @ Ri for Nl in prob.N]).reshape(prob.gs.n, -1).T)
    cons = [Pw >> 1e-4 * I, cp.trace(Pw) == N_W, t >= r_goal - rho_c]
    for i in prob.disk_idx:
        Mw = _clean(R @ prob.M0[i] @ Ri) + cp.reshape(Nw @ theta, (N_W, N_W), order="C")
        cons.append(_sym(cp.bmat([[rho_c * Pw + t * I, Mw.T],
                                  [Mw, rho_c * (2 * I - Pw) + t * I]])) >> 0)
    cp_prob = cp.Problem(cp.Minimize(t + prox * cp.sum_squares(delta)), cons)
    if not _solve(cp_prob) or Pw.value is None:
        return None
    return R.T @ Pw.value @ R, theta_c + scale * delta.value


def initial_covariance(prob: _Problem, theta: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Covariance bound for fixed gains: min tr(S_x) s.t. S >= A_i S A_i^T + G_i W G_i^T.

    Convex for fixed (K, H_e): [[(1 - kappa) S - G W G^T, A S], [S A^T, S]] >= 0 at the
    noise vertices, solved in coordinates scaled by the hover covariance. The slack
    kappa = _COV_SLACK keeps the bound strict and gives the noise stage an interior to move
    in: the loop is barely contractive in the S-geometry (||A||_S ~ 1 - 1e-6 without it).
    P, the disk certificate, serves for a last inflation S + delta P^-1, which is strict
    because ||A_i||_P <= |alpha| + rho < 1.
    """
    import cvxpy as cp
    i0 = prob.noise_idx[0]
    A0, G0 = prob.calA(theta, i0), prob.calG(theta, i0)
    S0 = sla.solve_discrete_lyapunov(A0, G0 @ prob.W @ G0.T)
    t = 1.0 / np.sqrt(np.diag(S0))
    S = cp.Variable((N_W, N_W), symmetric=True)
    cons = [S >> 1e-6 * np.eye(N_W)]
    for i in prob.noise_idx:
        A = (prob.calA(theta, i) * t[:, None]) / t[None, :]
        G = prob.calG(theta, i) * t[:, None]
        cons.append(_sym(cp.bmat([[(1.0 - _COV_SLACK) * S - G @ prob.W @ G.T, A @ S],
                                  [S @ A.T, S]])) >> 0)
    c = _objective_weights(prob.spec)
    obj = cp.sum(cp.multiply(c / t[:N_X] ** 2, cp.diag(S)[:N_X]))
    if prob.spec.input_weight > 0:
        Ku = _torque_map(prob.gs.gains(theta)[0]) / t[None, :]
        obj = obj + prob.spec.input_weight * cp.trace(Ku @ S @ Ku.T)
    cp_prob = cp.Problem(cp.Minimize(obj), cons)
    if not _solve(cp_prob):
        raise RuntimeError(f"initial covariance: {cp_prob.status}")
    Sv = S.value / t[:, None] / t[None, :]
    # the LMI holds to solver precision only: inflate along P^-1 until the check is strict
    Pinv = np.linalg.inv(P)
    delta = 1e-6 * np.trace(Sv) / np.trace(Pinv)
    for _ in range(20):
        if prob.cov_residual(Sv, theta) > 0:
            return Sv
        Sv = Sv + delta * Pinv
        delta *= 4.0
    raise RuntimeError("initial covariance: no strict bound")


def _noise_step(prob, Pc, Sc, theta_c, radius, scale, prox_weight):
    """One convex-concave step of sec. 6 step 5: min tr(S_x) with the disk LMIs kept.

    Noise LMI [[S, A_i, G_i], [A_i^T, 2 Sc^-1 - Sc^-1 S Sc^-1, 0], [G_i^T, 0, W^-1]] >= 0,
    in coordinates where Sc = I (S = L S~ L^T, Sc = L L^T).
    """
    import cvxpy as cp
    Pw = cp.Variable((N_W, N_W), symmetric=True)
    Sw = cp.Variable((N_W, N_W), symmetric=True)
    delta = cp.Variable(prob.gs.n)
    theta = theta_c + cp.multiply(scale, delta)
    cons, R = _disk_constraints(cp, prob, theta, Pw, Pc, radius)
    L = np.linalg.cholesky(_sym(Sc))
    Li = np.linalg.inv(L)
    I = np.eye(N_W)
    Winv = np.linalg.inv(prob.W)
    NA = _clean(np.array([Li @ Nl @ L for Nl in prob.N]).reshape(prob.gs.n, -1).T)
    NG = _clean(np.array([Li @ Nl for Nl in prob.NG]).reshape(prob.gs.n, -1).T)
    for i in prob.noise_idx:
        Aw = _clean(Li @ prob.calA(np.zeros(prob.gs.n), i) @ L) + cp.reshape(
            NA @ theta, (N_W, N_W), order="C")
        Gw = _clean(Li @ prob.G0[i]) + cp.reshape(NG @ theta, (N_W, N_NOISE), order="C")
        Z = np.zeros((N_W, N_NOISE))
        cons.append(_sym(cp.bmat([[(1.0 - _COV_SLACK) * Sw, Aw, Gw],
                                  [Aw.T, 2 * I - Sw, Z],
                                  [Gw.T, Z.T, Winv]])) >> 0)
    # sum_j c_j S_jj = tr(Lx S~ Lx^T), Lx = diag(sqrt(c)) L[:6]
    Lx = np.sqrt(_objective_weights(prob.spec))[:, None] * L[:N_X]
    J_c = _noise_trace(prob.spec, Sc, prob.gs.gains(theta_c)[0])
    J = cp.trace(Lx @ Sw @ Lx.T)
    if prob.spec.input_weight > 0:
        # tr(Ku S Ku^T) is bilinear in (K, S); Y >= Ku (2 Sc^-1 - Sc^-1 S Sc^-1)^-1 Ku^T
        # >= Ku S Ku^T bounds it, convex by the same tangent as the noise LMI
        Y = cp.Variable((N_U, N_U), symmetric=True)
        EK = prob.gs.EK
        NKu = np.array([np.hstack([-e, e, np.zeros((N_U, N_U))]) @ L for e in EK])
        Ku0 = np.hstack([np.zeros((N_U, 2 * N_X)), np.eye(N_U)]) @ L
        KuL = _clean(Ku0) + cp.reshape(_clean(NKu.reshape(prob.gs.n, -1).T) @ theta,
                                       (N_U, N_W), order="C")
        cons.append(_sym(cp.bmat([[Y, KuL], [KuL.T, 2 * I - Sw]])) >> 0)
        J = J + prob.spec.input_weight * cp.trace(Y)
    obj = J / J_c + prox_weight * cp.sum_squares(delta)
    cp_prob = cp.Problem(cp.Minimize(obj), cons)
    # Clarabel's equilibration fails on this problem (NumericalError in the first
    # iterations); the data are already well scaled by the whitening
    if not _solve(cp_prob, equilibrate_enable=False) or Pw.value is None:
        return None
    return R.T @ Pw.value @ R, L @ Sw.value @ L.T, theta_c + scale * delta.value


def _objective_weights(spec: LmiDesignSpec) -> np.ndarray:
    """Weights c of the noise objective sum_j c_j S_jj over the attitude block x [-, s^2].

    "attitude_scaled" (default): the attitude block in the scaled states of
    `_state_scale` (angles 1, rates tau = Ts / (1 - alpha)), var(angle) + tau^2 var(rate),
    so that neither unit dominates; "attitude": the raw SI trace, where the rate variances
    outweigh the angles by ~1e4; "angles": the angle variances only [rad^2].
    """
    c = np.zeros(N_X)
    if spec.noise_objective == "attitude_scaled":
        c = _state_scale(spec)[:N_X] ** 2
    elif spec.noise_objective == "attitude":
        c[:] = 1.0
    elif spec.noise_objective == "angles":
        c[list(ANGLE_INDEX)] = 1.0
    else:
        raise ValueError(f"unknown noise objective {spec.noise_objective!r}")
    return c


def _torque_map(K: np.ndarray) -> np.ndarray:
    """Ku with u_noise = Ku w-: u + d = -K x + K e_x + e_d, so the torque's noise part is
    [-K, K, I] w- (the fault d itself is deterministic)."""
    return np.hstack([-K, K, np.eye(N_U)])


def _noise_trace(spec: LmiDesignSpec, S: np.ndarray, K: np.ndarray | None = None) -> float:
    """The noise objective J = sum_j c_j S_jj + input_weight tr(Ku S Ku^T) of a bound S."""
    J = float(np.dot(_objective_weights(spec), np.diag(S)[:N_X]))
    if spec.input_weight > 0:
        Ku = _torque_map(K)
        J += spec.input_weight * float(np.trace(Ku @ S @ Ku.T))
    return J


def _vertex_margins(prob: _Problem, P: np.ndarray, theta: np.ndarray, r: float) -> np.ndarray:
    """1 - (||M_i||_P / r)^2 at each of the vertices (see `LmiDesign.vertex_margins`)."""
    return np.array([1.0 - (p_norm(P, prob.M(theta, i)) / r) ** 2 for i in range(len(prob.V))])


def design_lmi(spec: LmiDesignSpec = LmiDesignSpec(),
               progress: Callable[[str], None] | None = print) -> LmiDesign:
    """Joint design of K and H_e with a common-P disk certificate (method.md sec. 6).

    1. K0: polytopic disk state feedback (`start_feedback`); H0: disk observer at hover
       (`start_observer`).
    2. Analysis of (K0, H0): certified radius rho0 and P0 (`analyse`).
    3. Disk stage (`_disk_step`): convex-concave steps in (P, K, H_e) with P^-1 replaced
       by its tangent 2 Pc^-1 - Pc^-1 P Pc^-1, minimising the radius change t plus a
       penalty on the relative change of the gains. Every step is re-certified in numpy
       and accepted only if the exact radius decreased (else the penalty grows 4x).
       Stops at rho <= r (1 - r_margin).
    4. Noise stage (`_noise_step`): min of the attitude covariance bound (S the bound,
       W = diag(sigma_omega^2, I3)) with the disk LMIs kept at r (1 - r_margin), S^-1
       linearised the same way; stops when a step gains less than noise_tol.
    5. Independent numpy check (`verify_certificate`); raises if it fails.

    Parameters
    ----------
    spec : LmiDesignSpec
    progress : callable, optional
        Receives one line per iteration (iteration, stage, rho, time); None for silence.

    Returns
    -------
    LmiDesign

    Raises
    ------
    RuntimeError
        If the disk stage stalls above r or the final certificate fails.
    """
    log = _Journal(progress)
    prob = _Problem(spec)
    gs = prob.gs
    K0 = start_feedback(spec)
    H0 = start_observer(spec)
    theta = gs.theta(K0, H0)
    # relative scale of each gain for the change penalty; a floor keeps zero entries of a
    # "full" structure movable
    mag = np.abs(theta)
    scale = np.maximum(mag, 1e-2 * max(mag.max(), 1e-9))
    rho, P = analyse(prob, theta)
    log.add(f"[lmi {spec.key()}] it   0 start  rho={rho:.5f} ", it=0, stage="start", rho=rho, trace=None)
    r_goal = spec.r * (1.0 - spec.r_margin)
    P, theta, rho, it = _disk_stage(prob, P, theta, rho, r_goal, scale, log)
    S = None
    if spec.noise_iter > 0:
        P, S, theta, rho, it = _noise_stage(prob, P, theta, rho, r_goal, scale, it, log)
    if spec.fault_gain_scale != 1.0:
        P, S, theta, rho = _scale_fault_gain(prob, theta, log, it)
    K, H_e = gs.gains(theta)
    design = LmiDesign(spec=spec, K=K, H_e=H_e, P=P, rho=rho,
                       vertex_margins=_vertex_margins(prob, P, theta, spec.r),
                       solve_time_s=log.elapsed(), iterations=it, S=S,
                       history=log.history)
    report = verify_certificate(design)
    if not report.ok:
        raise RuntimeError(f"design failed its independent check:\n{report}")
    log.say(f"[lmi] done: rho={rho:.5f} (r={spec.r}), {it} iterations, "
            f"{design.solve_time_s:.1f}s")
    return design


def _scale_fault_gain(prob: _Problem, theta: np.ndarray, log, it: int):
    """H_f times spec.fault_gain_scale, certified anew (`analyse`): (P, S = None, theta, rho).

    The noise stage's covariance bound S belongs to the unscaled gains and is dropped.
    Raises RuntimeError if the scaled gains do not certify the disk of radius spec.r.
    """
    spec = prob.spec
    K, H_e = prob.gs.gains(theta)
    H_e = H_e.copy()
    H_e[N_X:] *= spec.fault_gain_scale
    theta = prob.gs.theta(K, H_e)
    rho, P = analyse(prob, theta)
    log.add(f"[lmi {spec.key()}] it {it:3d} H_f x {spec.fault_gain_scale:g}  rho={rho:.5f}",
            it=it, stage="fault_gain_scale", rho=rho, trace=None)
    if rho > spec.r:
        raise RuntimeError(f"with H_f x {spec.fault_gain_scale:g} the certified radius is {rho:.5f} > r = {spec.r}")
    return P, None, theta, rho


class _Journal:
    """The design's history (one dict per iteration) and its progress lines.

    Offline tooling: the solve time it reports is the only clock a design reads."""

    def __init__(self, progress):
        self.say = progress if progress is not None else (lambda s: None)
        self.t0 = time.perf_counter()
        self.history = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def add(self, line: str, **entry) -> None:
        """Record one iteration (`entry`, with the elapsed time as t) and say `line` + the time."""
        entry["t"] = self.elapsed()
        self.history.append(entry)
        self.say(f"{line} t={entry['t']:.1f}s")


def _disk_stage(prob, P, theta, rho, r_goal, scale, log: _Journal):
    """Step 3 of `design_lmi`: convex-concave disk steps until rho <= r_goal.

    Returns (P, theta, rho, iterations)."""
    spec, gs = prob.spec, prob.gs
    it = 0
    prox = spec.disk_prox
    while rho > r_goal:
        if it >= spec.max_iter:
            raise RuntimeError(f"disk stage stalled at rho = {rho:.5f} > r = {spec.r} after "
                               f"{it} iterations (K = {gs.gains(theta)[0]})")
        it += 1
        res = _disk_step(prob, P, theta, rho, r_goal, scale, prox)
        why = "solver"
        if res is not None:
            Pn, thn = res
            try:
                rn = prob.rho(Pn, thn)
                why = "" if rn < rho else "rho"
            except np.linalg.LinAlgError:
                why = "P not > 0"
        ok = why == ""
        if ok:
            P, theta, rho = Pn / np.linalg.eigvalsh(Pn)[0], thn, rn
        else:
            # a smaller step keeps the linearisation closer to the true condition
            prox *= 4.0
        log.add(f"[lmi] it {it:3d} disk   rho={rho:.5f}  {'ok  ' if ok else 'fail (' + why + ')'}",
                it=it, stage="disk", rho=rho, trace=None, ok=ok)
    return P, theta, rho, it


def _noise_stage(prob, P, theta, rho, r_goal, scale, it, log: _Journal):
    """Step 4 of `design_lmi`: minimise the attitude covariance bound with the disk kept.

    Returns (P, S, theta, rho, iterations so far)."""
    spec, gs = prob.spec, prob.gs
    S = initial_covariance(prob, theta, P)
    tr = _noise_trace(spec, S, gs.gains(theta)[0])
    log.add(f"[lmi] it {it:3d} noise  rho={rho:.5f}  tr(S_x)={tr:.4g}", it=it, stage="noise0", rho=rho, trace=tr)
    w = spec.prox_weight
    for _ in range(spec.noise_iter):
        it += 1
        res = _noise_step(prob, P, S, theta, r_goal, scale, w)
        why = "solver"
        if res is not None:
            Pn, Sn, thn = res
            try:
                rn = prob.rho(Pn, thn)
                trn = _noise_trace(spec, Sn, gs.gains(thn)[0])
                why = ("rho" if rn > spec.r * (1 - 0.5 * spec.r_margin) else
                       "trace" if trn >= tr else
                       "cov" if prob.cov_residual(Sn, thn) <= 0 else "")
            except np.linalg.LinAlgError:
                why = "P or S not > 0"
        ok = why == ""
        converged = False
        if ok:
            converged = trn > (1.0 - spec.noise_tol) * tr
            P, S, theta, rho, tr = Pn / np.linalg.eigvalsh(Pn)[0], Sn, thn, rn, trn
            w = max(0.5 * w, 1e-3)
        else:
            w *= 4.0
        log.add(f"[lmi] it {it:3d} noise  rho={rho:.5f}  tr(S_x)={tr:.4g} "
                f"{'ok  ' if ok else 'fail (' + why + ')'} w={w:.3g}",
                it=it, stage="noise", rho=rho, trace=tr, ok=ok)
        if converged:
            break
    return P, S, theta, rho, it


# --------------------------------------------------------------------------------------------
# Independent check (plain numpy, sec. 6 step 6)
# --------------------------------------------------------------------------------------------
@dataclass
class CertificateReport:
    """Outcome of `verify_certificate`.

    Attributes
    ----------
    alpha, r : float
        The disk checked, D(alpha, r) with r = spec.r.
    rho : float
        max_i ||cal_A_i - alpha I||_P recomputed from P (certified radius).
    vertices : ndarray, shape (8, 3)
        Rate vertices [rad/s].
    residual_min_eig : ndarray, shape (8,)
        lambda_min(r^2 P - M_i^T P M_i), absolute (P scaled to lambda_min(P) = 1).
    residual_rel : ndarray, shape (8,)
        The same relative to r^2 P: lambda_min(P^-1/2 (r^2 P - M_i^T P M_i) P^-1/2) / r^2.
    vertex_eig_dist : ndarray, shape (8,)
        max |eig(cal_A_i) - alpha| per vertex.
    grid_psi_dot : ndarray
        psi_dot grid [rad/s]; A(x) depends on psi_dot (and on phi_dot through I3, so the grid
        is also run at phi_dot = -bound, 0, +bound).
    grid_eig_dist : ndarray, shape (3, n_grid)
        max |eig(cal_A) - alpha| on the grid.
    max_abs_eig : float
        Largest |eig(cal_A)| over vertices and grid.
    P_min_eig : float
        lambda_min(P) (> 0 required).
    contraction : float
        |alpha| + rho: bound of the P-norm of cal_A on the polytope (< 1: w-^T P w- is a
        common Lyapunov function of the quasi-linear loop inside the rate box).
    zeta_in_disk : bool
        Whether the fault-model eigenvalue zeta lies in D(alpha, r).
    zeta_note : str
        How the mode d_{k+1} = zeta d is handled.
    ok : bool
        All checks passed: P > 0, residuals > 0 at every vertex, every eigenvalue (vertices
        and grid) inside the disk, rho < r, contraction < 1.
    """

    alpha: float
    r: float
    rho: float
    vertices: np.ndarray
    residual_min_eig: np.ndarray
    residual_rel: np.ndarray
    vertex_eig_dist: np.ndarray
    grid_psi_dot: np.ndarray
    grid_eig_dist: np.ndarray
    max_abs_eig: float
    P_min_eig: float
    contraction: float
    zeta_in_disk: bool
    zeta_note: str
    ok: bool

    def __str__(self) -> str:
        lines = [f"disk D({self.alpha}, {self.r}): certified rho = {self.rho:.6f}, "
                 f"|alpha| + rho = {self.contraction:.6f}, ok = {self.ok}",
                 f"  P: lambda_min = {self.P_min_eig:.3g}"]
        for v, a, rel, d in zip(self.vertices, self.residual_min_eig, self.residual_rel,
                                self.vertex_eig_dist):
            lines.append(f"  vertex {np.round(v / np.pi, 1)} pi rad/s: residual "
                         f"lambda_min = {a:.3e} (rel {rel:.3e}), max|eig - alpha| = {d:.6f}")
        lines.append(f"  grid of {self.grid_psi_dot.size} psi_dot values x 3 phi_dot: "
                     f"max|eig - alpha| = {self.grid_eig_dist.max():.6f}, "
                     f"max|eig| = {self.max_abs_eig:.6f}")
        lines.append(f"  zeta: {self.zeta_note}")
        return "\n".join(lines)


def verify_certificate(design: LmiDesign, n_grid: int = 401) -> CertificateReport:
    """Check a design's certificate in plain numpy, independently of the solver.

    At every vertex i of the rate box: r^2 P - (cal_A_i - alpha I)^T P (cal_A_i - alpha I)
    positive definite (r = spec.r), and eig(cal_A_i) in |z - alpha| < r; on a grid of
    psi_dot in [-bound, bound] (at phi_dot = -bound, 0, bound, the rates A(x) depends on)
    eig(cal_A) in the disk. cal_A is rebuilt with `closed_loop_matrix` from K and H_e, not
    taken from the solver.

    The fault mode d_{k+1} = zeta d is not part of the check: d has no input from the loop
    (its row in eq. (8) is [0, zeta I, 0, 0]), so zeta is an eigenvalue of the 18-state
    loop that no gain can move; the 15-state loop, which holds the fault *estimate's* error
    e_d, carries the certificate. For zeta = 1 (a constant fault) the coupling (zeta - 1) d
    into e_d vanishes, so d does not excite the loop at all and d^ -> d.

    Parameters
    ----------
    design : LmiDesign
    n_grid : int
        psi_dot grid points.
    """
    spec = design.spec
    a, r = spec.alpha, spec.r
    I = np.eye(N_W)
    P = _sym(design.P)
    p_min = float(np.linalg.eigvalsh(P)[0])
    V = spec.vertices()
    res_abs, res_rel, vdist, norms = [], [], [], []
    max_abs = 0.0
    R = np.linalg.cholesky(P).T if p_min > 0 else None
    for v in V:
        cA = closed_loop_matrix(design.K, design.H_e, v, spec)
        M = cA - a * I
        res = _sym(r ** 2 * P - M.T @ P @ M)
        res_abs.append(np.linalg.eigvalsh(res)[0])
        if R is not None:
            Ri = np.linalg.inv(R)
            res_rel.append(np.linalg.eigvalsh(_sym(Ri.T @ res @ Ri))[0] / r ** 2)
            norms.append(np.linalg.norm(R @ M @ Ri, 2))
        else:
            res_rel.append(-np.inf), norms.append(np.inf)
        ev = np.linalg.eigvals(cA)
        vdist.append(np.abs(ev - a).max())
        max_abs = max(max_abs, np.abs(ev).max())
    b = spec.rate_bound
    grid = np.linspace(-b, b, n_grid)
    gdist = np.zeros((3, n_grid))
    for j, phi_dot in enumerate((-b, 0.0, b)):
        for k, psi_dot in enumerate(grid):
            ev = np.linalg.eigvals(closed_loop_matrix(design.K, design.H_e,
                                                      (phi_dot, 0.0, psi_dot), spec))
            gdist[j, k] = np.abs(ev - a).max()
            max_abs = max(max_abs, np.abs(ev).max())
    rho = float(max(norms))
    zeta_in = abs(spec.zeta - a) < r
    note = (f"|zeta - alpha| = {abs(spec.zeta - a):.4f} {'<' if zeta_in else '>='} r: the "
            f"fault generator d+ = zeta d is exogenous (no input from the loop) and is "
            f"excluded from the disk condition; ")
    note += ("for zeta = 1 it does not drive the 15-state loop ((zeta - 1) d = 0), so a "
             "constant fault is estimated without bias" if spec.zeta == 1.0 else
             "it drives e_d through (zeta - 1) d, so d^ lags a fault of this model")
    ok = bool(p_min > 0 and min(res_abs) > 0 and min(res_rel) > 0 and max(vdist) < r
              and gdist.max() < r and rho < r and abs(a) + rho < 1.0)
    return CertificateReport(alpha=a, r=r, rho=rho, vertices=V,
                             residual_min_eig=np.array(res_abs), residual_rel=np.array(res_rel),
                             vertex_eig_dist=np.array(vdist), grid_psi_dot=grid,
                             grid_eig_dist=gdist, max_abs_eig=float(max_abs), P_min_eig=p_min,
                             contraction=abs(a) + rho, zeta_in_disk=bool(zeta_in),
                             zeta_note=note, ok=ok)


# --------------------------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------------------------
def design_path(spec: LmiDesignSpec, directory: str | os.PathLike = DESIGN_DIR) -> Path:
    """File name of a design in a cache directory: lmi_<key>.npz."""
    return Path(directory) / f"lmi_{spec.key()}.npz"


def load_or_design(spec: LmiDesignSpec = LmiDesignSpec(),
                   cache_dir: str | os.PathLike | None = None,
                   progress: Callable[[str], None] | None = print) -> LmiDesign:
    """The design of `spec`: from the shipped cache, else the user cache, else solved.

    Looks for autopilot/control/designs/lmi_<key>.npz, then <cache_dir>/lmi_<key>.npz
    (cache_dir default ~/.cache/quadpilot); solves with `design_lmi` and saves to the user
    cache only if both are missing.
    """
    shipped = design_path(spec, DESIGN_DIR)
    if shipped.exists():
        return LmiDesign.load(shipped)
    user = design_path(spec, USER_CACHE_DIR if cache_dir is None else cache_dir)
    if user.exists():
        return LmiDesign.load(user)
    design = design_lmi(spec, progress=progress)
    design.save(user)
    return design


def default_design() -> LmiDesign:
    """The design of the default spec (method.md's reference point), from the committed file."""
    return load_or_design(LmiDesignSpec())


FLIGHT_SPEC = LmiDesignSpec(alpha=0.8, r=0.2, r_start_K=0.19, r_start_H=0.18)
"""The design that flies: the disk (0.8, 0.2) instead of (0.9, 0.097). The paper leaves its
two tuning scalars unstated; method.md's best radius for alpha = 0.8 is 0.195. The wider
disk lets the observer estimate the fault about four times faster (H_f 3.8 against 0.91),
which is what the paper's large faults need: with (0.9, 0.097) the fault transient alone
moves the surveillance flight by 0.6-1.0 m, with (0.8, 0.2) by about 0.4 m (same outer
tuning procedure)."""


def flight_design() -> LmiDesign:
    """The design of FLIGHT_SPEC, loaded from the committed file."""
    return load_or_design(FLIGHT_SPEC)


VEHICLE_SPEC = LmiDesignSpec(alpha=0.85, r=0.15, r_start_K=0.14, r_start_H=0.13, fault_gain_scale=0.3)
"""The design the MAVLink vehicle flies by default (QP_TUNING = 1; the paper's scenarios fly
FLIGHT_SPEC): a deviation from the paper, which has no transport delay. The disk (0.85, 0.15)
gives a gentler state feedback (K_angle 46 against 72) and the fault gains H_f times 0.3 a
slower fault estimate, certified anew in the same disk (rho 0.1482). With the outer gains of
`autopilot.control.outer_loop.VEHICLE_GAINS` the cascade tolerates 25 ms of command delay in hover
(FLIGHT_SPEC with the paper's surveillance gains: 18 ms)."""


def vehicle_design() -> LmiDesign:
    """The design of VEHICLE_SPEC, loaded from the committed file."""
    return load_or_design(VEHICLE_SPEC)
