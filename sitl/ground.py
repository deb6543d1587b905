"""Flat ground at z = 0 for flights that take off and land (the paper's plant has none).

Applied by the SITL shells after each plant step: below the ground the vehicle rests on it,
level, with no velocity; above it nothing changes. Without it a disarmed vehicle (zero
thrust) would fall forever and nothing could land. Compiled (numba): the plant shell's fused
lockstep cycle calls it.
"""
from __future__ import annotations

import numba
import numpy as np

from quadwire.signals import X_PHI, X_PHI_DOT, X_PSI_DOT, X_THETA, X_VX, X_VY, X_VZ, X_Z

__all__ = ["ground_contact"]


@numba.njit(cache=True)
def ground_contact(state: np.ndarray) -> bool:
    """Put a state that went below z = 0 back on the ground (in place).

    Parameters
    ----------
    state : ndarray (12,)
        Plant state, layout `quadwire.signals.STATE_FIELDS` (core frame, z up).

    Returns
    -------
    bool
        True if the vehicle is on the ground after the call.
    """
    if state[X_Z] > 0.0:
        return False
    # Resting on flat ground: no penetration, no sliding, level; yaw is kept.
    state[X_Z] = 0.0
    if state[X_VZ] < 0.0:
        state[X_VZ] = 0.0
    state[X_VX] = 0.0
    state[X_VY] = 0.0
    state[X_PHI] = 0.0
    state[X_THETA] = 0.0
    state[X_PHI_DOT] = 0.0
    state[X_PHI_DOT + 1] = 0.0
    state[X_PSI_DOT] = 0.0
    return True
