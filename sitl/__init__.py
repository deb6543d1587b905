"""The plant: the paper's nonlinear quadrotor, its rotors, actuator faults and sensors."""

import quadwire  # noqa: E402,F401  (first: numba's cache keyed by the source tree, quadwire.numba_cache)
