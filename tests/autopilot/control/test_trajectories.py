"""Tests of the trajectory planners of Section 3.4 (eqs. 15-19)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from autopilot.control.trajectories import (
    BernsteinSegment,
    KinematicLimits,
    LemniscateSegment,
    Trajectory,
    bernstein_basis,
    brake_segments,
    midpoint_speed_factor,
    plan_from_state,
    rest_to_rest_duration,
    state_segment,
)

# Climb to 20 m, travel to (32 m, 32 m) (design note, section 10), with a gap before landing.
WP_TIMES = [0.0, 8.0, 20.0, 30.0, 42.0]
WP_POINTS = np.array([[0.0, 0.0, 0.0],
                      [0.0, 0.0, 20.0],
                      [32.0, 32.0, 20.0],
                      [10.0, -5.0, 12.0],
                      [10.0, -5.0, 1.5]])


def de_casteljau(coeffs: np.ndarray, tau: float) -> np.ndarray:
    """Independent reference evaluation of a Bernstein polynomial."""
    b = np.array(coeffs, dtype=float)
    while b.shape[0] > 1:
        b = (1.0 - tau) * b[:-1] + tau * b[1:]
    return b[0]


def central_fd(f, t, h):
    return (f(t + h) - f(t - h)) / (2.0 * h)


# ------------------------------------------------------------------------------------------
# Bernstein segments, eqs. (15)-(18)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("degree", [0, 1, 4, 9, 12])
def test_bernstein_value_matches_de_casteljau(degree):
    rng = np.random.default_rng(degree)
    g = rng.normal(scale=10.0, size=(degree + 1, 3))
    seg = BernsteinSegment(2.0, 7.5, g)
    for tau in [0.0, 0.1, 0.37, 0.5, 0.81, 1.0]:
        t = 2.0 + 5.5 * tau
        p = seg.derivatives(t, 0)[0, 0]
        np.testing.assert_allclose(p, de_casteljau(g, tau), rtol=0, atol=1e-12 * 10)
    B = bernstein_basis(degree, np.linspace(0, 1, 11))
    np.testing.assert_allclose(B.sum(axis=1), 1.0, rtol=0, atol=1e-14)


def test_point_to_point_endpoints_exact_and_flat():
    p0, p1 = np.array([1.5, -2.0, 3.0]), np.array([32.0, 32.0, 20.0])
    seg = BernsteinSegment.point_to_point(4.0, 14.0, p0, p1)
    assert seg.degree == 9
    np.testing.assert_array_equal(seg.coeffs[:5], np.tile(p0, (5, 1)))
    np.testing.assert_array_equal(seg.coeffs[5:], np.tile(p1, (5, 1)))
    d = seg.derivatives([4.0, 14.0], 5)
    np.testing.assert_array_equal(d[0, 0], p0)            # hits the endpoints exactly
    np.testing.assert_array_equal(d[0, 1], p1)
    np.testing.assert_array_equal(d[1:5], 0.0)            # v, a, jerk, snap vanish exactly
    # The fifth derivative does not: the 5/5 rule is exactly C4 at the ends.
    # d5/dtau5 at 0 = 9!/4! (g5 - g0) = 15120 (p1 - p0).
    np.testing.assert_allclose(d[5, 0], 15120.0 * (p1 - p0) / 10.0**5, rtol=1e-12)


def test_point_to_point_midpoint_velocity_closed_form():
    # p = p0 + (p1 - p0) sum_{j>=5} C(9,j) tau^j (1-tau)^(9-j); d/dtau of the sum is
    # 9 B_{8,4}(tau), so v(mid) = (p1 - p0)/(t1 - t0) * 9 C(8,4) / 2^8 = (p1 - p0)/T * 630/256.
    p0, p1 = np.array([0.0, 0.0, 20.0]), np.array([32.0, 32.0, 20.0])
    t0, t1 = 8.0, 20.0
    seg = BernsteinSegment.point_to_point(t0, t1, p0, p1)
    p, v, a = seg.sample(0.5 * (t0 + t1))
    factor = 9 * math.comb(8, 4) / 2**8
    assert factor == pytest.approx(2.4609375, abs=0)
    assert midpoint_speed_factor(9) == factor
    np.testing.assert_allclose(v, (p1 - p0) / (t1 - t0) * factor, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(v[:2], [6.5625, 6.5625], rtol=1e-13)
    np.testing.assert_allclose(p, 0.5 * (p0 + p1), rtol=1e-13)   # symmetry
    np.testing.assert_allclose(a, 0.0, atol=1e-12)                # speed peak
    # The derivative of the basis sum agrees with 9 B_{8,4} away from the midpoint too.
    tau = np.array([0.13, 0.42, 0.77])
    v_tau = seg.derivatives(t0 + tau * (t1 - t0), 1)[1][:, 0] * (t1 - t0) / (p1 - p0)[0]
    np.testing.assert_allclose(v_tau, 9 * math.comb(8, 4) * tau**4 * (1 - tau)**4, rtol=1e-12)


def test_linear_coefficients_give_linear_motion():
    # sum_j (j/n) B_{n,j}(tau) = tau: equally spaced coefficients give constant velocity.
    p0, p1 = np.array([1.0, 2.0, 3.0]), np.array([-4.0, 6.0, 11.0])
    g = p0 + np.linspace(0.0, 1.0, 10)[:, None] * (p1 - p0)
    seg = BernsteinSegment(1.0, 5.0, g)
    t = np.array([1.0, 1.7, 3.0, 4.9, 5.0])
    d = seg.derivatives(t, 3)
    tau = (t - 1.0) / 4.0
    np.testing.assert_allclose(d[0], p0 + tau[:, None] * (p1 - p0), rtol=0, atol=1e-13)
    np.testing.assert_allclose(d[1], np.tile((p1 - p0) / 4.0, (5, 1)), rtol=1e-12)
    np.testing.assert_allclose(d[2:], 0.0, atol=1e-10)


@pytest.mark.parametrize("kind", ["point_to_point", "general"])
def test_bernstein_derivatives_match_finite_differences(kind):
    rng = np.random.default_rng(7)
    if kind == "point_to_point":
        seg = BernsteinSegment.point_to_point(3.0, 13.0, [0, 0, 20], [32, 32, 20])
    else:
        seg = BernsteinSegment(3.0, 13.0, rng.normal(scale=15.0, size=(10, 3)))
    h = 1e-4
    for t in [3.7, 6.1, 8.0, 10.9, 12.6]:
        d = seg.derivatives(t, 4)[:, 0]
        for k in range(1, 5):
            fd = central_fd(lambda s: seg.derivatives(s, k - 1)[k - 1, 0], t, h)
            scale = max(1.0, np.abs(d[k]).max())
            np.testing.assert_allclose(d[k], fd, rtol=0, atol=1e-6 * scale,
                                       err_msg=f"order {k} at t={t}")


# ------------------------------------------------------------------------------------------
# Piecewise trajectory: knots, holds, sampling
# ------------------------------------------------------------------------------------------
def test_from_waypoints_hits_waypoints_and_knots():
    tr = Trajectory.from_waypoints(WP_TIMES, WP_POINTS)
    assert len(tr) == 4
    np.testing.assert_array_equal(tr.knots, WP_TIMES)
    assert tr.t_start == 0.0 and tr.t_end == 42.0 and tr.duration == 42.0
    for t, p in zip(WP_TIMES, WP_POINTS):
        pp, vv, aa = tr.sample(t)
        np.testing.assert_array_equal(pp, p)
        np.testing.assert_array_equal(vv, 0.0)
        np.testing.assert_array_equal(aa, 0.0)


def test_knot_continuity_from_segment_formulas():
    """Left and right limits at every interior knot, each from its own segment's formula."""
    tr = Trajectory.from_waypoints(WP_TIMES, WP_POINTS)
    segs = tr.segments
    for left, right in zip(segs[:-1], segs[1:]):
        assert left.t1 == right.t0
        dl = left.derivatives(left.t1, 3)[:, 0]
        dr = right.derivatives(right.t0, 3)[:, 0]
        np.testing.assert_allclose(dl, dr, rtol=0, atol=1e-9)
    # The same through the trajectory, first and last knot (holds) included.
    L = tr.evaluate(tr.knots, 3, side="left")
    R = tr.evaluate(tr.knots, 3, side="right")
    assert np.abs(L - R).max() <= 1e-9
    # ... and the comparison does detect a kink: a C0-only junction of general segments.
    a = BernsteinSegment(0.0, 1.0, np.linspace([0, 0, 0], [1, 0, 0], 10))
    b = BernsteinSegment.point_to_point(1.0, 2.0, [1, 0, 0], [2, 0, 0])
    kinked = Trajectory([a, b])
    jump = kinked.evaluate(1.0, 3, "right") - kinked.evaluate(1.0, 3, "left")
    np.testing.assert_allclose(jump[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(jump[1, 0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_holds_before_between_and_after():
    seg1 = BernsteinSegment.point_to_point(2.0, 6.0, [0, 0, 0], [0, 0, 10])
    seg2 = BernsteinSegment.point_to_point(9.0, 14.0, [0, 0, 10], [5, 5, 10])
    tr = Trajectory([seg1, seg2])
    np.testing.assert_array_equal(tr.knots, [2.0, 6.0, 9.0, 14.0])
    expect = {-5.0: [0, 0, 0], 1.999: [0, 0, 0], 6.0: [0, 0, 10], 7.5: [0, 0, 10],
              8.999: [0, 0, 10], 14.0: [5, 5, 10], 100.0: [5, 5, 10]}
    for t, p in expect.items():
        pp, vv, aa = tr.sample(t)
        np.testing.assert_array_equal(pp, p, err_msg=f"t={t}")
        np.testing.assert_array_equal(vv, 0.0)
        np.testing.assert_array_equal(aa, 0.0)
    # Inside the segments it moves.
    assert tr.sample(4.0)[1][2] == pytest.approx(10.0 / 4.0 * 630.0 / 256.0, rel=1e-12)
    # A gap can also be made through append_point_to_point with a later departure.
    tr2 = Trajectory([seg1]).append_point_to_point(14.0, [5, 5, 10], t0=9.0)
    np.testing.assert_allclose(tr2.sample_grid(np.linspace(0, 20, 81))[0],
                               tr.sample_grid(np.linspace(0, 20, 81))[0], rtol=0, atol=0)


def test_sample_grid_equals_sample_pointwise():
    tr = Trajectory.from_waypoints(WP_TIMES[:3], WP_POINTS[:3])
    tr.append_lemniscate(4.0, periods=1.5, t0=23.0, ramp=2.0)
    tr.append_point_to_point(tr.t_end + 6.0, [0, 0, 5])
    tr.append_lemniscate(2.0, periods=1.0, rate=-0.7)       # as printed, at a different rate
    rng = np.random.default_rng(3)
    times = np.concatenate([rng.uniform(-5, tr.t_end + 5, 400), tr.knots,
                            tr.knots - 1e-9, tr.knots + 1e-9, [21.0, 22.9]])
    rng.shuffle(times)
    P, V, A = tr.sample_grid(times)
    assert P.shape == V.shape == A.shape == (times.size, 3)
    for i, t in enumerate(times):
        p, v, a = tr.sample(t)
        assert p.shape == v.shape == a.shape == (3,)
        np.testing.assert_allclose(P[i], p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(V[i], v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(A[i], a, rtol=0, atol=1e-12)


def test_positions_are_sample_grids_to_the_bit():
    # what table3 and the controller's reference table use instead of sample_grid (a third of it)
    tr = Trajectory.from_waypoints(WP_TIMES[:3], WP_POINTS[:3])
    tr.append_lemniscate(4.0, periods=1.5, t0=23.0, ramp=2.0)
    tr.append_point_to_point(tr.t_end + 6.0, [0, 0, 5])
    times = np.concatenate([np.arange(0.0, tr.t_end + 2.0, 1e-3), tr.knots])
    P, _V, _A = tr.sample_grid(times)
    assert np.array_equal(tr.positions(times), P)


def test_validation():
    with pytest.raises(ValueError):
        Trajectory.from_waypoints([0.0, 1.0, 1.0], np.zeros((3, 3)))
    with pytest.raises(ValueError):
        Trajectory.from_waypoints([0.0, 1.0], np.zeros((3, 3)))
    with pytest.raises(ValueError):
        BernsteinSegment.point_to_point(0.0, 1.0, [0, 0, 0], [1, 1, 1], degree=8)
    with pytest.raises(ValueError):
        BernsteinSegment(1.0, 1.0, np.zeros((10, 3)))
    with pytest.raises(ValueError):
        Trajectory([BernsteinSegment.point_to_point(0, 5, [0, 0, 0], [1, 0, 0]),
                    BernsteinSegment.point_to_point(4, 6, [1, 0, 0], [2, 0, 0])])
    with pytest.raises(ValueError):
        Trajectory().sample(0.0)
    with pytest.raises(ValueError):
        LemniscateSegment(0.0, 3.0, 2.0, ramp=2.0)


# ------------------------------------------------------------------------------------------
# Lemniscate, eq. (19)
# ------------------------------------------------------------------------------------------
def test_lemniscate_matches_eq19():
    n_a, t_prev = 2.5, 10.0
    seg = LemniscateSegment(t_prev, t_prev + 20.0, n_a, altitude=1.0)    # printed: w = 1
    for t in [10.0, 10.3, 11.5708, 13.0, 17.2, 29.9]:
        s = t - t_prev
        x = n_a * math.cos(s) / (1 + math.sin(s) ** 2)
        y = n_a * math.sin(s) * math.cos(s) / (1 + math.sin(s) ** 2)
        np.testing.assert_allclose(seg.sample(t)[0], [x, y, 1.0], rtol=0, atol=1e-14)
    # Known points of the curve: start at (n_a, 0), the centre at s = pi/2, (-n_a, 0) at s = pi.
    np.testing.assert_allclose(seg.sample(t_prev)[0], [n_a, 0, 1.0], atol=1e-15)
    np.testing.assert_allclose(seg.sample(t_prev + math.pi / 2)[0], [0, 0, 1.0], atol=1e-15)
    np.testing.assert_allclose(seg.sample(t_prev + math.pi)[0], [-n_a, 0, 1.0], atol=1e-15)
    # Largest y: at sin^2 s = 1/3, y = n_a sqrt(1/3) sqrt(2/3) / (4/3) = n_a sqrt(2) / 4.
    s_star = math.asin(1 / math.sqrt(3))
    assert seg.sample(t_prev + s_star)[0][1] == pytest.approx(n_a * math.sqrt(2) / 4, rel=1e-14)
    # Centre offset and rate w.
    seg2 = LemniscateSegment(3.0, 30.0, 4.0, center=(32.0, -1.0), altitude=20.0, rate=0.4)
    t = 7.7
    s = 0.4 * (t - 3.0)
    expect = [32.0 + 4.0 * math.cos(s) / (1 + math.sin(s) ** 2),
              -1.0 + 4.0 * math.sin(s) * math.cos(s) / (1 + math.sin(s) ** 2), 20.0]
    np.testing.assert_allclose(seg2.sample(t)[0], expect, rtol=0, atol=1e-13)


@pytest.mark.parametrize("ramp", [0.0, 3.0])
def test_lemniscate_derivatives_match_finite_differences(ramp):
    seg = LemniscateSegment(1.0, 31.0, 3.0, center=(5.0, -2.0), altitude=8.0, rate=0.8,
                            ramp=ramp)
    h = 1e-5
    # Times in the ramps (if any) and in the constant-rate middle.
    for t in [1.4, 2.2, 3.9, 7.3, 15.0, 22.2, 28.5, 29.6, 30.7]:
        d = seg.derivatives(t, 3)[:, 0]
        for k in range(1, 4):
            fd = central_fd(lambda s: seg.derivatives(s, k - 1)[k - 1, 0], t, h)
            np.testing.assert_allclose(d[k], fd, rtol=0, atol=1e-7,
                                       err_msg=f"order {k} at t={t}, ramp={ramp}")
        assert d[1, 2] == d[2, 2] == d[3, 2] == 0.0


def test_lemniscate_closed_form_velocity_at_start_and_centre():
    # At s = 0: x' = 0, y' = n_a w; x'' = -3 n_a w^2, y'' = 0.
    # At s = pi/2 (the centre), where x = y = 0 and D = 1 + sin^2 s = 2: dx/ds = -sin(s)/D =
    # -1/2 and dy/ds = cos(2s)/D = -1/2, so v = -(n_a w / 2) (1, 1).
    n_a, w = 2.0, 0.5
    seg = LemniscateSegment(0.0, 40.0, n_a, rate=w)
    d = seg.derivatives([0.0, (math.pi / 2) / w], 2)
    np.testing.assert_allclose(d[1, 0], [0.0, n_a * w, 0.0], atol=1e-15)
    np.testing.assert_allclose(d[2, 0], [-3 * n_a * w**2, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(d[1, 1], [-n_a * w / 2, -n_a * w / 2, 0.0], atol=1e-15)


def test_lemniscate_as_printed_jumps_in_velocity_at_its_start():
    tr = Trajectory.from_waypoints([0.0, 8.0], [[0, 0, 0], [3, 0, 5]])
    tr.append_lemniscate(3.0, periods=2.0)                       # ramp 0: eq. (19) as printed
    seg = tr.segments[-1]
    np.testing.assert_allclose(seg.center, [0.0, 0.0])              # starts where hover ends
    assert seg.t1 == pytest.approx(8.0 + 4 * math.pi, rel=1e-15)
    jump = tr.evaluate(8.0, 2, "right")[:, 0] - tr.evaluate(8.0, 2, "left")[:, 0]
    np.testing.assert_allclose(jump[0], 0.0, atol=1e-15)            # position continuous
    np.testing.assert_allclose(jump[1], [0.0, 3.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(jump[2], [-9.0, 0.0, 0.0], atol=1e-13)
    # After whole periods it is back at the start point, then holds it.
    np.testing.assert_allclose(tr.end_point, [3.0, 0.0, 5.0], atol=1e-14)
    np.testing.assert_allclose(tr.sample(tr.t_end + 1.0)[0], [3.0, 0.0, 5.0], atol=1e-14)


def test_lemniscate_with_ramp_is_c3_at_its_knots():
    tr = Trajectory.from_waypoints([0.0, 8.0], [[0, 0, 0], [3, 0, 5]])
    tr.append_lemniscate(3.0, periods=2.0, rate=1.2, ramp=4.0)
    tr.append_point_to_point(tr.t_end + 6.0, [0, 0, 1])
    seg = tr.segments[1]
    assert seg.t1 - seg.t0 == pytest.approx(4 * math.pi / 1.2 + 4.0, rel=1e-14)
    ph = seg.phase([seg.t0, seg.t0 + 4.0, seg.t1])
    np.testing.assert_allclose(ph[0], [0.0, 1.2 * 2.0, 4 * math.pi], atol=1e-12)  # H(1) = 1/2
    np.testing.assert_allclose(ph[1], [0.0, 1.2, 0.0], atol=1e-14)
    L = tr.evaluate(tr.knots, 3, side="left")
    R = tr.evaluate(tr.knots, 3, side="right")
    assert np.abs(L - R).max() <= 1e-9
    # The ramp does not break the form inside: at full rate it is eq. (19) with a phase shift.
    t = seg.t0 + 10.0
    s = 1.2 * (10.0 - 2.0)
    x = 3.0 * math.cos(s) / (1 + math.sin(s) ** 2)
    np.testing.assert_allclose(seg.sample(t)[0][0], x, atol=1e-13)


@pytest.mark.parametrize("rate,periods", [(1.0, 1), (0.6, 3)])
def test_lemniscate_rms_over_whole_periods(rate, periods):
    n_a, xc, yc = 3.0, 1.5, -2.0
    seg = LemniscateSegment.whole_periods(0.0, n_a, periods, center=(xc, yc), altitude=4.0,
                                          rate=rate)
    tr = Trajectory([seg])
    N = 400 * periods
    times = seg.period * periods * np.arange(N) / N     # uniform, end point excluded
    P, V, A = tr.sample_grid(times)
    rms = np.sqrt(np.mean(P[:, :2] ** 2, axis=0))
    rms_c = np.sqrt(np.mean((P[:, :2] - [xc, yc]) ** 2, axis=0))

    def x(s):
        return xc + n_a * math.cos(s) / (1 + math.sin(s) ** 2)

    def y(s):
        return yc + n_a * math.sin(s) * math.cos(s) / (1 + math.sin(s) ** 2)

    two_pi = 2 * math.pi
    ref = [math.sqrt(quad(lambda s: f(s) ** 2, 0, two_pi, limit=200, epsabs=1e-13)[0] / two_pi)
           for f in (x, y)]
    np.testing.assert_allclose(rms, ref, rtol=1e-10)
    # Closed forms (substitute t = tan s): mean of cos^2/(1+sin^2)^2 is 1/(2 sqrt 2), of
    # sin^2 cos^2/(1+sin^2)^2 is 3 sqrt(2)/4 - 1; the curve's mean is the centre.
    np.testing.assert_allclose(rms_c, [n_a * 2 ** -0.75, n_a * math.sqrt(0.75 * math.sqrt(2) - 1)],
                               rtol=1e-10)
    np.testing.assert_allclose(P[:, :2].mean(axis=0), [xc, yc], atol=1e-12)
    # The speed is also consistent: mean of |v| over a period times the period = arc length.
    arc = quad(lambda s: n_a / math.sqrt(1 + math.sin(s) ** 2), 0, two_pi)[0]
    np.testing.assert_allclose(np.mean(np.linalg.norm(V, axis=1)) * seg.period, arc, rtol=1e-10)


# -- legs from a moving state (not in the paper) ---------------------------------------------------
LIMITS = KinematicLimits(v_xy=2.0, v_up=1.5, v_dn=1.0, a_xy=2.0, a_up=2.0, a_dn=1.5, j_xy=4.0, j_z=4.0)


def _fine_peaks(seg):
    """Peaks on a 5,001-point grid, independent of `segment_peaks`'s 129."""
    d = seg.derivatives(np.linspace(seg.t0, seg.t1, 5001), 3)
    out = []
    for k in (1, 2, 3):
        out.append(np.max(np.hypot(d[k][:, 0], d[k][:, 1])))
        if k < 3:
            out += [max(np.max(d[k][:, 2]), 0.0), max(np.max(-d[k][:, 2]), 0.0)]
        else:
            out.append(np.max(np.abs(d[k][:, 2])))
    return np.array(out)


@pytest.mark.parametrize("v0, a0, j0, target", [
    ((0.0, 0.34, 0.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0), (0.0, -20.0, 10.0)),   # RTL while moving
    ((2.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (30.0, 5.0, 10.0)),      # go-to again, ahead
    ((1.5, -1.0, 0.5), (-1.0, 0.5, -0.8), (-2.0, 1.0, -1.0), None),              # hold: brake
    ((0.0, 0.0, 1.2), (0.0, 0.0, 1.0), (0.0, 0.0, -2.0), (3.0, 0.0, 14.0)),      # climbing
])
def test_plan_from_state_starts_on_the_state_respects_limits_and_ends_at_rest(v0, a0, j0, target):
    p0 = np.array([1.0, 2.0, 10.0])
    state = (p0, np.array(v0), np.array(a0), np.array(j0))
    seg, feasible = plan_from_state(5.0, state, LIMITS, target=target)
    assert feasible
    d0 = seg.derivatives(5.0, 3)[:, 0]
    for k, x in enumerate(state):
        np.testing.assert_allclose(d0[k], x, atol=1e-9)
    lim = np.maximum(LIMITS.as_array(), [math.hypot(*v0[:2]), max(v0[2], 0), max(-v0[2], 0), math.hypot(*a0[:2]),
                                         max(a0[2], 0), max(-a0[2], 0), math.hypot(*j0[:2]), abs(j0[2])])
    assert np.all(_fine_peaks(seg) <= lim * 1.01)
    d1 = seg.derivatives(seg.t1, 3)[:, 0]
    np.testing.assert_allclose(d1[1:], 0.0, atol=1e-9)
    if target is not None:
        np.testing.assert_allclose(d1[0], target, atol=1e-9)


def test_a_reversal_one_segment_cannot_make_is_reported():
    climbing = (np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, 1.2]), np.array([0.0, 0.0, 1.0]),
                np.array([0.0, 0.0, -2.0]))
    _seg, feasible = plan_from_state(0.0, climbing, LIMITS, target=(3.0, 0.0, 2.0))
    assert not feasible     # the navigator brakes first, then flies rest-to-rest


def test_state_segment_at_rest_is_the_papers_point_to_point():
    rest = (np.array([1.0, 2.0, 3.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    a = state_segment(0.0, 7.0, rest, target=(4.0, -1.0, 5.0))
    b = BernsteinSegment.point_to_point(0.0, 7.0, (1.0, 2.0, 3.0), (4.0, -1.0, 5.0))
    assert np.array_equal(a.coeffs, b.coeffs)


def test_stop_brakes_monotonically_and_velocity_target_is_reached():
    state = (np.zeros(3), np.array([2.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    stop = plan_from_state(0.0, state, LIMITS)[0]
    v = stop.derivatives(np.linspace(0.0, stop.t1, 500), 1)[1][:, 0]
    assert np.all(np.diff(v) <= 1e-12) and v[-1] == pytest.approx(0.0, abs=1e-12)
    # 2 m/s, 2 m/s^2, 4 m/s^3: about 2.9 s and 2.6 m (4 v T / 9).
    assert 2.0 < stop.duration < 4.0 and stop.end_point[0] == pytest.approx(4 * 2.0 * stop.duration / 9)
    go = plan_from_state(0.0, state, LIMITS, velocity=(0.0, 1.0, -0.5))[0]
    np.testing.assert_allclose(go.derivatives(go.t1, 2)[1:, 0], [[0.0, 1.0, -0.5], [0.0, 0.0, 0.0]], atol=1e-9)


def test_rest_to_rest_duration_meets_the_tightest_limit():
    T = rest_to_rest_duration((0, 0, 0), (20, 0, 0), LIMITS)
    assert T == pytest.approx(midpoint_speed_factor() * 20 / 2.0)     # speed-bound
    T = rest_to_rest_duration((0, 0, 0), (0.5, 0, 0), LIMITS)
    seg = BernsteinSegment.point_to_point(0.0, T, (0, 0, 0), (0.5, 0, 0))
    pk = _fine_peaks(seg)
    assert max(pk[3] / LIMITS.a_xy, pk[6] / LIMITS.j_xy) == pytest.approx(1.0, rel=1e-3)   # accel/jerk-bound


@pytest.mark.parametrize("v0, expect_hold", [((0.0, 0.0, 8.0), True), ((0.0, 0.0, 0.5), False),
                                             ((6.0, -3.0, 0.0), True), ((5.0, 0.0, -4.0), True)])
def test_brake_is_the_jerk_limited_stop_of_least_time(v0, expect_hold):
    """PX4's brake: along the velocity, jerk -J to the deceleration A, A held, jerk +J to rest;
    it rests after s^2 / (2 A) + s A / (2 J) (s < A^2 / J: s sqrt(s / J), A not reached), with
    A and J the limits along the velocity (vertically the smaller acceleration limit), never
    exceeded; position, velocity and acceleration continuous (the jerk steps)."""
    lim = KinematicLimits(3.0, 3.0, 1.5, 2.0, 2.0, 1.5, 4.0, 3.0)
    p0, v0 = np.array([1.0, 2.0, 10.0]), np.array(v0)
    segs = brake_segments(5.0, (p0, v0, np.zeros(3), np.zeros(3)), lim)
    s = float(np.linalg.norm(v0))
    u = v0 / s
    h, w = math.hypot(u[0], u[1]), abs(u[2])
    A = min(lim.a_xy / h if h else math.inf, 1.5 / w if w else math.inf)
    J = min(lim.j_xy / h if h else math.inf, lim.j_z / w if w else math.inf)
    assert (s > A * A / J) == expect_hold and len(segs) == (3 if expect_hold else 2)
    distance = s * s / (2 * A) + s * A / (2 * J) if expect_hold else s * math.sqrt(s / J)
    t_end = 5.0 + (s / A + A / J if expect_hold else 2 * math.sqrt(s / J))
    assert segs[-1].t1 == pytest.approx(t_end, rel=1e-12)
    assert segs[-1].end_point == pytest.approx(p0 + distance * u, abs=1e-9)
    traj = Trajectory(segs)
    t = np.linspace(5.0, t_end, 2001)
    d = traj.evaluate(t, order=3)
    assert np.allclose(d[1][0], v0, atol=1e-12) and np.allclose(d[1][-1], 0.0, atol=1e-9)
    assert np.allclose(d[2][[0, -1]], 0.0, atol=1e-9)
    assert np.max(np.linalg.norm(d[2], axis=1)) <= A * (1 + 1e-9)
    assert np.max(np.linalg.norm(d[3], axis=1)) <= J * (1 + 1e-9)
    assert np.all(np.einsum("ki,i->k", d[1], u) >= -1e-9)     # never reverses
    for a, b in zip(segs, segs[1:]):   # C2 at the joints
        assert np.allclose(a.derivatives(a.t1, 2)[:, 0], b.derivatives(b.t0, 2)[:, 0], atol=1e-9)
    assert brake_segments(0.0, (p0, np.zeros(3), np.zeros(3), np.zeros(3)), lim) == []


def test_reference_tables_are_kept_and_handed_out_as_copies():
    from autopilot.control.flight_controller import reference_table
    tr = Trajectory.from_waypoints(WP_TIMES[:3], WP_POINTS[:3])
    a = reference_table(tr, 0.0, tr.t_end, 0.01)
    P, _V, _A = tr.sample_grid(0.01 * np.arange(len(a)))
    assert np.array_equal(a, P)
    a[:] = np.nan  # a controller's own table: writing it changes no other
    b = reference_table(tr, 0.0, tr.t_end, 0.01)
    assert np.array_equal(b, P) and not np.shares_memory(a, b)
