"""Controller assembly: the flight controller the parameters ask for, checked before flight (pure).

The parameters choose the inner loop (QP_CTRL: LMI or EKF-LQR, QP_PREFILTER), its tuning
(QP_TUNING) and the outer gains: QP_VEL_P, MPC_XY_P, MPC_Z_P, QP_POS_I (k_p1, the horizontal and
the vertical k_p2, k_i2; defaults the vehicle's gains), except under QP_TUNING 0 with QP_GAINS 0,
which flies the paper's published gains of the controller.

Outer gains in flight, as PX4 applies MPC_XY_P and MPC_Z_P at its parameter update: a change of
one of the four parameters is asked of the cascade check first (`ControllerAssembly.gain_refusal`,
a rule of the registry): a set that makes the linearised cascade with the built inner loop
unstable is refused with the check's reason (a set of a gain that does not fly, QP_TUNING 0 with
QP_GAINS 0, is refused by every registry: `autopilot.parameters.outer_gains_fly`); an accepted
one goes into the flying controller at once (`FlightController.retune`, bumpless in the
integral). Inner-loop choices (QP_CTRL, QP_PREFILTER, QP_TUNING, QP_GAINS) act when
arming, where the whole cascade is checked again.

QP_TUNING 0 is the paper's: the LMI design `autopilot.control.lmi_design.FLIGHT_SPEC`, the EKF's q_d
`autopilot.control.ekf_lqr.DEFAULT_Q_D`, the paper's surveillance gains of each controller, as the
paper's scenarios fly. QP_TUNING 1, the vehicle's default, is a deviation from the paper
(which has no transport delay) for a vehicle whose commands reach the motors late:
`autopilot.control.lmi_design.VEHICLE_SPEC` and `autopilot.control.ekf_lqr.VEHICLE_Q_D` with slower fault
estimates, and `autopilot.control.outer_loop.VEHICLE_GAINS`. Delay margins in hover
(`autopilot.control.cascade.delay_margin`, tests/autopilot/control/test_delay_margin.py): LMI 18 -> 25 ms, EKF-LQR
12 -> 25 ms. The price is a slower rejection of a torque fault (module text of the test: the
paper's full fault in hover peaks at 39 deg instead of 32 (LMI), 90 instead of 19 (EKF-LQR)).
QP_TUNING 2 (not the default) flies both inner loops with the delay in their model
(`autopilot.control.predictor_loop.PredictorStateFeedback`, docs/delay_design.md sec. 5: 30 ms,
the paper's fault at 29 deg; `autopilot.control.ekf_predictor.EkfLqrPredictor`, sec. 6: 30 ms,
64 deg) with the vehicle's outer gains. QP_TUNING 3 (not the default) is QP_TUNING 2 with faster
fault estimates, made for the vehicle's filtered angles (QP_ATT_SRC 1, docs/fault_tilt.md: LMI
24.1 deg, EKF-LQR 24.8 deg at the paper's fault, 30 ms flown and certified over the pi rate box with the filter).

The assembly builds that :class:`~autopilot.control.flight_controller.FlightController` when the choice
changed and keeps the reason when it cannot (the pre-arm report shows it).

Gains for the measured angles (issue 22; docs/fault_tilt.md sec. 2): QP_TUNING 3's EKF-LQR is made
for the filtered angles of QP_ATT_SRC 1 (R 6.22e-7 rad^2 and a stiff LQR: on the measured angles,
0.34 deg of white noise, its torques are noisy by N m, 3.7 N m RMS even with the paper's R in its
EKF, the rotors saturate and the vehicle climbs away). When the vehicle declares its gyro failed
the filter stops and the measured angles are flown, so the assembly builds, with that loop, the
EKF-LQR of MEASURED_ANGLES_TUNING (QP_TUNING 1's, which the default vehicle flies on the measured
angles; its cascade checked with the same outer gains) and `fly_measured_angles` switches the
flying controller to it between two steps, the estimate taken over
(`autopilot.control.ekf_lqr.EkfLqr.seed_from`), and back once the gyro is filtered again (after
its probation, GYRO_PROBATION_S). Arming and an outer gain change are then checked with both
loops' cascades (QP_VEL_P 30 keeps QP_TUNING 3's EKF-LQR stable, not QP_TUNING 1's: refused).
"""
from __future__ import annotations

import math

import numpy as np

from autopilot import parameters as P
from autopilot.control.cascade import check_cascade
from autopilot.control.flight_controller import FlightController
from autopilot.control.outer_loop import PAPER_GAINS, OuterGains
from autopilot.parameters import ParameterRegistry
from quadwire.airframe import QuadrotorParams
from quadwire.signals import COMMAND_FIELDS, SENSOR_FIELDS, SETPOINT_FIELDS

__all__ = ["FILTERED_GAINS", "LMI_FILTERED_GAINS", "LMI_MEASURED_GAINS", "MEASURED_ANGLES_TUNING", "MEASURED_GAINS",
           "ControllerAssembly", "controller_key",
           "default_inner_loop_factory", "gains_from_parameters", "parameter_gains"]

def _load_kernel(inner) -> None:
    """Run the compiled step of `inner` (`InnerLoop.cascade_kernel`) once on copies of its arrays:
    numba loads it now, at the build, not at the first step in the air (`FlightController.step`
    calls it only while flying; QP_TUNING 3's predictor kernel loaded there cost a split vehicle's
    take-off 20-40 ms of one boundary: the fused loops compile it in, the split host does not)."""
    step, args = inner.cascade_kernel()
    if not all(isinstance(a, np.ndarray) for a in args):
        return  # a Python step on the loop itself (`python_inner_step`): nothing to load, its state not touched
    step(np.zeros(len(SENSOR_FIELDS)), np.zeros(len(SETPOINT_FIELDS)), np.zeros(len(COMMAND_FIELDS)),
         *(a.copy() for a in args))


MEASURED_ANGLES_TUNING = {("ekf_lqr", 3): 1, ("lmi", 3): 1}
"""(inner-loop kind, QP_TUNING) -> the QP_TUNING whose loop of that kind flies while the vehicle
flies the measured angles (a failed gyro, `ControllerAssembly.fly_measured_angles`): QP_TUNING 3's
loops are made for the filtered angles. Its EKF-LQR climbs away on the measured ones; its LMI loop
flies them, but noisily: 0.69 N m RMS of roll torque against QP_TUNING 1's 0.43 (a gyro OFF in a
10 m hover, seed 0), which the rotors' saturation rectifies into thrust, so PX4's blind descent
(thrust m (g - 0.3 m/s^2)) realised 4.85-4.88 N of its 4.755 (hover 4.905) and took 19.3 s to the
ground instead of the default vehicle's 10.1 s (issue 22). The other tunings are made for them."""

MEASURED_GAINS = "EKF-LQR: measured angles, QP_TUNING 1 gains"
"""What the vehicle says (WARNING) when its EKF-LQR switches to the measured angles' gains."""
FILTERED_GAINS = "EKF-LQR: filtered angles, QP_TUNING 3 gains"
"""What it says when it switches back (the gyro filtered again)."""
LMI_MEASURED_GAINS = "LMI: measured angles, QP_TUNING 1 gains"
"""MEASURED_GAINS for the LMI loop."""
LMI_FILTERED_GAINS = "LMI: filtered angles, QP_TUNING 3 gains"
"""FILTERED_GAINS for the LMI loop."""
_SAID = {"ekf_lqr": (MEASURED_GAINS, FILTERED_GAINS), "lmi": (LMI_MEASURED_GAINS, LMI_FILTERED_GAINS)}


def default_inner_loop_factory(kind: str, prefilter: bool, tuning: int = 0):
    """An inner loop by name and tuning (QP_TUNING: 0 the paper's, 1 the vehicle's, 2 the loops
    with the delay in their model, 3 those with faster fault estimates), without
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
        if tuning == 3:
            from autopilot.control.delay_design import tuning3_delay_design
            return tuning3_delay_design().inner_loop(prefilter)
    if kind == "ekf_lqr" and tuning == 2:
        from autopilot.control.ekf_predictor import tuning2_ekf_lqr
        return tuning2_ekf_lqr(prefilter, omega_d_source="acting")
    if kind == "ekf_lqr" and tuning == 3:
        from autopilot.control.ekf_predictor import tuning3_ekf_lqr
        return tuning3_ekf_lqr(prefilter, omega_d_source="acting")
    if kind == "ekf_lqr" and tuning == 1:
        from autopilot.control.ekf_lqr import VEHICLE_Q_D, VEHICLE_Q_D_PSI
        return make_inner_loop(kind, prefilter=prefilter, q_d=VEHICLE_Q_D, q_d_psi=VEHICLE_Q_D_PSI)
    return make_inner_loop(kind, prefilter=prefilter)


def _lean_hold(kind: str, tuning: int):
    """The certified dwell of QP_TUNING 3's lean modes (`autopilot.control.dwell`); None for the
    other tunings (QP_TUNING 2's lean mode has no certificate)."""
    if tuning != 3:
        return None
    from autopilot.control import dwell
    return dwell.LeanHold(dwell.LMI_DWELL_STEPS if kind == "lmi" else dwell.EKF_DWELL_STEPS)


OUTER_GAIN_PARAMS = (P.QP_VEL_P, P.MPC_XY_P, P.MPC_Z_P, P.QP_POS_I)
"""The outer gains' parameters: k_p1, k_p2 of x and y, k_p2 of z, k_i2."""


gains_from_parameters = P.outer_gains_fly
"""Whether the outer gains flown are the parameters' (not QP_TUNING 0's paper set with
QP_GAINS 0; a set of them is then refused by every registry); `value_of(name)` gives a value."""


def parameter_gains(value_of) -> OuterGains:
    """The outer gains QP_VEL_P, MPC_XY_P, MPC_Z_P, QP_POS_I say."""
    return OuterGains(value_of(P.QP_VEL_P), value_of(P.MPC_XY_P), value_of(P.QP_POS_I), value_of(P.MPC_Z_P))


def controller_key(params: ParameterRegistry, value_of=None) -> tuple[str, bool, OuterGains, int]:
    """(inner-loop kind, pre-filter on, outer gains, tuning) the parameters ask for now
    (`value_of(name)`, default ``params.get``: the values to judge, a change's with it)."""
    value_of = value_of or params.get
    kind = "lmi" if int(value_of(P.QP_CTRL)) == 0 else "ekf_lqr"
    tuning = int(value_of(P.QP_TUNING))
    if gains_from_parameters(value_of):
        gains = parameter_gains(value_of)   # defaults: VEHICLE_GAINS (either controller), to the bit
    else:
        gains = PAPER_GAINS[f"{kind}_surveillance"]
    return kind, bool(int(value_of(P.QP_PREFILTER))), gains, tuning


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
        self._linear = None
        """The built inner loop's linear form and K (the cascade check of a gain change)."""
        self._gains_are_parameters = False
        """Whether the built controller flies the gain parameters (not the paper's set)."""
        self._primary = None
        """The inner loop the parameters ask for (the one the controller was built with)."""
        self._lean_hold = None
        """QP_TUNING 3's dwell of the lean mode (`dwell.LeanHold`), None for other loops."""
        self._measured = None
        """(inner loop, (linear form, K)) of MEASURED_ANGLES_TUNING for the built controller, or None."""
        self.measured_angles = False
        """The controller flies the measured angles' inner loop (`fly_measured_angles`)."""
        self.rotor_limit = math.inf
        params.add_rule(OUTER_GAIN_PARAMS, self.gain_refusal)
        params.on_change(self._param_changed)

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
        linear = (inner.linearization(), inner.K)
        report = check_cascade(*linear, gains)
        if not report.stable:
            # STATUSTEXT holds 50 characters: the short reason goes first.
            self.error = f"{kind} cascade unstable: retune QP gains ({report.describe()})"
            return False
        hover = self.quad.m * self.quad.g
        _load_kernel(inner)
        measured = self._measured_loop(kind, prefilter, tuning, rotor_limit, gains)
        if isinstance(measured, str):
            self.error = measured
            return False
        self.fc = FlightController(inner, gains, min_thrust=self.params[P.MPC_THR_MIN] * hover)
        self._key = key
        self._linear = linear
        self._primary, self._measured, self.measured_angles = inner, measured, False
        self._lean_hold = _lean_hold(kind, tuning)
        self._gains_are_parameters = gains_from_parameters(self.params.get)
        self.error = ""
        return True

    # -- the measured angles' inner loop (a failed gyro) ---------------------------------------------
    def _measured_loop(self, kind: str, prefilter: bool, tuning: int, rotor_limit: float, gains):
        """(inner loop, (linear form, K)) of MEASURED_ANGLES_TUNING for (kind, tuning), built and
        its kernel run once on copies of its arrays (no compilation in flight); None without one;
        the reason (str) when its cascade with `gains` is unstable."""
        alt = MEASURED_ANGLES_TUNING.get((kind, tuning))
        if alt is None:
            return None
        inner = self.inner_loop_factory(kind, prefilter, alt)
        if not hasattr(inner, "seed_from"):
            return None     # a factory's loop that cannot take an estimate over (measurements)
        if rotor_limit < math.inf:
            inner.set_rotor_limits(self.quad, rotor_limit)
        linear = (inner.linearization(), inner.K)
        report = check_cascade(*linear, gains)
        if not report.stable:
            return f"{kind} cascade unstable: retune QP gains (measured angles: {report.describe()})"
        _load_kernel(inner)
        return inner, linear

    def fly_measured_angles(self, measured: bool) -> str:
        """At a boundary (`Vehicle.poll`, after `AttitudeSource.gyro_health`, so at the same step
        in one process and split) and at arming: whether the inner loop flies the measured angles
        (`AttitudeSource.measured`: the gyro declared failed, or none). A controller built with
        a loop for them (MEASURED_ANGLES_TUNING) switches to it, or back to the parameters' loop,
        when that changes: the new loop takes the running estimate over (`EkfLqr.seed_from`:
        angles, rates, faults; its own steady-state covariance), so the next step's torque is
        what its law asks of that estimate. Returns what to say (MEASURED_GAINS, FILTERED_GAINS),
        '' when nothing switched."""
        if self.fc is None or self._measured is None or measured == self.measured_angles:
            return ""
        new = self._measured[0] if measured else self._primary
        new.seed_from(self.fc.inner)
        self.fc.inner = new
        self.measured_angles = measured
        said = _SAID.get(self._key[0], (MEASURED_GAINS, FILTERED_GAINS))
        return said[0] if measured else said[1]

    def fly_leaning(self, leaning: bool, t: float | None = None) -> None:
        """At a boundary, after `fly_measured_angles`: whether the attitude filter leans on the
        measured angles (`AttitudeSource.leaning`: a gyro judged noisy). The parameters' loop, if
        it has a lean mode (QP_TUNING 2 and 3's delay-line loops: `set_leaning`, a yaw-softened law,
        and for the EKF-LQR a held yaw fault estimate), flies it meanwhile; not the measured
        angles' loop (a failed gyro is not filtered). QP_TUNING 3's modes, once switched, are held
        for their certified dwell (`dwell.LMI_DWELL_STEPS`, `EKF_DWELL_STEPS`: the switching is
        then stable, `autopilot.control.dwell`) counted in steps of simulation time `t` [s]
        (None, at arming: no switch counted); the measured angles' loop flying, the primary is
        set back at once (it is reseeded when it flies again)."""
        lean = getattr(self._primary, "set_leaning", None)
        if self.fc is None or lean is None:
            return
        want = leaning and not self.measured_angles
        hold = self._lean_hold
        if self.measured_angles or t is None or hold is None:
            if hold is not None and want != self._primary.leaning:
                hold.reset()
            lean(want)
            return
        lean(hold(want, self._primary.leaning, int(round(t / self.fc.Ts))))

    # -- outer gains in flight ----------------------------------------------------------------------
    def _built_for(self, key) -> bool:
        """Whether the built controller's inner loop is the one `key` asks for."""
        if self.fc is None or self._key is None:
            return False
        kind, prefilter, _gains, tuning, rotor_limit = self._key
        return (key[0], key[1], key[3], self.rotor_limit) == (kind, prefilter, tuning, rotor_limit)

    def gain_refusal(self, value_of) -> str:
        """Why a change of an outer gain parameter is refused ('' : accepted): `value_of(name)`
        gives the values with the change. Refused: a set with which the linearised cascade of the
        built inner loop is unstable (`autopilot.control.cascade.check_cascade`, each axis with
        its gains) while the set in force is stable. Without a built controller for the inner
        loop the parameters ask for, the check waits for arming (`try_build`)."""
        if not gains_from_parameters(value_of):
            return ""     # refused by the registry's own rule (`autopilot.parameters.outer_gains_fly`)
        key = controller_key(self.params, value_of)
        if not self._built_for(key):
            return ""
        linears = [self._linear] + ([] if self._measured is None else [self._measured[1]])
        report = next((r for r in (check_cascade(*lin, key[2]) for lin in linears) if not r.stable), None)
        if report is None or not all(check_cascade(*lin, controller_key(self.params)[2]).stable for lin in linears):
            return ""
        g = key[2]
        return (f"cascade unstable with k_p1 {g.k_p1:g}, k_p2 xy {g.k_p2:g} z {g.k_p2_z:g}, k_i2 {g.k_i2:g} "
                f"({report.describe()})")

    def _param_changed(self, name: str, value: float) -> None:
        """An accepted outer gain goes into the built controller now (flying or not), the
        integral kept (`FlightController.retune`); into one built with the paper's set (QP_GAINS
        1 set since), at the next arming."""
        if name not in OUTER_GAIN_PARAMS:
            return
        key = controller_key(self.params)
        if self._built_for(key) and self._gains_are_parameters and gains_from_parameters(self.params.get):
            self.fc.retune(key[2])
            self._key = key + (self.rotor_limit,)
