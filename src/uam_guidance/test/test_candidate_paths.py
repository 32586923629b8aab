"""Candidate paths (Alg. 1): count, order, disjointness, closures, sub-cells, tubes."""

import math

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig
from uam_guidance.candidate_paths import candidate_paths, RoutingGraph
from uam_guidance.planner import make_planner

R = 250.0


def _path_length(airspace, origin, destination, cand):
    pts = np.vstack([origin, cand.waypoints, destination])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _node_path_weight(graph, cand):
    nodes = cand.nodes
    return sum(float(np.linalg.norm(graph.node_position[a] - graph.node_position[b]))
               for a, b in zip(nodes[:-1], nodes[1:]))


def _intermediate_regions(graph, cand):
    regions = {int(graph.node_region[u]) for u in cand.nodes[1:-1]}
    return regions - {int(graph.node_region[cand.nodes[0]]),
                      int(graph.node_region[cand.nodes[-1]])}


def _in_closed_interior(airspace, points, margin_m=1e-3):
    """Independent check: whether each point is strictly inside a closed hexagon or sub-cell."""
    z = np.asarray(points)[:, 2]
    points = np.asarray(points)[:, :2]
    sample_layer = np.full(len(points), -1)
    for j in range(airspace.n_layers):
        in_band = (z >= airspace.layer_z_min_m[j] - 1e-9) & (z <= airspace.layer_z_max_m[j] + 1e-9)
        sample_layer[in_band] = j
    normals = np.array([[math.cos(math.radians(60 * s)), math.sin(math.radians(60 * s))]
                        for s in range(6)])
    out = np.zeros(len(points), dtype=bool)
    for rid in range(airspace.n_regions):
        rel = points - airspace.centres[rid, :2]
        inside_hex = (airspace.apothem_m - rel @ normals.T).min(axis=1) > margin_m
        inside_hex &= sample_layer == airspace.region_layer[rid]
        if airspace.closed_regions[rid]:
            out |= inside_hex
            continue
        for s in np.flatnonzero(airspace.closed_subcells[rid]):
            tri = airspace.subcell_vertices(rid, s)[:, :2]
            inside = inside_hex.copy()
            for a, b in ((0, 1), (1, 2), (2, 0)):       # counter-clockwise triangle
                e = tri[b] - tri[a]
                w = points - tri[a]
                inside &= (e[0] * w[:, 1] - e[1] * w[:, 0]) / np.linalg.norm(e) > margin_m
            out |= inside
    return out


def _polyline_samples(waypoints, spacing_m=2.0):
    pts = []
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        n = max(2, int(np.linalg.norm(b - a) / spacing_m) + 1)
        t = np.linspace(0, 1, n)[:, None]
        pts.append(a + t * (b - a))
    return np.vstack(pts)


@pytest.fixture
def air():
    return Airspace(AirspaceConfig())


def test_at_most_six_shortest_first_disjoint(air):
    graph = RoutingGraph(air)
    for o in range(19):
        for d in range(19):
            cands = candidate_paths(graph, o, d)
            assert 1 <= len(cands) <= 6
            weights = [_node_path_weight(graph, c) for c in cands]
            assert np.all(np.diff(weights) >= -1e-6)
            seen = set()
            for c in cands:
                inter = _intermediate_regions(graph, c)
                assert not inter & seen, (o, d)
                seen |= inter
                assert c.nodes[0] == o and c.nodes[-1] == d
                np.testing.assert_array_equal(c.waypoint_regions, list(c.nodes[1:-1]))
            if o == d or air.neighbour_table[o].tolist().count(d):
                assert len(cands) == 1 and cands[0].waypoints.shape == (0, 3)


def test_shortest_candidate_is_a_graph_shortest_path(air):
    import networkx as nx
    graph = RoutingGraph(air)
    for o, d in [(13, 7), (10, 16), (8, 14), (0, 15)]:
        first = candidate_paths(graph, o, d)[0]
        expected = nx.shortest_path_length(air.graph, o, d, weight='weight')
        assert _node_path_weight(graph, first) == pytest.approx(expected)
    # Across the network (R13 -> R7) the six candidates are the corridor and detours.
    cands = candidate_paths(graph, 13, 7)
    assert [len(c.cost_regions) for c in cands][0] == 3      # R4, R0, R1
    np.testing.assert_array_equal(cands[0].cost_regions, [4, 0, 1])
    assert len(cands) >= 3


def test_never_through_closed_region(air):
    air.set_region_closed([0, 1, 4])
    graph = RoutingGraph(air)
    for o in range(19):
        for d in range(19):
            if o in (0, 1, 4) or d in (0, 1, 4):
                assert candidate_paths(graph, o, d) == []
                continue
            for c in candidate_paths(graph, o, d):
                assert not {0, 1, 4} & set(c.waypoint_regions.tolist())


def test_no_open_path_gives_no_candidate(air):
    # Close the ring around R0 (ring 1): the centre is cut off.
    air.set_region_closed([1, 2, 3, 4, 5, 6])
    graph = RoutingGraph(air)
    assert candidate_paths(graph, 0, 10) == []
    assert candidate_paths(graph, 10, 16)          # ring 2 still connects around


def test_tube_used_between_layers():
    air = Airspace(AirspaceConfig.two_layer())
    graph = RoutingGraph(air)
    for o, d in [(13, 26), (0, 19), (10, 35), (7, 30)]:
        cands = candidate_paths(graph, o, d)
        assert cands
        for c in cands:
            layers = air.region_layer[list(c.nodes)]
            assert layers[0] != layers[-1]
            hops = [(a, b) for a, b in zip(c.nodes[:-1], c.nodes[1:])
                    if air.region_layer[a] != air.region_layer[b]]
            assert len(hops) >= 1
            for a, b in hops:
                assert tuple(sorted((a, b))) in {(10, 29), (16, 35)}
            # The tube is flown vertically: both ends are waypoints at the same x, y.
            for k in range(len(c.waypoints) - 1):
                if c.waypoint_regions[k] in (10, 16) and c.waypoint_regions[k + 1] in (29, 35) \
                        or c.waypoint_regions[k] in (29, 35) \
                        and c.waypoint_regions[k + 1] in (10, 16):
                    np.testing.assert_allclose(c.waypoints[k, :2], c.waypoints[k + 1, :2])
    # R10 -> R29 directly through the tube: the two tube ends are the waypoints.
    c = candidate_paths(graph, 10, 29)[0]
    np.testing.assert_array_equal(c.waypoint_regions, [10, 29])


def test_subcells_route_through_open_part(air):
    # The northern sub-cells of R0 (facing R2 and R3) are closed; the rest of R0 stays usable.
    origin, destination = air.centres[13], air.centres[7]
    air.set_subcells_closed(0, [1, 2])
    graph = RoutingGraph(air)
    assert graph.partial[0] and not graph.partial[1]
    first = candidate_paths(graph, 13, 7)[0]
    np.testing.assert_array_equal(first.cost_regions, [4, 0, 1])
    # Through R0 via the southern sub-cells' centroids 3, 4, 5, 0, never the centre.
    in_r0 = first.waypoints[first.waypoint_regions == 0]
    np.testing.assert_allclose(in_r0, air.subcell_centroids[0, [3, 4, 5, 0]])
    assert not air.segment_cuts_closed(
        np.vstack([origin, first.waypoints]), np.vstack([first.waypoints, destination])).any()
    partial_length = _path_length(air, origin, destination, first)
    # Closing the whole hexagon instead wastes airspace: the best path is longer.
    air.set_subcells_closed(0, [1, 2], closed=False)
    air.set_region_closed([0])
    whole = candidate_paths(RoutingGraph(air), 13, 7)[0]
    assert 0 not in whole.cost_regions.tolist()
    assert _path_length(air, origin, destination, whole) > partial_length + 100.0


def test_all_subcells_closed_is_a_closed_region(air):
    air.set_subcells_closed(0, range(6))
    graph = RoutingGraph(air)
    assert graph.blocked[0] and not graph.partial[0]
    for c in candidate_paths(graph, 4, 1):
        assert 0 not in c.waypoint_regions.tolist()


@pytest.mark.parametrize('seed', range(6))
def test_planned_paths_never_cross_closed_subcells(seed):
    air = Airspace(AirspaceConfig())
    rng = np.random.default_rng(seed)
    for rid in rng.choice(19, 6, replace=False):
        air.set_subcells_closed(int(rid), rng.choice(6, int(rng.integers(1, 4)), replace=False))
    air.set_region_closed([int(rng.integers(19))])
    planner = make_planner('fast', air)
    n = 40
    pts = []
    while len(pts) < 2 * n:
        p = np.c_[rng.uniform(-1100, 1100, (200, 2)), np.full(200, 500.0)]
        p = p[air.is_inside(p) & ~air.is_blocked(p)]
        pts.extend(p.tolist())
    pts = np.array(pts[:2 * n])
    result = planner.plan(np.arange(n), pts[:n], pts[n:])
    assert len(result.paths) + len(result.failures) == n
    assert len(result.paths) >= n // 2
    for aid, path in result.paths.items():
        samples = _polyline_samples(path.waypoints)
        assert not _in_closed_interior(air, samples).any(), aid
        assert not air.segment_cuts_closed(path.waypoints[:-1], path.waypoints[1:]).any()


@pytest.mark.parametrize('seed', range(3))
def test_two_layer_paths_with_partial_tube_ends_stay_open(seed):
    air = Airspace(AirspaceConfig.two_layer())
    rng = np.random.default_rng(50 + seed)
    air.set_subcells_closed(10, [0, 1])
    air.set_subcells_closed(29, [3])
    air.set_subcells_closed(35, rng.choice(6, 2, replace=False))
    for rid in rng.choice(38, 5, replace=False):
        air.set_subcells_closed(int(rid), rng.choice(6, 2, replace=False))
    planner = make_planner('fast', air)
    n = 30
    pts = []
    while len(pts) < 2 * n:
        p = np.c_[rng.uniform(-1100, 1100, (200, 2)), rng.choice([400.0, 600.0], 200)]
        p = p[air.is_inside(p) & ~air.is_blocked(p)]
        pts.extend(p.tolist())
    pts = np.array(pts[:2 * n])
    o, d = pts[:n], pts[n:]
    d[:, 2] = np.where(o[:, 2] == 400.0, 600.0, 400.0)      # every flight changes layer
    result = planner.plan(np.arange(n), o, d)
    assert len(result.paths) >= n // 2
    # Only points in closed cells, or cut off by closed sub-cells around them, may fail.
    assert all('closed sub-cell' in why or 'no open path' in why
               for why in result.failures.values())
    for aid, path in result.paths.items():
        samples = _polyline_samples(path.waypoints)
        assert not _in_closed_interior(air, samples).any(), aid
        tubes = {10, 29, 16, 35}
        assert tubes & set(path.region_ids.tolist())
