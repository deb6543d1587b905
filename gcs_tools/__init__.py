"""Ground-station tools: the paper reproduction, scenario runs, tuning, sweeps and plots."""

import quadwire  # noqa: E402,F401  (first: numba's cache keyed by the source tree, quadwire.numba_cache)
