"""Land detection in every mode, PX4's three states: ground contact, maybe landed, landed (pure).

As PX4's MulticopterLandDetector, the vehicle in flight passes three states before it counts
as landed, each held for LNDMC_TRIG_TIME / 3 of simulation time after the one before:

1. *ground contact*: the thrust command is low, the vehicle does not move vertically (|v_z| <
   LNDMC_Z_VEL_MAX) nor horizontally (|v_xy| < LNDMC_XY_VEL_MAX), it is close to the ground
   (below GROUND_HEIGHT: the ground is flat at z = 0 here, PX4's distance-to-ground check) and
   a descent is commanded (the reference moves down or lies below the vehicle: PX4's
   "in descend"; a climb that has not lifted the vehicle yet is no landing);
2. *maybe landed*: ground contact and the thrust still low (the commander resets the
   integrators here so the ground's reaction is not integrated);
3. *landed*: maybe landed held; the commander then stops the motors and the auto-disarm
   timer (COM_DISARM_LAND) runs from it.

Any state drops at once when its condition fails (PX4's hysteresis holds only the rising
edge); while maybe landed the vertical-speed threshold is widened 2.5 times, as PX4 does. The
sample carries no body rates, so PX4's rotation check is not made. After a flight termination
(motors off, `update_unpowered`) the vehicle is on the ground once it lies low and still.
"""
from __future__ import annotations

from autopilot import parameters as P

__all__ = ["LandDetector", "Hysteresis", "GROUND_HEIGHT", "LOW_THRUST"]

GROUND_HEIGHT = 0.3
"""Height below which the vehicle may be on the ground [m]."""
GROUND_SPEED = 0.3
"""Speed below which an unpowered vehicle low down lies on the ground [m/s]."""
LOW_THRUST = 0.8
"""Thrust below this fraction of hover thrust may mean the ground carries the vehicle."""
MAYBE_WIDEN = 2.5
"""While maybe landed, the vertical-speed threshold is this many times LNDMC_Z_VEL_MAX (PX4)."""
TIME_EPS = 1e-9
"""Simulation times on a grid compare equal within this [s]."""
UNPOWERED_TIME = 0.3
"""Time an unpowered vehicle lies low and still before it counts as on the ground [s]."""


class Hysteresis:
    """A boolean that turns true only after its condition held for `delay` [s] (simulation
    time) and false at once, as PX4's systemlib::Hysteresis with a rising-edge delay."""

    def __init__(self):
        self.state = False
        self.since: float | None = None

    def update(self, t: float, condition: bool, delay: float) -> bool:
        if not condition:
            self.state, self.since = False, None
        elif not self.state:
            if self.since is None:
                self.since = t
            self.state = t - self.since >= delay - TIME_EPS
        return self.state

    def clear(self) -> None:
        self.state, self.since = False, None


class LandDetector:
    """PX4's land detector states from height, velocity, thrust and the commanded descent.

    Parameters
    ----------
    params : ParameterRegistry
        LNDMC_TRIG_TIME, LNDMC_Z_VEL_MAX, LNDMC_XY_VEL_MAX.

    Attributes
    ----------
    ground_contact, maybe_landed, landed : Hysteresis
        The three states (`state`) and when each one's condition began (`since`).
    t_landed : float or None
        When the last landing was detected [s] (the auto-disarm timer runs from it); None in
        the air and after arming or disarming.
    """

    def __init__(self, params):
        self.params = params
        self.ground_contact = Hysteresis()
        self.maybe_landed = Hysteresis()
        self.landed = Hysteresis()
        self.t_landed: float | None = None
        self._unpowered_since: float | None = None

    @property
    def since(self) -> float | None:
        """When the current "maybe landed" condition began [s] (None: not maybe landed)."""
        return self.maybe_landed.since

    def reset(self) -> None:
        """No state pending (the vehicle left the ground, or is not flown)."""
        for h in (self.ground_contact, self.maybe_landed, self.landed):
            h.clear()
        self._unpowered_since = None

    def liftoff(self) -> None:
        """The vehicle leaves the ground: forget the last landing."""
        self.reset()
        self.t_landed = None

    def update(self, t: float, z: float, velocity, thrust: float, hover_thrust: float,
               descending: bool) -> str:
        """One check in flight at simulation time t [s].

        Parameters
        ----------
        z : float
            Height above the ground [m].
        velocity : tuple of 3 float
            Measured velocity, core frame (z up) [m/s].
        thrust : float
            Commanded total thrust [N].
        hover_thrust : float
            Thrust that carries the vehicle, m g [N].
        descending : bool or callable
            A descent is commanded (PX4's in-descend); a callable returning it is asked only
            when the answer decides (below GROUND_HEIGHT, low thrust, still, not yet maybe
            landed): the vehicle's costs a trajectory evaluation.

        Returns
        -------
        str
            "" in the air, "ground_contact", "maybe_landed" or "landed": the highest state
            reached.
        """
        p = self.params
        vx, vy, vz = velocity
        dt = p[P.LNDMC_TRIG_TIME] / 3.0
        vz_max = p[P.LNDMC_Z_VEL_MAX] * (MAYBE_WIDEN if self.maybe_landed.state else 1.0)
        low_thrust = thrust < LOW_THRUST * hover_thrust
        still = abs(vz) < vz_max and vx * vx + vy * vy < p[P.LNDMC_XY_VEL_MAX] ** 2
        # PX4: a descent is needed to enter ground contact, not to stay in it once maybe landed.
        held = self.maybe_landed.state or self.landed.state
        candidate = z < GROUND_HEIGHT and low_thrust and still
        descent = held or (candidate and (descending() if callable(descending) else descending))
        contact = self.ground_contact.update(t, candidate and bool(descent), dt)
        maybe = self.maybe_landed.update(t, contact and low_thrust, dt)
        landed = self.landed.update(t, maybe, dt)
        return "landed" if landed else "maybe_landed" if maybe else "ground_contact" if contact else ""

    def update_at_rest(self, t: float, at_rest: bool) -> str:
        """After a flight termination, from the IMU alone: "landed" once it has said at rest
        (`SensorReadings.at_rest`: no free fall, no rotation) for UNPOWERED_TIME, else ""."""
        if not at_rest:
            self._unpowered_since = None
            return ""
        if self._unpowered_since is None:
            self._unpowered_since = t
        return "landed" if t - self._unpowered_since >= UNPOWERED_TIME else ""

    def update_unpowered(self, t: float, z: float, speed: float) -> str:
        """After a flight termination: "landed" once the vehicle has been below GROUND_HEIGHT
        [m] with a speed [m/s] below GROUND_SPEED for UNPOWERED_TIME, else ""."""
        if not (z < GROUND_HEIGHT and speed < GROUND_SPEED):
            self._unpowered_since = None
            return ""
        if self._unpowered_since is None:
            self._unpowered_since = t
        return "landed" if t - self._unpowered_since >= UNPOWERED_TIME else ""
