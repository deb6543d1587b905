"""The cascade of Figure 2 as one pure object: planner -> PI position -> P velocity ->
set-point conversion (10) -> inner loop (7) at 1 kHz.

`FlightController.step(sample)` takes the sensor sample of step k and returns the actuator
command that answers it. It owns no clock and no transport: the in-process runner and the
flight-controller process call the same object, so both fly the same trajectory to the bit.
"""
from __future__ import annotations

import math
import pickle

import numba
import numpy as np

from autopilot.control.inner_loop import InnerLoop, ObserverStateFeedback, observer_inner_step
from autopilot.control.outer_loop import (
    FOLLOW_ATTITUDE,
    FOLLOW_HOLD,
    FOLLOW_TABLE,
    MIN_VERTICAL_ACCEL,
    YAW_AS_GIVEN,
    YAW_HEADING,
    YAW_RATE,
    OuterGains,
    new_outer_state,
    outer_step,
)
from autopilot.frames import wrap_pi
from quadwire.airframe import TABLE2, QuadrotorParams
from quadwire.compiled import _typeof, entry_point
from quadwire.signals import COMMAND_FIELDS, SETPOINT_FIELDS  # noqa: F401  (SETPOINT_FIELDS: the log row's)


def reference_table(trajectory, t0: float, t_end: float, T_o: float) -> np.ndarray:
    """A trajectory's position [m] on the outer-loop grid t0 + j T_o up to t_end, one row a
    step; `outer_step` holds the last row after it.

    Sampling a planner at 100 Hz inside the loop would cost more than the loop itself, so
    the reference is tabulated once when a trajectory is set; and since `gcs paper` and the
    tuner build hundreds of controllers for a handful of trajectories, the last few tables
    are kept by the trajectory's pickled bytes and the grid (`_TABLES`; a fresh copy each call).
    """
    n = max(1, int(math.ceil((t_end - t0) / T_o - 1e-9)) + 1)
    key = None
    if n <= _TABLE_ROWS_KEPT:
        try:
            key = (pickle.dumps(trajectory), float(t0), float(T_o), n)
        except (pickle.PicklingError, TypeError, AttributeError):  # a planner that does not pickle: no cache
            key = None
    table = _TABLES.pop(key, None)
    if table is None:
        t = t0 + T_o * np.arange(n)
        P = trajectory.positions(t) if hasattr(trajectory, "positions") else trajectory.sample_grid(t)[0]
        table = np.ascontiguousarray(P, dtype=float).reshape(n, 3)
    if key is not None:
        _TABLES[key] = table  # the newest last
    while len(_TABLES) > 8:
        del _TABLES[next(iter(_TABLES))]
    return table.copy()


_TABLES: dict = {}
_TABLE_ROWS_KEPT = 100_000
"""Longest table `reference_table` keeps (1,000 s at 100 Hz, 2.4 MB; a vehicle's long mission is not kept)."""


def cascade_step(k, outer_every, sample, outer_mem, table, command, setpoints, inner_step, inner_args):
    """Step k of the cascade of Figure 2, the one statement of its order: on every
    `outer_every`-th step (k = 0 first) the outer loops, eqs. (12), (11), (10) (`outer_step`:
    reference, position PI, velocity P, set-point conversion, writing F~_t into command[0] and
    the angle set-points into setpoints[0:3]); then, every step, the inner loop (7).

    Written once and run two ways: as this Python function by `FlightController.step` (with
    the inner loop's `InnerLoop.cascade_kernel`, a compiled step for both the LMI loop and the
    EKF-LQR, `python_inner_step` otherwise), and compiled (`_cascade_step_compiled`) inside
    `observer_cascade_step`, the controller shell's path.

    Parameters
    ----------
    k : int
        Step index since the last reset.
    outer_every : int
        Inner steps per outer step.
    sample : ndarray
        Sensor sample of step k (layout `quadwire.signals.SENSOR_FIELDS`).
    outer_mem, table : ndarray
        `outer_step`'s state (one `autopilot.control.outer_loop.OUTER_STATE` record) and reference table.
    command : ndarray (4,)
        Written with (F_t [N], tau_phi, tau_theta, tau_psi [N m]).
    setpoints : ndarray (9,)
        SETPOINT_FIELDS, written by the outer loops.
    inner_step, inner_args : callable, object
        `InnerLoop.cascade_kernel()`: ``inner_step(sample, setpoints, command, *inner_args)`` is
        one step of the inner loop, reading the angle set-points setpoints[0:3] and the thrust
        command[0], writing the torques command[1:4] (`autopilot.control.inner_loop.python_inner_step`).
    """
    if k % outer_every == 0:
        outer_step(sample, outer_mem, table, command, setpoints)
    inner_step(sample, setpoints, command, *inner_args)


_cascade_step_compiled = numba.njit(cache=True, inline="always")(cascade_step)
"""`cascade_step` compiled, for compiled inner steps. Inlined into its caller at numba's IR level,
so the inner step is bound when the caller compiles: a dispatcher passed as a run-time value would
make the caller uncachable (numba stores it as a pointer to the Python object)."""


@numba.njit(cache=True)
def observer_cascade_step(k, outer_every, sample, outer_mem, table, command, setpoints, z, obs, law, work):
    """Step k of the cascade whose inner loop is the observer-based feedback (6)-(7), as
    compiled code: `cascade_step` (its one order) with `observer_inner_step` as the inner step,
    the kernels `FlightController.step` calls for this loop, so the same command to the bit. For
    compiled callers (the controller shell's answer cycle); the arrays are
    `FlightController.compiled_step_arrays()` (work: one `autopilot.control.inner_loop.INNER_WORK`
    record, with the clock and rotors of the missed-step and rotor-limit predictions). numba's on-disk cache
    of this function checks only this file: a change of `autopilot.control.inner_loop`'s kernels needs a
    change here (or a cleared __pycache__) to be compiled in."""
    _cascade_step_compiled(k, outer_every, sample, outer_mem, table, command, setpoints,
                           observer_inner_step, (z, obs, law, work))


class FlightController:
    """Outer loops every `outer_every` steps, inner loop every step.

    Parameters
    ----------
    inner : InnerLoop
        The attitude loop (LMI observer-based feedback or EKF-LQR).
    gains : OuterGains
        k_p1, k_p2 (k_p2_z on z), k_i2 of eqs. (11) and (12).
    trajectory : object, optional
        Planner with `sample_grid(times) -> (P, V, A)` and `t_end` [s]; without one the
        vehicle holds the origin.
    params : QuadrotorParams
        m and g for eq. (10).
    Ts : float
        Inner-loop step [s].
    outer_every : int
        Inner steps per outer step (T_o = outer_every Ts = 10 ms in the paper).
    min_thrust : float, optional
        Floor of the thrust command [N] (PX4's MPC_THR_MIN): with rotors, a thrust near zero
        leaves no torque authority. Default: the paper's loop, floored only at 0.1 m/s^2.
    """

    def __init__(self, inner: InnerLoop, gains: OuterGains, trajectory=None,
                 params: QuadrotorParams = TABLE2, Ts: float = 1e-3, outer_every: int = 10,
                 min_thrust: float | None = None):
        self.params = params
        self._min_accel = MIN_VERTICAL_ACCEL if min_thrust is None else min_thrust / params.m
        self.Ts = Ts
        self.outer_every = outer_every
        self.T_o = outer_every * Ts
        self.command = np.zeros(len(COMMAND_FIELDS))
        self.setpoints = np.zeros(len(SETPOINT_FIELDS))
        self.k = 0
        """Steps taken; the outer loops run on every `outer_every`-th (k = 0 first)."""
        self._outer_mem = new_outer_state(self.T_o, params.m, params.g, self._min_accel)
        """Gains, constants, reference mode and PI state of `outer_step` (one OUTER_STATE record;
        no limits: the paper's loop)."""
        self._o = self._outer_mem[0]
        """Its record (a view: o["k_p1"] reads and writes the kernels' array)."""
        self._pi = self._o["pi"]
        self._ground, self._follow = self._outer_mem["ground"], self._outer_mem["follow"]
        """Fields read at every boundary, as views of the record (~5x cheaper than self._o's field)."""
        self._table = np.zeros((1, 3))
        self.inner = inner
        self.set_gains(gains)
        if trajectory is not None:
            self.set_trajectory(trajectory, 0.0)

    def bind_command(self, out: np.ndarray) -> None:
        """Write the command into `out` (4 float64, e.g. a view of an outgoing message) from
        now on: `command` and what `step` returns become that array."""
        if out.shape != self.command.shape or out.dtype != np.float64:
            raise ValueError(f"the command buffer must be {len(self.command)} float64")
        out[:] = self.command
        self.command = out

    @property
    def inner(self) -> InnerLoop:
        """The attitude loop; setting it selects how `step` runs it (compiled or not)."""
        return self._inner

    @inner.setter
    def inner(self, inner: InnerLoop) -> None:
        self._inner = inner
        self._inner_step, self._inner_args = inner.cascade_kernel()
        self._inner_call = self._inner_step
        self._inner_for = self._command_for = self._inner_types = None   # `step` binds anew (`_bind_inner`)
        # psi~_d of x_d so that the yaw axis settles on psi_d and follows its rate: the yaw row
        # of (7) is then K_psi (psi_d - psi^) + K_psidot (psi_dot_d - psi_dot^) (K is per-axis).
        K, M = inner.K, getattr(inner, "M", np.eye(3))
        self._o["yaw_kp"] = K[2, 4] / M[2, 2]
        self._o["yaw_kd"] = K[2, 5] / M[2, 2]

    def compiled_step_arrays(self) -> tuple[np.ndarray, ...] | None:
        """(outer_mem, table, setpoints, z, obs, law, work): the arrays `observer_cascade_step`
        steps after (k, outer_every, sample, ..., command), or None if the inner loop has no
        compiled step. The caller advances `k`. Valid until `set_trajectory` (a new table)."""
        if not isinstance(self._inner, ObserverStateFeedback):
            return None
        return (self._outer_mem, self._table, self.setpoints) + self._inner.kernel_arrays()

    def cascade_arrays(self) -> tuple:
        """(inner_step, inner_args, outer_mem, table): what `cascade_step` steps, for compiled
        callers that run many steps in one call (`gcs_tools.flight_loop`). The caller advances
        `k`. Valid until `set_trajectory` (a new table) or a new inner loop."""
        return self._inner_step, self._inner_args, self._outer_mem, self._table

    def set_limits(self, tilt_max: float = math.inf, thrust_max: float = math.inf,
                   angle_rate_max: float = math.inf) -> None:
        """Limits the paper omits (`autopilot.control.outer_loop.outer_step`): tilt set-point [rad],
        thrust [N], angle set-point rate [rad/s], with clamping anti-windup of the PI integral;
        inf (the default) disables each."""
        o = self._o
        o["tilt_max"], o["thrust_max"], o["angle_rate"] = tilt_max, thrust_max, angle_rate_max

    def set_tilt_max(self, tilt_max: float) -> None:
        """The tilt set-point limit alone [rad] (`set_limits`), e.g. the take-off ramp's."""
        self._o["tilt_max"] = tilt_max

    # -- heading (psi_d, an input of the cascade; the paper's flights hold 0) ------------------
    def start_heading(self, psi: float, rate_max: float, acc_max: float) -> None:
        """Command the heading from now on, starting at the measured psi [rad] (continuous, the
        plant's branch) and at rest, with the reference's rate and acceleration limits [rad/s,
        rad/s^2]; the inner loop's yaw estimate starts there too (an estimate at 0 with the
        vehicle at psi would kick the yaw torque at take-off)."""
        o = self._o
        o["psi_sp"] = o["psi_ref"] = psi
        o["psi_rate"] = 0.0
        o["yaw_mode"] = YAW_HEADING
        self.set_yaw_limits(rate_max, acc_max)
        self._seed_psi(psi)

    def _seed_psi(self, psi: float) -> None:
        """Set the inner loop's yaw estimate psi^ [rad] (after a reset of its estimator)."""
        inner = self._inner
        if isinstance(inner, ObserverStateFeedback):
            inner.kernel_arrays()[0][4] = psi
        elif hasattr(inner, "seed_yaw"):  # PredictorStateFeedback (docs/delay_design.md sec. 5)
            inner.seed_yaw(psi)
        elif hasattr(inner, "ekf"):  # EkfLqr: its prior z^ (a view of the kernel's buffer)
            inner.ekf.x[4, 0] = psi

    def set_yaw_limits(self, rate_max: float, acc_max: float) -> None:
        """Largest rate [rad/s] and acceleration [rad/s^2] of the heading reference."""
        self._o["yaw_rate_max"], self._o["yaw_acc_max"] = rate_max, acc_max

    def set_heading(self, psi: float, direction: int = 0) -> float:
        """Turn to the heading psi [rad] (any branch): direction 0 the shortest way, +1
        counter-clockwise (psi increasing), -1 clockwise. Returns the target on the
        reference's branch [rad]."""
        ref = float(self._o["psi_ref"])
        delta = wrap_pi(psi - ref)
        if direction > 0 and delta < 0.0:
            delta += 2.0 * math.pi
        elif direction < 0 and delta > 0.0:
            delta -= 2.0 * math.pi
        self.turn_to(ref + delta)
        return ref + delta

    def turn_to(self, psi: float) -> None:
        """Turn to psi [rad] exactly as given (continuous: psi - heading may exceed pi)."""
        self._o["psi_sp"] = psi
        self._o["yaw_mode"] = YAW_HEADING

    def set_yaw_rate(self, rate: float) -> None:
        """Turn at `rate` [rad/s] (counter-clockwise positive, within the limits); 0 stops
        smoothly and keeps the heading reached."""
        self._o["psi_sp"] = rate
        self._o["yaw_mode"] = YAW_RATE

    @property
    def heading(self) -> float:
        """The heading reference psi_d [rad] (continuous)."""
        return float(self._o["psi_ref"])

    @property
    def heading_rate(self) -> float:
        """Its rate [rad/s]."""
        return float(self._o["psi_rate"])

    @property
    def heading_target(self) -> float | None:
        """The heading being turned to [rad] (continuous), None while a yaw rate is flown."""
        o = self._o
        return None if o["yaw_mode"] == YAW_RATE else float(o["psi_sp"])

    @property
    def saturated(self) -> float:
        """What the last outer step limited: 0 nothing, +1 the angle set-points, +2 the thrust."""
        return float(self._o["saturated"])

    def set_gains(self, gains: OuterGains) -> None:
        """Replace the outer gains; the position integrator starts from zero."""
        self._write_gains(gains)
        self._pi[:] = 0.0

    def retune(self, gains: OuterGains) -> None:
        """Replace the outer gains in flight (PX4 applies MPC_XY_P and the other gains at its next
        parameter update), bumpless in the integral: the integral I of eq. (12) is scaled by
        k_i2 / k_i2' so that its share k_i2 I of the velocity set-point stays (0 when either
        gain is 0: an integral that did not act, or will not, starts again from zero). The P
        terms act at once on the present error, as in PX4."""
        old, new = self.gains.k_i2, gains.k_i2
        integral = self._pi[0:3]
        if old != new:
            if old == 0.0 or new == 0.0:
                integral[:] = 0.0
            else:
                integral *= old / new
        self._write_gains(gains)

    def _write_gains(self, gains: OuterGains) -> None:
        self.gains = gains
        o = self._o
        o["k_p1"], o["k_p2"], o["k_i2"], o["k_p2_z"] = gains.k_p1, gains.k_p2, gains.k_i2, gains.k_p2_z

    def set_trajectory(self, trajectory, t_now: float) -> None:
        """Follow `trajectory` from time t_now [s] on (tabulated on the outer grid)."""
        t_end = max(float(trajectory.t_end), t_now)
        self._table = reference_table(trajectory, t_now, t_end, self.T_o)
        self._o["t0"] = t_now
        self._o["follow"] = FOLLOW_TABLE

    def hold(self, position) -> None:
        """Drop the trajectory and hold a position [m]."""
        self._o["hold"] = [float(c) for c in position]
        self._o["follow"] = FOLLOW_HOLD

    def set_attitude(self, phi_d: float, theta_d: float, thrust: float) -> None:
        """Fly an attitude target: roll and pitch set-points [rad] (core frame) and the thrust
        [N] as given (offboard's SET_ATTITUDE_TARGET), within the tilt, angle-rate and thrust
        limits (`set_limits`); the heading stays the heading reference's (`turn_to`,
        `set_yaw_rate`). `set_trajectory` or `hold` returns to the position loops."""
        o = self._o
        o["att"] = phi_d, theta_d, thrust
        if o["follow"] != FOLLOW_ATTITUDE:
            self._pi[:] = 0.0   # the position loops resume from rest after the attitude target
        o["follow"] = FOLLOW_ATTITUDE

    @property
    def attitude_target(self) -> tuple[float, float, float] | None:
        """(phi_d, theta_d [rad], thrust [N]) of the attitude target flown, None without one."""
        return tuple(float(v) for v in self._o["att"]) if self._follow[0] == FOLLOW_ATTITUDE else None

    @property
    def ground_contact(self) -> bool:
        """The flying vehicle touches the ground (from the land detector's ground-contact condition
        on, `autopilot.vehicle.landing`):
        the outer loops command level angles at the thrust floor and hold their integral at
        zero (`outer_step`, PX4's mc_pos_control on ground contact) until it is cleared."""
        return bool(self._ground[0])

    @ground_contact.setter
    def ground_contact(self, contact: bool) -> None:
        self._ground[0] = bool(contact)

    def reset_integrators(self) -> None:
        """Restart the inner loop's estimator (fault estimate included) and the PI integral.

        For ground contact: the ground's reaction torque looks like an actuator fault, and an
        estimator integrating it winds up and tips the vehicle over as it leaves or touches
        the ground. PX4 resets its integrators while landed for the same reason. The yaw estimate
        is kept (psi is where the vehicle points, not a wound-up integral: zeroing it would kick
        the yaw).
        """
        psi = float(self.inner.estimate[4])
        self.inner.reset()
        self._seed_psi(psi)
        self._pi[:] = 0.0

    def hold_before_liftoff(self) -> None:
        """Zero the inner loop's fault estimate and the PI integral (the attitude and rate
        estimates kept): the vehicle on the ground before lift-off, where the ground's reaction
        to the torques commanded would integrate as a fault (`autopilot.vehicle.landing`). Not
        `reset_integrators`: restarting the whole estimate each boundary kicked the vehicle
        (up to 26 N m commanded in the first 0.4 s of a take-off; issue 23)."""
        self.inner.clear_faults()
        self._pi[:] = 0.0

    def reset(self) -> None:
        self.k = 0
        self.inner.reset()
        self._pi[:] = 0.0
        o = self._o
        o["yaw_mode"], o["psi_sp"], o["psi_ref"], o["psi_rate"], o["ground"] = YAW_AS_GIVEN, 0.0, 0.0, 0.0, False
        self.command[:] = 0.0
        self.setpoints[:] = 0.0

    def skip(self, n: int) -> None:
        """n samples were not answered before the next one (real time: the shell answered a
        newer sample, `autopilot.shells.fc_shell.FcShell._on_to_newest`, or jumped ahead): the
        step count advances by them, so that the outer loops keep to outer_every steps of the
        plant's time, not to as many answers (answering every other sample, they ran every 20 ms;
        skips falling on their steps, never). If an outer step was among the skipped ones, the
        count moves to it, so the next sample runs the outer loops at once (their grid then lags
        the plant's by up to outer_every - 1 steps). The inner loops predict through the gap from
        the samples' time (`autopilot.control.inner_loop.missed_steps`). n = 0: nothing (lockstep)."""
        if n <= 0:
            return
        every, k = self.outer_every, self.k + n
        if k // every > (self.k - 1) // every:  # an outer step among self.k .. k
            k -= k % every
        self.k = k

    def step(self, sample: np.ndarray) -> np.ndarray:
        """Command answering one sensor sample (layout `quadwire.signals.SENSOR_FIELDS`).

        Returns
        -------
        command : ndarray (4,)
            (F_t [N], tau_phi, tau_theta, tau_psi [N m]); the controller's own array,
            overwritten by the next step.
        """
        inner_call = self._inner_call
        if self._inner_for is not sample or self._command_for is not self.command:
            inner_call = self._bind_inner(sample)
        cascade_step(self.k, self.outer_every, sample, self._outer_mem, self._table, self.command, self.setpoints,
                     inner_call, self._inner_args)
        self.k += 1
        return self.command

    def _bind_inner(self, sample):
        """The inner step as `step` calls it: its compiled entry point for the types of `sample`,
        the set-points, the command and the inner loop's arrays (`quadwire.compiled.entry_point`:
        the same machine code, without numba's dispatcher typing every argument on every call,
        ~0.7 us a structured array, of which the EKF-LQR passes two), kept while `step` gets the
        same sample and command arrays (the vehicle's shells and `gcs_tools.simulate.Runner` reuse
        theirs), or others of the same types; the dispatcher itself for a sample that is no
        ndarray."""
        self._inner_for, self._command_for = sample, self.command
        if type(sample) is not np.ndarray:
            self._inner_types = None
            self._inner_call = self._inner_step
            return self._inner_call
        types = (_typeof(sample), _typeof(self.command))
        if types != self._inner_types:
            self._inner_types = types
            self._inner_call = entry_point(self._inner_step, sample, self.setpoints, self.command, *self._inner_args)
        return self._inner_call
