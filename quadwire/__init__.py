"""What the simulator (`sitl`) and the flight controller (`autopilot`) share, and nothing else.

- `quadwire.wire`: the wire contract, versioned: every Zenoh message, its byte layout and
  every key expression.
- `quadwire.signals`: the layouts of the sensor sample, the actuator command and the plant
  state that cross between the two every 1 ms step.
- `quadwire.transport`: the one Zenoh configuration (peer mode, explicit endpoints on this
  host: the plant's unix socket and TCP loopback, scouting off) and the process plumbing both
  shells use.
- `quadwire.airframe`, `quadwire.mixing`, `quadwire.faults`: the vehicle description both
  sides are built from: Table 2's parameter type and values, the rotor mixing (3)-(4), and
  the actuator-fault type a FAULT message carries. Each side takes its parameters as an
  input (the plant its truth, the controller its nominal model), so a model-mismatch study
  changes one argument, not a shared object.
- `quadwire.compiled`: calling compiled kernels from the 1 kHz loops at the kernel's cost.

Neither `sitl` nor `autopilot` imports the other; both import this package
(import-linter contracts in `pyproject.toml`).
"""
