"""Failure injection: MAV_CMD_INJECT_FAILURE and the paper's additive fault, as plant requests (pure).

PX4's commander keeps a failure injector that turns MAV_CMD_INJECT_FAILURE into simulated
failures (its simulator's sensor modules apply the sensor ones); quadpilot's turns them into
:class:`FaultRequest` objects the shell forwards to the plant (`take`: motor efficiencies,
the additive fault, SENSOR_FAULTs for the plant's raw sensors), and answers UNSUPPORTED
whatever the plant cannot apply.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from quadwire.faults import ActuatorFault
from quadwire.wire import SensorFailure, SensorUnit

__all__ = ["FaultRequest", "FailureInjector", "MAX_FAULT"]

MAX_FAULT = 50.0
"""Largest additive fault component accepted [N or N m]."""

_DISABLED = "failure injection disabled (SYS_FAILURE_EN)"
SENSOR_UNITS = frozenset(int(u) for u in SensorUnit)
"""MAVLink FAILURE_UNIT values of the plant's raw sensors (gyro, accel, mag, baro, GPS)."""


@dataclass(frozen=True)
class FaultRequest:
    """A fault for the shell to apply to the plant.

    Attributes
    ----------
    kind : {"efficiency", "additive", "sensor", "gnss_satellites"}
    efficiency : tuple of 4 float
        Per-rotor thrust efficiency in [0, 1] (`Plant.efficiency`), for kind "efficiency".
    additive : ActuatorFault
        The paper's additive fault (`Plant.set_fault`), for kind "additive"; its t_on is an
        absolute simulation time [s].
    sensor : (SensorUnit, SensorFailure) or None
        A failure of the plant's raw sensors (`sitl.sensors`), for kind "sensor" (OK clears it).
    satellites : int or None
        The satellites the plant's GNSS receiver uses from now on (SIM_GPS_USED), for kind
        "gnss_satellites" (`quadwire.wire.SensorFaultCommand.gnss_satellites`).
    """

    kind: str
    efficiency: tuple = (1.0, 1.0, 1.0, 1.0)
    additive: ActuatorFault | None = None
    sensor: tuple | None = None
    satellites: int | None = None


class FailureInjector:
    """Faults asked for on MAVLink, checked against SYS_FAILURE_EN and the plant's capabilities.

    Parameters
    ----------
    params : ParameterRegistry
    capabilities : iterable of str
        What the plant can apply: "motor_efficiency", "additive" and/or "sensors" (raw
        sensors with failures, see `Vehicle`).

    Attributes
    ----------
    efficiency : tuple of 4 float
        The per-rotor efficiencies asked for so far (1: healthy).
    """

    def __init__(self, params: ParameterRegistry, capabilities):
        self.params = params
        self.capabilities = frozenset(capabilities)
        self.efficiency = (1.0, 1.0, 1.0, 1.0)
        self.sensor_failures: dict[SensorUnit, SensorFailure] = {}
        """The sensor failures injected and not cleared (unit -> failure)."""
        self._requests: list[FaultRequest] = []

    @property
    def motor_failure(self) -> bool:
        """Some rotor has lost efficiency (SYS_STATUS reports motor outputs unhealthy)."""
        return any(e < 1.0 for e in self.efficiency)

    def take(self) -> list[FaultRequest]:
        """Faults injected since the last call, oldest first."""
        out, self._requests = self._requests, []
        return out

    def inject_failure(self, p, t: float) -> tuple[int, str]:
        """MAV_CMD_INJECT_FAILURE: p[0] unit, p[1] type, p[2] instance (0: all), p[3] efficiency left.

        Motors (FAILURE_UNIT_SYSTEM_MOTOR) with OK, OFF and SLOW; with a plant that has raw
        sensors, gyro, accel, mag, baro and GPS (`sensor_failure`); returns (MAV_RESULT, text);
        t is simulation time [s].
        """
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if self.params.get_int(P.SYS_FAILURE_EN) != 1:
            return D, _DISABLED
        unit, ftype = int(p[0]), int(p[1])
        instance = int(p[2]) if math.isfinite(p[2]) else 0
        if unit in SENSOR_UNITS:
            return self.sensor_failure(SensorUnit(unit), ftype, instance, t)
        if unit != M.FAILURE_UNIT_SYSTEM_MOTOR or "motor_efficiency" not in self.capabilities:
            return U, ""
        if ftype == M.FAILURE_TYPE_OK:
            eff = 1.0
        elif ftype == M.FAILURE_TYPE_OFF:
            eff = 0.0
        elif ftype == M.FAILURE_TYPE_SLOW:
            # param4: remaining efficiency fraction (quadpilot's reading of "slow").
            eff = p[3] if (math.isfinite(p[3]) and 0.0 < p[3] < 1.0) else 0.5
        else:
            return U, ""
        if not 0 <= instance <= 4:
            return D, f"motor {instance} does not exist"
        current = list(self.efficiency)
        for i in range(4):
            if instance == 0 or instance == i + 1:
                current[i] = eff
        self.efficiency = tuple(current)
        self._requests.append(FaultRequest("efficiency", efficiency=self.efficiency))
        which = "all motors" if instance == 0 else f"motor {instance}"
        return A, f"Failure: {which} efficiency {eff:.2f} at t={t:.3f} s"

    def sensor_failure(self, unit: SensorUnit, ftype: int, instance: int, t: float) -> tuple[int, str]:
        """A failure of one of the plant's raw sensors (one instance each: 0 or 1 names it).

        Supported, as PX4's simulator answers (ACCEPTED, else UNSUPPORTED): OK, OFF, STUCK,
        GARBAGE, WRONG, SLOW, INTERMITTENT and DRIFT (8, a bias growing at `sitl.sensors.DRIFT_RATE`)
        for every unit, DELAYED for the GPS (its latency; an IMU, a baro or a mag that delivers
        late is not modelled). Without raw sensors in the
        plant every sensor unit is UNSUPPORTED. Returns (MAV_RESULT, text)."""
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if "sensors" not in self.capabilities:
            return U, ""
        try:
            failure = SensorFailure(ftype)
        except ValueError:
            return U, ""
        if failure == SensorFailure.DELAYED and unit != SensorUnit.GPS:
            return U, ""
        if instance not in (0, 1):
            return D, f"{unit.name.lower()} {instance} does not exist"
        if failure == SensorFailure.OK:
            self.sensor_failures.pop(unit, None)
        else:
            self.sensor_failures[unit] = failure
        self._requests.append(FaultRequest("sensor", sensor=(unit, failure)))
        return A, f"Failure: {unit.name.lower()} {failure.name.lower()} at t={t:.3f} s"

    def gnss_satellites(self, n: int) -> None:
        """SIM_GPS_USED changed: the plant's GNSS receiver uses `n` satellites from now on (a
        simulator setting, not a failure: SYS_FAILURE_EN does not gate it)."""
        self._requests.append(FaultRequest("gnss_satellites", satellites=int(n)))

    def additive(self, p, t: float) -> tuple[int, str]:
        """QP_CMD_ADDITIVE_FAULT (31010): p[0] dF [N], p[1:4] torques [N m], p[4] t_on [s].

        t_on NaN or negative means now (t, simulation time [s]); returns (MAV_RESULT, text).
        """
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if "additive" not in self.capabilities:
            return U, ""
        if self.params.get_int(P.SYS_FAILURE_EN) != 1:
            return D, _DISABLED
        comps = p[0:4]
        if not all(math.isfinite(c) and abs(c) <= MAX_FAULT for c in comps):
            return D, "fault components out of range"
        t_on = p[4]
        if t_on != t_on or t_on < 0:
            t_on = t
        elif not math.isfinite(t_on):
            return D, "fault time not finite"
        fault = ActuatorFault(float(t_on), float(comps[0]), float(comps[1]), float(comps[2]), float(comps[3]))
        self._requests.append(FaultRequest("additive", additive=fault))
        return A, f"Fault at t={t_on:.3f} s: dF={comps[0]:g} N"
