"""Land detection: on the ground, slow and with low thrust for a while (pure).

Like PX4's land_detector module, but only while the navigator flies a landing leg: the
landing reference ends below the ground (`navigator.LAND_TARGET_BELOW`), so a landed vehicle
sits at z ~ 0 with the thrust below hover, which is what this detector waits for. After a flight
termination (motors off, `update_unpowered`) the vehicle is on the ground once it lies low and
still.
"""
from __future__ import annotations

__all__ = ["LandDetector", "LAND_DETECT_TIME"]

LAND_DETECT_TIME = 0.3
"""Time on the ground with low thrust before the landing counts as detected [s]."""
GROUND_HEIGHT = 0.3
"""Height below which the vehicle may be on the ground [m]."""
GROUND_SPEED_Z = 0.2
"""Vertical speed below which the vehicle may be on the ground [m/s]."""
GROUND_SPEED = 0.3
"""Speed below which an unpowered vehicle low down lies on the ground [m/s]."""
LOW_THRUST = 0.8
"""Thrust below this fraction of hover thrust may mean the ground carries the vehicle."""


class LandDetector:
    """Maybe landed / landed, from height, vertical speed and thrust, in simulation time.

    Attributes
    ----------
    since : float or None
        When the current "maybe landed" began [s]; None when not maybe landed.
    t_landed : float or None
        When the last landing was detected [s] (the auto-disarm timer runs from it); None in
        the air and after arming or disarming.
    """

    def __init__(self):
        self.since: float | None = None
        self.t_landed: float | None = None

    def liftoff(self) -> None:
        """The vehicle leaves the ground: forget the last landing."""
        self.since = None
        self.t_landed = None

    def not_landing(self) -> None:
        """The vehicle is not on a landing leg: no "maybe landed" pending."""
        self.since = None

    def update(self, t: float, z: float, vz: float, thrust: float, quad) -> str:
        """One check on a landing leg at simulation time t [s].

        Parameters
        ----------
        z : float
            Height above the ground [m].
        vz : float
            Vertical speed, up positive [m/s].
        thrust : float
            Commanded total thrust [N].
        quad : QuadrotorParams
            Mass [kg] and gravity [m/s^2], for the hover thrust.

        Returns
        -------
        str
            "" in the air, "maybe" on the ground for less than LAND_DETECT_TIME, "landed"
            once it has been that long.
        """
        if not (z < GROUND_HEIGHT and abs(vz) < GROUND_SPEED_Z and thrust < LOW_THRUST * quad.m * quad.g):
            self.since = None
            return ""
        if self.since is None:
            self.since = t
            return "maybe"
        if t - self.since >= LAND_DETECT_TIME:
            return "landed"
        return "maybe"

    def update_unpowered(self, t: float, z: float, speed: float) -> str:
        """After a flight termination: "landed" once the vehicle has been below GROUND_HEIGHT
        [m] with a speed [m/s] below GROUND_SPEED for LAND_DETECT_TIME, else ""."""
        if not (z < GROUND_HEIGHT and speed < GROUND_SPEED):
            self.since = None
            return ""
        if self.since is None:
            self.since = t
        return "landed" if t - self.since >= LAND_DETECT_TIME else ""
