"""Controller assembly: the flight controller the parameters ask for, checked before flight (pure).

The parameters choose the inner loop (QP_CTRL: LMI or EKF-LQR, QP_PREFILTER), its tuning
(QP_TUNING) and the outer gains (QP_GAINS: the tuning's or QP_VEL_P / QP_POS_P / QP_POS_I).

QP_TUNING 0 is the paper's: the LMI design `autopilot.control.lmi_design.FLIGHT_SPEC`, the EKF's q_d
`autopilot.control.ekf_lqr.DEFAULT_Q_D`, the paper's surveillance gains of each controller, as the
paper's scenarios fly. QP_TUNING 1, the vehicle's default, is a deviation from the paper
(which has no transport delay) for a vehicle whose commands reach the motors late:
`autopilot.control.lmi_design.VEHICLE_SPEC` and `autopilot.control.ekf_lqr.VEHICLE_Q_D` with slower fault
estimates, and `autopilot.control.outer_loop.VEHICLE_GAINS`. Delay margins in hover
(`autopilot.control.cascade.delay_margin`, tests/autopilot/control/test_delay_margin.py): LMI 18 -> 25 ms, EKF-LQR
12 -> 25 ms. The price is a slower rejection of a torque fault (module text of the test: the
paper's full fault in hover peaks at 39 deg instead of 32 (LMI), 90 instead of 19 (EKF-LQR)).
QP_TUNING 2 (not the default) flies the LMI loop with the delay in its model
(`autopilot.control.predictor_loop.PredictorStateFeedback`, docs/delay_design.md sec. 5: 30 ms,
the paper's fault at 29 deg) with the vehicle's outer gains, and QP_TUNING 1's EKF-LQR.

The assembly builds that :class:`~autopilot.control.flight_controller.FlightController` when the choice
changed and keeps the reason when it cannot (the pre-arm report shows it).
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from autopilot.control.cascade import check_cascade
from autopilot.control.flight_controller import FlightController
from autopilot.control.outer_loop import PAPER_GAINS, VEHICLE_GAINS, OuterGains
from autopilot.parameters import ParameterRegistry
from quadwire.airframe import QuadrotorParams

__all__ = ["ControllerAssembly", "controller_key", "default_inner_loop_factory"]


def default_inner_loop_factory(kind: str, prefilter: bool, tuning: int = 0):
    """An inner loop by name and tuning (QP_TUNING: 0 the paper's, 1 the vehicle's, 2 the LMI loop
    with the delay in its model), without
    ever starting an LMI solve at arming time.

    Raises RuntimeError when the LMI design is not cached (solving takes a minute; do it with
    the design tool first).
    """
    from autopilot.control.controllers import make_inner_loop
    if kind == "lmi":
        from autopilot.control import lmi_design
        spec = lmi_design.VEHICLE_SPEC if tuning == 1 else lmi_design.FLIGHT_SPEC
        if not (lmi_design.design_path(spec, lmi_design.DESIGN_DIR).exists()
                or lmi_design.design_path(spec, lmi_design.USER_CACHE_DIR).exists()):
            raise RuntimeError("LMI design not cached")
        if tuning == 1:
            return make_inner_loop(kind, prefilter=prefilter, design=lmi_design.vehicle_design())
        if tuning == 2:
            from autopilot.control.delay_design import predictor_delay_design
            return predictor_delay_design().inner_loop(prefilter)
    if kind == "ekf_lqr" and tuning in (1, 2):
        from autopilot.control.ekf_lqr import VEHICLE_Q_D, VEHICLE_Q_D_PSI
        return make_inner_loop(kind, prefilter=prefilter, q_d=VEHICLE_Q_D, q_d_psi=VEHICLE_Q_D_PSI)
    return make_inner_loop(kind, prefilter=prefilter)


def controller_key(params: ParameterRegistry) -> tuple[str, bool, OuterGains, int]:
    """(inner-loop kind, pre-filter on, outer gains, tuning) the parameters ask for now."""
    kind = "lmi" if params.get_int(P.QP_CTRL) == 0 else "ekf_lqr"
    tuning = params.get_int(P.QP_TUNING)
    if params.get_int(P.QP_GAINS) == 1:
        gains = OuterGains(params[P.QP_VEL_P], params[P.QP_POS_P], params[P.QP_POS_I])
    elif tuning in (1, 2):
        gains = VEHICLE_GAINS[kind]
    else:
        gains = PAPER_GAINS[f"{kind}_surveillance"]
    return kind, bool(params.get_int(P.QP_PREFILTER)), gains, tuning


class ControllerAssembly:
    """Builds and keeps the flight controller the parameters ask for.

    Parameters
    ----------
    params : ParameterRegistry
    quad : QuadrotorParams
        Mass [kg] and gravity [m/s^2]: the minimum thrust is MPC_THR_MIN times hover thrust.
    inner_loop_factory : callable
        ``factory(kind, prefilter, tuning) -> InnerLoop``; kind is "lmi" or "ekf_lqr", tuning
        QP_TUNING (0 the paper's, 1 the vehicle's).

    Attributes
    ----------
    fc : FlightController or None
        The last controller built (None until one could be).
    rotor_limit : float
        The plant's rotor speed limit [rad/s] (inf: the commanded wrench acts as given, the
        paper's plant): the inner loop's estimator predicts with the torques the rotors
        realise (`autopilot.control.inner_loop.InnerLoop.set_rotor_limits`). A plant fact, set by
        the host (`gcs_tools.standalone.make_simulation`, the split shell at the handshake)
        before the flight; a change rebuilds the controller at the next arming.
    error : str
        Why the controller cannot be built now (arming is refused), empty if it can.
    """

    def __init__(self, params: ParameterRegistry, quad: QuadrotorParams, inner_loop_factory):
        self.params = params
        self.quad = quad
        self.inner_loop_factory = inner_loop_factory
        self.fc: FlightController | None = None
        self.error = ""
        self._key = None
        self.rotor_limit = math.inf

    def try_build(self) -> bool:
        """Build the controller if the parameters changed; False (and `error` set) if it cannot."""
        key = controller_key(self.params) + (self.rotor_limit,)
        if self.fc is not None and self._key == key:
            return True
        kind, prefilter, gains, tuning, rotor_limit = key
        try:
            inner = self.inner_loop_factory(kind, prefilter, tuning)
            if rotor_limit < math.inf:
                inner.set_rotor_limits(self.quad, rotor_limit)
        except Exception as err:  # the reason goes to the pre-arm report
            self.error = f"controller {kind} unavailable: {err}"
            return False
        # The cascade check runs before every flight: outer gains that do not fit the inner
        # loop (the paper's published gains with the plain selector M, say) refuse to arm.
        report = check_cascade(inner.linearization(), inner.K, gains)
        if not report.stable:
            # STATUSTEXT holds 50 characters: the short reason goes first.
            self.error = f"{kind} cascade unstable: retune QP gains ({report.describe()})"
            return False
        hover = self.quad.m * self.quad.g
        self.fc = FlightController(inner, gains, min_thrust=self.params[P.MPC_THR_MIN] * hover)
        self._key = key
        self.error = ""
        return True
