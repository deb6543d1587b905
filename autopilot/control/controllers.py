"""Build an inner loop by name: "lmi" (the paper's design) or "ekf_lqr" (the baseline)."""
from __future__ import annotations

from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.inner_loop import InnerLoop, ObserverStateFeedback
from quadwire.airframe import PAPER_ANGLE_NOISE_VAR

INNER_LOOPS = ("lmi", "ekf_lqr")


def make_inner_loop(kind: str, angle_noise_var: float = PAPER_ANGLE_NOISE_VAR, omega_d_source: str = "acting",
                    prefilter: bool = False, design=None, **options) -> InnerLoop:
    """An inner loop ready to fly.

    Parameters
    ----------
    kind : {"lmi", "ekf_lqr"}
        "lmi": observer-based state feedback with the gains of the LMI design (loaded from
        the shipped cache, `autopilot.control.lmi_design.flight_design`, unless `design` is given).
        "ekf_lqr": EKF with fault estimation and the LQR gain (`autopilot.control.ekf_lqr.EkfLqr`).
    angle_noise_var : float
        Variance of the angle noise [rad^2]; the EKF's R (the LMI gains are fixed offline).
    omega_d_source : {"acting", "command"}
        How the plant computes the gyroscopic term. The EKF's prediction models it the same
        way ("acting": from u + d^, its estimate of the acting torques); a filter whose
        model disagrees with the plant here diverges under the paper's faults. The LMI
        observer treats omega_d as noise and ignores this.
    prefilter : bool
        Exact pre-filter M* instead of the paper's selector M.
    design : LmiDesign, optional
    **options
        Passed to `EkfLqr` (q_x, q_d, sigma_omega, omega_d_source, weights via K, ...).
    """
    kind = kind.replace("-", "_")
    if kind == "lmi":
        if design is None:
            from autopilot.control.lmi_design import flight_design
            design = flight_design()
        model = AttitudeModel.from_params(design.spec.Ts, design.spec.params)
        return ObserverStateFeedback(design.K, design.H_e, model, prefilter=prefilter, name="lmi",
                                     design_key=design.spec.key())
    if kind == "ekf_lqr":
        from autopilot.control.ekf_lqr import EkfLqr
        return EkfLqr(noise_variance=angle_noise_var, omega_d_source=omega_d_source, prefilter=prefilter, **options)
    raise ValueError(f"inner loop must be one of {INNER_LOOPS}, not {kind!r}")
