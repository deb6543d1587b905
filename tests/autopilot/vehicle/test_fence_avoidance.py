"""The return around the geofence (issue 20; PX4's RTL planner): the planner against closed-form
geometry, and an RTL flown around an exclusion zone in the lockstep vehicle.

Closed forms: the shortest way past a square is over two of its (grown) corners; past one
corner it is the two straight legs to the grown vertex; through a concave inclusion zone (an L)
it bends at the reflex corner moved in by the margin; a grown circle's 8-gon has its vertices
at (r + m) / cos(pi / 8); a sharp corner is bevelled at the margin.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mavlink_helpers import Driver, M, hover
from test_geofence import _ack, _fence_item, _said

from autopilot.vehicle.fence_avoidance import PAIRS_PER_BOUNDARY, FencePlanner, _sees, circle_polygon, grow_polygon
from autopilot.vehicle.geofence import FenceShape

POLY_IN, POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
SQUARE = ((-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0))


def _planner(shapes, margin, nodes=100):
    p = FencePlanner()
    p.update_fence(shapes, margin, nodes)
    return p


def _length(start, path):
    pts = [start, *path]
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))


def _clearance(start, path, shapes, n=400):
    """The least distance [m] of the path's points from the fence's boundary (negative: a
    breach), sampled `n` points a leg."""
    worst = math.inf
    pts = [start, *path]
    for a, b in zip(pts, pts[1:]):
        for s in np.linspace(0.0, 1.0, n):
            x, y = a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])
            for sh in shapes:
                if sh.radius:
                    d = abs(math.dist((x, y), sh.points[0]) - sh.radius)
                else:
                    poly = np.asarray(sh.points)
                    q = np.roll(poly, -1, axis=0)
                    e, w = q - poly, np.array([x, y]) - poly
                    ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-12)   # a repeated vertex: length 0
                    t = np.clip(np.einsum("ij,ij->i", w, e) / ee, 0, 1)
                    d = float(np.min(np.hypot(*(w - t[:, None] * e).T)))
                worst = min(worst, d if sh.allows(x, y) else -d)
    return worst


@pytest.mark.parametrize("margin", [0.0, 5.0])
def test_shortest_way_past_a_square(margin):
    """(-30, 0) to (30, 0) past the square |x|, |y| <= 10: over two grown corners (+-(10 + m),
    10 + m) (90 deg corners: the miter, m sqrt 2 < 2 m, not bevelled)."""
    shapes = [FenceShape(POLY_OUT, SQUARE)]
    path = _planner(shapes, margin).path((-30.0, 0.0), (30.0, 0.0))
    c = 10.0 + margin
    assert len(path) == 3 and abs(path[0][1]) == pytest.approx(c) and path[0][1] == pytest.approx(path[1][1])
    assert sorted(abs(p[0]) for p in path[:2]) == pytest.approx([c, c])
    assert _length((-30.0, 0.0), path) == pytest.approx(2 * math.hypot(30.0 - c, c) + 2 * c, abs=1e-6)
    assert _clearance((-30.0, 0.0), path, shapes) >= margin - 1e-6


def test_one_corner_and_the_direct_line():
    """The line (0, 0) -> (40, 40) cuts the corner (10, 10) of the square [10, 30] x [-20, 10]: the
    return bends at the grown corner (10 - m, 10 + m); a line that misses the grown square is flown
    straight."""
    shapes = [FenceShape(POLY_OUT, ((10.0, -20.0), (30.0, -20.0), (30.0, 10.0), (10.0, 10.0)))]
    m = 4.0
    p = _planner(shapes, m)
    path = p.path((0.0, 0.0), (40.0, 40.0))
    assert path == [pytest.approx((10.0 - m, 10.0 + m)), (40.0, 40.0)]
    assert _length((0.0, 0.0), path) == pytest.approx(math.hypot(6.0, 14.0) + math.hypot(34.0, 26.0))
    # closest to the fence: the corner (10, 10) from the first leg's line, |6 10 - 14 10| / sqrt(232)
    assert _clearance((0.0, 0.0), path, shapes) == pytest.approx(80.0 / math.sqrt(232.0), abs=1e-3)
    assert p.path((0.0, 20.0), (40.0, 30.0)) == [(40.0, 30.0)]


def test_through_a_concave_inclusion_zone():
    """An L-shaped inclusion zone: (80, 20) to (20, 80) bends at the reflex corner (40, 40) moved
    in by the margin to (40 - m, 40 - m); legs of sqrt(45^2 + 15^2) each for m = 5."""
    ell = ((0.0, 0.0), (100.0, 0.0), (100.0, 40.0), (40.0, 40.0), (40.0, 100.0), (0.0, 100.0))
    shapes = [FenceShape(POLY_IN, ell)]
    path = _planner(shapes, 5.0).path((80.0, 20.0), (20.0, 80.0))
    assert path == [pytest.approx((35.0, 35.0)), (20.0, 80.0)]
    assert _length((80.0, 20.0), path) == pytest.approx(2 * math.hypot(45.0, 15.0))
    assert _clearance((80.0, 20.0), path, shapes) >= 5.0 - 1e-6


def test_circle_and_sharp_corner_margins():
    """A grown exclusion circle is the 8-gon around radius r + m; an inclusion circle the 8-gon
    inside r - m; a 30 deg corner (miter m / sin 15 deg = 3.9 m > 2 m) is cut by two vertices at
    the margin, on the shifted edges."""
    out = np.asarray(circle_polygon((3.0, 4.0), 20.0, 5.0, inclusion=False))
    assert np.hypot(out[:, 0] - 3.0, out[:, 1] - 4.0) == pytest.approx([25.0 / math.cos(math.pi / 8)] * 8)
    inc = np.asarray(circle_polygon((0.0, 0.0), 20.0, 5.0, inclusion=True))
    assert np.hypot(*inc.T) == pytest.approx([15.0] * 8)
    apex_half = math.radians(15.0)
    tri = ((0.0, 0.0), (100.0, -100.0 * math.tan(apex_half)), (100.0, 100.0 * math.tan(apex_half)))
    m = 2.0
    grown = grow_polygon(tri, m, inclusion=False)
    assert len(grown) == 4   # the apex bevelled, the two 75 deg corners mitred
    bevel = [p for p in grown if p[0] < 50.0]
    assert len(bevel) == 2
    for x, y in bevel:
        assert x == pytest.approx(-m)   # the bevel: square to the bisector (the x axis), m from the apex
        # on an edge shifted by m: distance m from the line through the apex at +-15 deg
        assert abs(-math.sin(apex_half) * x + math.cos(apex_half) * abs(y)) == pytest.approx(m)


def test_the_avoid_fence_used_by_px4s_test_flies_clear():
    """PX4's multicopter_mission_geofence_avoid fence, in the core frame (x East, y North): an
    exclusion circle and polygon inside an inclusion polygon; from its third waypoint the direct
    return cuts the polygon's corner (-288.8, -96.5); the path keeps QP_GF_AVOID_MRG clear."""
    shapes = [FenceShape(CIRCLE_OUT, ((-206.8, -271.8),), 111.05),
              FenceShape(POLY_OUT, ((-660.9, 150.4), (-164.0, 93.1), (-102.2, -109.4), (-288.8, -96.5))),
              FenceShape(POLY_IN, ((-797.1, 249.2), (-12.2, 244.0), (480.9, -556.0), (-564.9, -455.1)))]
    p = _planner(shapes, 10.0)
    start = (-380.7, -365.2)
    assert _clearance(start, [(0.0, 0.0)], shapes) < 0.0   # the straight return breaches
    path = p.path(start, (0.0, 0.0))
    assert len(path) >= 2 and path[-1] == (0.0, 0.0)
    assert _clearance(start, path, shapes) >= 10.0 - 0.01
    assert _length(start, path) < 1.15 * math.dist(start, (0.0, 0.0))


def test_no_way_and_a_breached_start():
    """Too many vertices for GF_AVOID_NODES: no graph, no path (the return flies direct). A start
    inside an exclusion zone leaves it and then goes round the rest."""
    shapes = [FenceShape(POLY_OUT, SQUARE), FenceShape(CIRCLE_OUT, ((40.0, 0.0),), 8.0)]
    assert _planner(shapes, 2.0, nodes=11).path((-30.0, 0.0), (60.0, 0.0)) is None
    p = _planner(shapes, 2.0)
    assert p.status == "ok" and len(p.nodes) == 12
    path = p.path((0.0, 0.0), (60.0, 0.0))   # from the square's centre: a breach
    assert path[-1] == (60.0, 0.0) and len(path) >= 2
    assert _clearance(path[0], path[1:], shapes) >= 2.0 - 1e-6   # clear once out of the square


_star = st.tuples(st.floats(-80, 80), st.floats(-80, 80),
                  st.lists(st.tuples(st.floats(5, 30), st.floats(0, 2 * math.pi)), min_size=3, max_size=7))


def _star_polygon(cx, cy, spokes):
    """A polygon star-shaped about (cx, cy) [m] (its vertices by angle)."""
    spokes = sorted(spokes, key=lambda v: v[1])
    return FenceShape(POLY_OUT, tuple((cx + r * math.cos(a), cy + r * math.sin(a)) for r, a in spokes))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.lists(_star, min_size=1, max_size=4), st.sampled_from([0.0, 3.0, 8.0]),
       st.tuples(st.floats(-120, 120), st.floats(-120, 120)), st.tuples(st.floats(-120, 120), st.floats(-120, 120)))
def test_any_path_found_keeps_the_margin(stars, margin, start, dest):
    """Exclusion polygons inside an inclusion square, both ends clear of the fence by the margin:
    the path found keeps the margin all along (or the planner refuses a zone that crosses itself)."""
    shapes = [FenceShape(POLY_IN, ((-130.0, -130.0), (130.0, -130.0), (130.0, 130.0), (-130.0, 130.0)))]
    shapes += [_star_polygon(*s) for s in stars]
    if min(_clearance(start, [start], shapes, 2), _clearance(dest, [dest], shapes, 2)) < margin:
        return
    p = _planner(shapes, margin)
    path = p.path(start, dest)
    if path is None:
        assert p.status == "degenerate zone"
        return
    assert path[-1] == pytest.approx(dest)
    assert _clearance(start, path, shapes, 100) >= margin - 1e-3


def _oracle(p: FencePlanner) -> FencePlanner:
    """A copy of `p` whose graph is made by the definition, one node or pair at a time: a node
    is usable when every other grown zone allows it (`Zone.allows`), two usable nodes see each
    other when `_sees` says so (the planner before the pairs were tested together, batched and
    culled by bounding boxes)."""
    q = FencePlanner()
    q.zones, q.nodes, q.status, q._key = p.zones, p.nodes, p.status, p._key
    grown = [(z.grown, z) for z in p.zones]
    q._usable = [all(z.allows(poly, x, y) or poly is own for poly, z in grown)
                 for own, (x, y) in ((z.grown, n) for z in p.zones for n in z.grown)]
    q._edges = [[] for _ in range(len(p.nodes))]
    for a in range(len(p.nodes)):
        for b in range(a + 1, len(p.nodes)):
            if q._usable[a] and q._usable[b] and _sees(p.nodes[a], p.nodes[b], grown):
                w = float(np.linalg.norm(p.nodes[a] - p.nodes[b]))
                q._edges[a].append((b, w))
                q._edges[b].append((a, w))
    return q


def _many_stars(n_vertices: int, seed: int):
    """An inclusion square [-300, 300] m and exclusion stars of 4-8 vertices on a grid, at most
    `n_vertices` in all (grown: as many nodes)."""
    rng = np.random.default_rng(seed)
    shapes = [FenceShape(POLY_IN, ((-300.0, -300.0), (300.0, -300.0), (300.0, 300.0), (-300.0, 300.0)))]
    left, k = n_vertices - 4, 0
    while left >= 4:
        n = min(int(rng.integers(4, 9)), left)
        left -= n
        cx, cy = -220.0 + 110.0 * (k % 5) + rng.uniform(-15, 15), -220.0 + 110.0 * (k // 5) + rng.uniform(-15, 15)
        k += 1
        spokes = [(rng.uniform(12.0, 40.0), 2 * math.pi * i / n + rng.uniform(-0.2, 0.2)) for i in range(n)]
        shapes.append(_star_polygon(cx, cy, spokes))
    return shapes


@pytest.mark.parametrize("n_vertices, seed, margin", [(16, 1, 5.0), (48, 2, 10.0), (96, 3, 5.0), (96, 4, 0.0)])
def test_the_graph_and_paths_are_those_of_the_definition(n_vertices, seed, margin):
    """The batched, culled visibility test gives the graph of the one-pair-at-a-time definition
    (usable nodes, edges and their lengths) and the same paths, over random fences of 16 to 96
    vertices (ends on the grid's free lanes and random)."""
    shapes = _many_stars(n_vertices, seed)
    p = _planner(shapes, margin, 200)
    assert p.status == "ok"
    p.advance(p.pending)
    q = _oracle(p)
    assert list(p._usable) == q._usable
    assert [sorted(e) for e in p._edges] == [sorted((b, pytest.approx(w, rel=1e-15)) for b, w in e) for e in q._edges]
    rng = np.random.default_rng(seed)
    ends = [((-275.0, -275.0), (275.0, 275.0)), ((-275.0, 275.0), (275.0, -275.0))]
    ends += [tuple(map(tuple, rng.uniform(-290, 290, (2, 2)))) for _ in range(30)]
    for start, dest in ends:
        assert p.path(start, dest) == q.path(start, dest)


def test_the_graph_is_built_a_share_per_boundary():
    """update_fence only prepares: no pair is checked until `advance`, which checks the pairs in
    their order, as many as asked; cut in any way, the graph is the one checked in one go; a
    path asked early finishes the graph first."""
    shapes = _many_stars(96, 3)
    p = _planner(shapes, 5.0, 200)
    n = len(p.nodes)
    assert n >= 96 and p.pending == int(np.sum(p._usable)) * (int(np.sum(p._usable)) - 1) // 2
    assert sum(map(len, p._edges)) == 0
    whole = _planner(shapes, 5.0, 200)
    whole.advance(whole.pending)
    assert whole.pending == 0
    total = p.pending
    p.advance(7)
    assert p.pending == total - 7
    while p.pending:
        p.advance(PAIRS_PER_BOUNDARY)
    assert p._edges == whole._edges
    early = _planner(shapes, 5.0, 200)
    early.advance(100)
    assert early.path((-275.0, -275.0), (275.0, 275.0)) == whole.path((-275.0, -275.0), (275.0, 275.0))
    assert early.pending == 0 and early._edges == whole._edges


def test_a_64_vertex_fence_upload_leaves_the_graph_to_the_boundaries():
    """In the lockstep vehicle: the upload's answer (MISSION_ACK) does not wait on the graph of a
    64-gon exclusion zone (the largest fence PX4 stores, MAX_FENCE_ITEMS); the boundaries after
    it check PAIRS_PER_BOUNDARY pairs each, the 2,016 pairs in ceil(2016 / 256) = 8 boundaries."""
    d = Driver({"GF_AVOID_NODES": 100})
    d.run(0.3)
    ring = [(60.0 + 30.0 * math.cos(2 * math.pi * i / 64), 30.0 * math.sin(2 * math.pi * i / 64)) for i in range(64)]
    items = [_fence_item(d, i, POLY_OUT, n, e, 64.0) for i, (n, e) in enumerate(ring)]
    assert _ack(d, items).type == M.MAV_MISSION_ACCEPTED
    planner = d.vehicle.navigator.fence_planner
    assert planner.status == "ok" and len(planner.nodes) == 64
    assert planner.pending == 64 * 63 // 2
    boundaries = 0
    while planner.pending:
        d.run(0.01)
        boundaries += 1
    assert boundaries == math.ceil(64 * 63 / 2 / PAIRS_PER_BOUNDARY)


# -- flown in the lockstep vehicle ------------------------------------------------------------
def _flight_home_behind_a_wall(nodes: int):
    """A 40 m wide exclusion wall 20-30 m north of home, the vehicle 50 m north of it: RTL at
    5 m. The ground-truth positions north of 10 m are sampled every 0.1 s."""
    d = Driver({"GF_ACTION": 1, "GF_AVOID_NODES": nodes, "RTL_RETURN_ALT": 5.0})
    d.run(0.3)
    wall = [_fence_item(d, i, POLY_OUT, n, e, 4.0) for i, (n, e) in
            enumerate(((20.0, -20.0), (20.0, 20.0), (30.0, 20.0), (30.0, -20.0)))]
    assert _ack(d, wall).type == M.MAV_MISSION_ACCEPTED
    planner = d.vehicle.navigator.fence_planner
    assert (planner.status, len(planner.nodes)) == ("ok" if nodes else "no fence", 4 if nodes else 0)   # at upload
    hover(d, 5.0)
    d.vehicle.params.set("GF_ACTION", 0)   # flying over the wall to get behind it
    lat, lon, _ = d.vehicle.origin.to_global(0.0, 50.0, 0.0)
    d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
                                         0, 0, -1, 1, 0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), 5.0))
    d.run_until(lambda: d.vehicle.position[1] > 49.7 and max(map(abs, d.vehicle.velocity)) < 0.1, 60)
    d.vehicle.params.set("GF_ACTION", 1)
    d.out.clear()
    d.breaches_before = d.vehicle.navigator.geofence.breaches
    assert d.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0].result == M.MAV_RESULT_ACCEPTED
    inside = []
    t0 = d.t
    while d.vehicle.armed and d.t - t0 < 120:
        d.run(0.1)
        x, y, _ = d.vehicle.position
        if -20.0 < x < 20.0 and 20.0 < y < 30.0:
            inside.append((round(x, 1), round(y, 1)))
    return d, inside


def test_rtl_goes_round_an_exclusion_zone():
    """The return leaves the wall QP_GF_AVOID_MRG (10 m) clear: over its grown corners
    (+-30 m east, 40 and 10 m north), no position inside, landed at home."""
    d, inside = _flight_home_behind_a_wall(100)
    assert not d.vehicle.armed and inside == []
    path = d.vehicle.navigator.rtl_path
    side = math.copysign(1.0, path[0][0])   # either way round: the same length
    assert path[:2] == [pytest.approx((side * 30.0, 40.0), abs=0.01), pytest.approx((side * 30.0, 10.0), abs=0.01)]
    assert math.hypot(*d.vehicle.position[:2]) < 1.0
    assert "RTL: around the geofence, 2 waypoints" in _said(d)
    assert d.vehicle.navigator.geofence.breaches == d.breaches_before


@pytest.mark.slow
def test_rtl_without_avoidance_flies_through():
    """GF_AVOID_NODES 0: the return flies straight through the wall (PX4's direct return)."""
    d, inside = _flight_home_behind_a_wall(0)
    assert len(inside) > 5 and not d.vehicle.armed
    assert d.vehicle.navigator.geofence.breaches == d.breaches_before + 1
