"""Controller assembly: the flight controller the parameters ask for, checked before flight (pure).

The parameters choose the inner loop (QP_CTRL: LMI or EKF-LQR, QP_PREFILTER) and the outer
gains (QP_GAINS: the paper's surveillance gains or QP_VEL_P / QP_POS_P / QP_POS_I). The
assembly builds that :class:`~autopilot.flight_controller.FlightController` when the choice
changed and keeps the reason when it cannot (the pre-arm report shows it).
"""
from __future__ import annotations

from autopilot.cascade import check_cascade
from autopilot.flight_controller import FlightController
from autopilot.outer_loop import PAPER_GAINS, OuterGains
from autopilot.parameters import ParameterRegistry
from quadwire.airframe import QuadrotorParams

__all__ = ["ControllerAssembly", "controller_key", "default_inner_loop_factory"]


def default_inner_loop_factory(kind: str, prefilter: bool):
    """An inner loop by name, without ever starting an LMI solve at arming time.

    Raises RuntimeError when the LMI design is not cached (solving takes minutes; do it with
    the design tool first).
    """
    from autopilot.controllers import make_inner_loop
    if kind == "lmi":
        from autopilot import lmi_design
        spec = lmi_design.FLIGHT_SPEC
        if not (lmi_design.design_path(spec, lmi_design.DESIGN_DIR).exists()
                or lmi_design.design_path(spec, lmi_design.USER_CACHE_DIR).exists()):
            raise RuntimeError("LMI design not cached")
    return make_inner_loop(kind, prefilter=prefilter)


def controller_key(params: ParameterRegistry) -> tuple[str, bool, OuterGains]:
    """(inner-loop kind, pre-filter on, outer gains) the parameters ask for now."""
    kind = "lmi" if params.get_int("QP_CTRL") == 0 else "ekf_lqr"
    if params.get_int("QP_GAINS") == 1:
        gains = OuterGains(params["QP_VEL_P"], params["QP_POS_P"], params["QP_POS_I"])
    else:
        gains = PAPER_GAINS[f"{kind}_surveillance"]
    return kind, bool(params.get_int("QP_PREFILTER")), gains


class ControllerAssembly:
    """Builds and keeps the flight controller the parameters ask for.

    Parameters
    ----------
    params : ParameterRegistry
    quad : QuadrotorParams
        Mass [kg] and gravity [m/s^2]: the minimum thrust is MPC_THR_MIN times hover thrust.
    inner_loop_factory : callable
        ``factory(kind, prefilter) -> InnerLoop``; kind is "lmi" or "ekf_lqr".

    Attributes
    ----------
    fc : FlightController or None
        The last controller built (None until one could be).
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

    def try_build(self) -> bool:
        """Build the controller if the parameters changed; False (and `error` set) if it cannot."""
        key = controller_key(self.params)
        if self.fc is not None and self._key == key:
            return True
        kind, prefilter, gains = key
        try:
            inner = self.inner_loop_factory(kind, prefilter)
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
        self.fc = FlightController(inner, gains, min_thrust=self.params["MPC_THR_MIN"] * hover)
        self._key = key
        self.error = ""
        return True
