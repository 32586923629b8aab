"""Candidate paths (Alg. 1): count, order, disjointness, closures, sub-cells, tubes."""

import math

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig
from uam_guidance.candidate_paths import candidate_paths, CandidateCache, RoutingGraph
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


@pytest.mark.parametrize('tube_foot', [False, True])
def test_tube_used_between_layers(tube_foot):
    air = Airspace(AirspaceConfig.two_layer())
    graph = RoutingGraph(air)
    for o, d in [(13, 26), (0, 19), (10, 35), (7, 30)]:
        cands = candidate_paths(graph, o, d, tube_foot_waypoints=tube_foot)
        assert cands
        for c in cands:
            layers = air.region_layer[list(c.nodes)]
            assert layers[0] != layers[-1]
            hops = [(a, b) for a, b in zip(c.nodes[:-1], c.nodes[1:])
                    if air.region_layer[a] != air.region_layer[b]]
            assert len(hops) >= 1
            for a, b in hops:
                assert tuple(sorted((a, b))) in {(10, 29), (16, 35)}
            # A tube between intermediate regions is flown vertically: both ends are waypoints
            # at the same x, y.
            for k in range(len(c.waypoints) - 1):
                if c.waypoint_regions[k] in (10, 16) and c.waypoint_regions[k + 1] in (29, 35) \
                        or c.waypoint_regions[k] in (29, 35) \
                        and c.waypoint_regions[k + 1] in (10, 16):
                    np.testing.assert_allclose(c.waypoints[k, :2], c.waypoints[k + 1, :2])
            # A tube at the origin region: its foot is a waypoint only with tube_foot.
            if air.region_layer[c.nodes[1]] != air.region_layer[c.nodes[0]]:
                assert (c.waypoint_regions[0] == c.nodes[0]) == tube_foot
                assert c.waypoint_regions[int(tube_foot)] == c.nodes[1]
    # R10 -> R29 directly through the tube: the two tube ends are the waypoints with tube_foot,
    # none without (origin and destination lie in the tube's column: eq. 2 has no waypoint).
    c = candidate_paths(graph, 10, 29, tube_foot_waypoints=tube_foot)[0]
    np.testing.assert_array_equal(c.waypoint_regions, [10, 29] if tube_foot else [])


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


def _reference_dijkstra(graph, source, target, removed):
    """Plain Dijkstra popping (distance, node id) lexicographically, relaxing on > 1e-9 m."""
    import heapq
    if source == target:
        return [source]
    dist, prev, done, heap = {source: 0.0}, {}, set(), [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        if u == target:
            path = [u]
            while u in prev:
                u = prev[u]
                path.append(u)
            return path[::-1]
        done.add(u)
        for v, w in graph.adjacency[u]:
            if v in removed or v in done:
                continue
            if d + w < dist.get(v, np.inf) - 1e-9:
                dist[v], prev[v] = d + w, u
                heapq.heappush(heap, (d + w, v))
    return None


def _reference_cost_data(graph, path, tube_foot=False):
    """Waypoint nodes, pass-by regions and in-region distances of a node path, per the
    CandidatePath docstring, in plain Python.
    """
    inner = list(path[1:-1])
    if len(path) >= 2 and tube_foot:
        if (min(path[0], path[1]), max(path[0], path[1])) in graph.tube_edges:
            inner.insert(0, path[0])
        if (min(path[-2], path[-1]), max(path[-2], path[-1])) in graph.tube_edges:
            inner.append(path[-1])
    waypoints = graph.node_position[inner] if inner else np.zeros((0, 3))
    regions = [int(graph.node_region[u]) for u in inner]
    groups = []
    for k, r in enumerate(regions):
        if groups and groups[-1][0] == r:
            groups[-1][1].append(k)
        else:
            groups.append((r, [k]))
    group_of = {k: g for g, (_, members) in enumerate(groups) for k in members}
    dist = [0.0] * len(groups)
    legs = np.linalg.norm(np.diff(waypoints, axis=0), axis=1) if len(inner) > 1 else []
    for k, length in enumerate(legs):
        dist[group_of[k]] += 0.5 * length
        dist[group_of[k + 1]] += 0.5 * length
    keep = [True] * len(groups)
    if groups and groups[0][0] == graph.node_region[path[0]]:
        keep[0] = False
    if groups and groups[-1][0] == graph.node_region[path[-1]]:
        keep[-1] = False
    return (inner, [groups[g][0] for g in range(len(groups)) if keep[g]],
            [dist[g] for g in range(len(groups)) if keep[g]],
            bool(groups and keep[0]), bool(groups and keep[-1]))


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_kernels_equal_a_plain_dijkstra_and_the_cost_rules(seed):
    """The A*-explored search gives the plain Dijkstra's path node for node (ties included),
    and the candidate data are the documented ones, on random airspaces with closed regions,
    closed sub-cells (sub-cell routing nodes) and tubes.
    """
    from uam_common.airspace import LayerConfig
    rng = np.random.default_rng(seed)
    compared = 0
    for _ in range(6):
        rings = int(rng.integers(1, 5))
        per = 1 + 3 * rings * (rings + 1)
        two = bool(rng.random() < 0.6)
        layers = (LayerConfig(400, 400, 400),) + ((LayerConfig(600, 600, 600),) if two else ())
        tubes = tuple((int(t), int(t) + per) for t in rng.choice(per, 3, replace=False)) \
            if two else ()
        air = Airspace(AirspaceConfig(rings=rings, layers=layers, tubes=tubes))
        air.set_region_closed(rng.choice(air.n_regions, 2, replace=False))
        for r in rng.choice(air.n_regions, 3, replace=False):
            air.set_subcells_closed(int(r), rng.choice(6, int(rng.integers(1, 6)), replace=False))
        graph = RoutingGraph(air)
        open_nodes = np.flatnonzero(~graph.blocked)
        for trial in range(40):
            o, d = (int(x) for x in rng.choice(open_nodes, 2))
            tube_foot = trial % 2 == 1
            cands = candidate_paths(graph, o, d, tube_foot_waypoints=tube_foot)
            removed = set(np.flatnonzero(graph.blocked).tolist()) - {o}
            expected = []
            while len(expected) < 6:
                path = _reference_dijkstra(graph, o, d, removed)
                if path is None:
                    break
                expected.append(path)
                inter = {int(graph.node_region[u]) for u in path[1:-1]} - {
                    int(graph.node_region[o]), int(graph.node_region[d])}
                if not inter:
                    break
                for r in inter:
                    removed.update(graph.nodes_of_region(r))
            assert [list(c.nodes) for c in cands] == expected
            for c, path in zip(cands, expected):
                inner, regions, dist, first, last = _reference_cost_data(graph, path, tube_foot)
                np.testing.assert_array_equal(c.waypoints,
                                              graph.node_position[inner].reshape(-1, 3))
                assert c.cost_regions.tolist() == regions
                assert c.inner_distance_m.tolist() == dist          # bit for bit
                assert (c.first_leg_to_cost, c.last_leg_to_cost) == (first, last)
            compared += len(cands)
    assert compared > 300


def test_prefetched_pairs_survive_pruning_until_released(air):
    n = air.n_regions
    cache = CandidateCache(air, max_pairs=4, threads=1)

    def ask(origins):
        origins = np.asarray(origins)
        hits, misses = cache.hits, cache.misses
        rows = cache.lookup(origins, (origins + 5) % n)
        return cache.hits - hits, cache.misses - misses, rows

    reference = {o: cache.get(o, (o + 5) % n) for o in (0, 1)}
    cache = CandidateCache(air, max_pairs=4, threads=1)
    assert cache.prefetch(np.array([0, 1, 1]), np.array([5, 6, 6])) == 2
    assert cache.prefetch(np.array([1]), np.array([6])) == 0        # held already
    for k in range(2, 10):
        ask([k])                         # past max_pairs: every lookup prunes the store
        assert cache.store.n_pairs <= 4
    assert ask([0, 1])[:2] == (2, 0)     # the prefetched pairs were kept, and are hits
    for o in (0, 1):                     # and are the candidates computed on demand
        got = cache.get(o, (o + 5) % n)
        assert [c.nodes for c in got] == [c.nodes for c in reference[o]]
    cache.prefetch(np.array([2]), np.array([7]), release_earlier=True)
    for k in range(3, 10):
        ask([k])
    assert ask([0])[:2] == (0, 1)        # released, then pruned: computed again
    assert ask([2])[:2] == (1, 0)        # the new round's pair is still held
