"""GeodeticOrigin's closed form against pymap3d, the reference (issue 23 item 2): agreement to
1e-9 deg and 1 mm, what the wire carries equal (GLOBAL_POSITION_INT's integers, the float32
altitudes of VFR_HUD and POSITION_TARGET_GLOBAL_INT), to_local equal to the bit."""
import math

import numpy as np
import pymap3d
import pytest

from autopilot.frames import GeodeticOrigin

ORIGINS = [(47.397742, 8.545594, 488.0), (-33.8688, 151.2093, 20.0), (64.1466, -21.9426, 0.0),
           (-0.0001, -179.99, -30.0), (78.2232, 15.6267, 900.0)]


def _ints(lat, lon, alt):
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000))   # GLOBAL_POSITION_INT


def _wire(lat, lon, alt):
    """What the messages carry: the integers and the float32 altitude."""
    return _ints(lat, lon, alt) + (float(np.float32(alt)),)


@pytest.mark.parametrize("origin", ORIGINS)
def test_to_global_agrees_with_pymap3d(origin):
    o = GeodeticOrigin(*origin)
    rng = np.random.default_rng(7)
    pts = np.column_stack([rng.uniform(-3000, 3000, 2000), rng.uniform(-3000, 3000, 2000), rng.uniform(-50, 600, 2000)])
    for e, n, u in pts:
        ours = o.to_global(float(e), float(n), float(u))
        ref = tuple(float(v) for v in pymap3d.enu2geodetic(e, n, u, *origin))
        # a few ulps of the angles apart, 1e-8 m of the height (Python's hypot, C's atan)
        assert abs(ours[0] - ref[0]) < 1e-13 and abs(ours[1] - ref[1]) < 1e-13 and abs(ours[2] - ref[2]) < 1e-8
        assert _wire(*ours) == _wire(*ref)


@pytest.mark.parametrize("origin", ORIGINS)
def test_to_local_is_pymap3d_to_the_bit(origin):
    o = GeodeticOrigin(*origin)
    rng = np.random.default_rng(8)
    for _ in range(2000):
        lat = origin[0] + rng.uniform(-0.03, 0.03)
        lon = max(-180.0, min(180.0, origin[1] + rng.uniform(-0.03, 0.03)))
        alt = origin[2] + rng.uniform(-50, 600)
        lat = round(lat * 1e7) * 1e-7                                    # as a mission item carries it
        ref = tuple(float(v) for v in pymap3d.geodetic2enu(lat, lon, alt, *origin))
        assert o.to_local(lat, lon, alt) == ref


def test_round_trip_and_the_pole():
    o = GeodeticOrigin(47.397742, 8.545594, 488.0)
    east, north, up = o.to_local(*o.to_global(120.0, -35.5, 12.25))
    assert math.isclose(east, 120.0, abs_tol=1e-6) and math.isclose(north, -35.5, abs_tol=1e-6)
    assert math.isclose(up, 12.25, abs_tol=1e-6)
    pole = GeodeticOrigin(90.0, 0.0, 0.0)           # on the axis: pymap3d's own branch
    lat, _lon, alt = pole.to_global(0.0, 0.0, 10.0)
    assert lat == pytest.approx(90.0) and alt == pytest.approx(10.0)
