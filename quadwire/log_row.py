"""The layout of one step's log row: the one table both hosts record a 1 kHz step into.

A row is the step's ground truth first, in the order of the TRUTH message
(`quadwire.wire.TRUTH_FIELDS`: t, the 12 states, the acting wrench, omega_d, so a slice of
rows is a TRUTH message), then what the controller saw and answered (the sensor sample, the
command), then what only the autopilot knows (its set-points, the rotor speeds its command
demands). Each recorder uses the prefix it fills:

- the plant's recorder (`sitl.cycle.FlightRecorder`, the split plant): up to the command,
  ``PLANT_WIDTH`` columns;
- the in-process flight log (`gcs_tools.simulate`): up to the set-points, ``FLIGHT_WIDTH``;
- the vehicle's ULog block (`autopilot.logs.ulog.FlightRecorder`): all ``WIDTH`` columns
  (the split vehicle leaves the truth columns NaN: its truth comes in TRUTH messages).
"""
from quadwire import wire
from quadwire.signals import COMMAND_FIELDS, SENSOR_FIELDS, SETPOINT_FIELDS, STATE_FIELDS

ROW_T, ROW_STATE, ROW_WRENCH, ROW_OMEGA_D = wire.TRUTH_T, wire.TRUTH_STATE, wire.TRUTH_WRENCH, wire.TRUTH_OMEGA_D
"""Time [s], the plant state (STATE_FIELDS), the wrench that acted (F_t [N], torques [N m]) and
omega_d [rad/s]: the TRUTH_FIELDS columns."""
ROW_SAMPLE = wire.N_TRUTH
"""The sensor sample the controller saw (SENSOR_FIELDS)."""
ROW_COMMAND = ROW_SAMPLE + len(SENSOR_FIELDS)
"""The command that answered it (COMMAND_FIELDS)."""
PLANT_WIDTH = ROW_COMMAND + len(COMMAND_FIELDS)
ROW_SETPOINTS = PLANT_WIDTH
"""The controller's set-points (SETPOINT_FIELDS)."""
FLIGHT_WIDTH = ROW_SETPOINTS + len(SETPOINT_FIELDS)
ROW_ROTORS = FLIGHT_WIDTH
"""The four rotor speeds the command demands [rad/s] (ULog actuator_outputs)."""
WIDTH = ROW_ROTORS + 4

N_STATE, N_SAMPLE, N_COMMAND, N_SETPOINTS = len(STATE_FIELDS), len(SENSOR_FIELDS), len(COMMAND_FIELDS), \
    len(SETPOINT_FIELDS)
