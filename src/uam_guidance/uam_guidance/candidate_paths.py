"""Candidate paths (paper Algorithm 1) on the open part of the airspace.

Routing graph. Alg. 1 runs on the region graph weighted by centroid distance. To honour closed
triangular sub-cells (paper 3.2.3) while still using the open part of a hexagon, a region with
some (not all) sub-cells closed ("partial") is represented by its six sub-cell nodes instead of
one region node:

* node r (0 <= r < R) is region r, placed at its centroid;
* node R + 6 r + s is sub-cell s of region r, placed at the sub-cell's centroid.

Edges: between adjacent regions a, b (b in direction 60 s of a) the edge joins the node of a that
faces b (a itself, or sub-cell s of a if a is partial) and the node of b that faces a (b, or
sub-cell (s + 3) % 6). Inside a partial region, neighbouring sub-cells are joined. Tubes join the
nodes of their two regions (same sub-cell index when both ends are partial). Weights are centroid
distances [m]. Closed regions and closed sub-cells are blocked nodes.

Every straight leg between consecutive waypoints then stays inside open space (closures of the
legs' end cells), because each leg lies in a convex union of open cells: two adjacent
triangles of one hexagon, two facing triangles of adjacent hexagons (a rhombus), a hexagon
and the facing triangle of its neighbour, or a hexagon and its neighbour's centre (the segment
from any point of a hexagon to an adjacent centre crosses only that hexagon and the
neighbour's facing triangle). The one exception, a path with no waypoint between two
adjacent regions, is checked exactly and given the destination node as a waypoint when the
straight leg would cut a closed cell.

Alg. 1 as built: shortest path from the origin node to the destination node, remove the nodes
of its intermediate regions (every region on it other than the origin's and the destination's),
repeat; at most ``max_candidates`` paths, shortest first. The loop also stops after a path that
has no intermediate region (removing nothing would find it again), so an origin and a
destination in the same or adjacent regions get a single candidate.

Waypoints are eq. 2's: the centroids of the intermediate regions R_{i,1}..R_{i,m_i} ("p^w_{i,j}
is the centroid of region R_{i,j}, for all j = 1..m_i", Alg. 1), never the origin's or the
destination's region. A path that climbs at its origin region (its first edge is a tube) thus
flies from the origin straight to the tube's head, and one that descends into its destination
region flies from the tube's head to the destination: both legs lie in the tube's hexagonal
column (the origin is inside the foot's hexagon), and the avoidance agents fly the vertical part
first (docs/simulator.md), so the layer change still happens in the tube. With
``tube_foot_waypoints`` (the behaviour before, selectable) such a path also gets the foot
region's centroid as a waypoint, so that every aircraft using the tube first converges on its
foot centroid.

The shortest path is a Dijkstra search's with ties by node id; it and the candidate data are
computed in numba for many pairs at once (candidate_kernels.py), and kept in a
``CandidateStore`` by ``CandidateCache``.
"""

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import os

import numpy as np

from uam_common.airspace import Airspace, ring_axial_coordinates
from uam_guidance import candidate_kernels as kernels

MAX_CANDIDATES = 6


@dataclass(frozen=True)
class CandidatePath:
    """One candidate path between two routing nodes (origin and destination excluded).

    Attributes:
        nodes: routing-graph nodes from the origin node to the destination node.
        waypoints: (n, 3) intermediate waypoints at the layers' reference altitude [m].
        waypoint_regions: (n,) region id of each waypoint.
        cost_regions: (m,) pass-by regions used by the cost (consecutive waypoints of one region
            collapsed; the leading origin-region and trailing destination-region groups left out,
            as in the paper's Alg. 3, whose pass-by regions are R_{i,1}..R_{i,m_i}).
        inner_distance_m: (m,) in-region path length of each cost region from the legs between
            waypoints (each leg split half and half between its two ends' regions) [m].
        first_leg_to_cost: half of the leg origin -> waypoints[0] belongs to cost_regions[0].
        last_leg_to_cost: half of the leg waypoints[-1] -> destination belongs to
            cost_regions[-1].
        length_m: length of the legs between waypoints [m] (without the first and last leg).
        check_direct: no waypoint and origin/destination regions differ: the planner checks the
            straight leg against closed cells and may insert ``fallback_waypoint``.
        fallback_waypoint: (3,) the destination node's position [m].
        fallback_region: region of ``fallback_waypoint``.
    """

    nodes: tuple
    waypoints: np.ndarray
    waypoint_regions: np.ndarray
    cost_regions: np.ndarray
    inner_distance_m: np.ndarray
    first_leg_to_cost: bool
    last_leg_to_cost: bool
    length_m: float
    check_direct: bool
    fallback_waypoint: np.ndarray
    fallback_region: int


class RoutingGraph:
    """Snapshot of the open airspace as a routing graph (see the module docstring).

    Attributes:
        version: the airspace status_version this graph was built from.
        node_position: (R + 6 R, 3) node positions [m].
        node_region: (R + 6 R,) region of every node.
        blocked: (R + 6 R,) bool, nodes that cannot be entered.
        partial: (R,) bool, regions represented by their sub-cell nodes.
    """

    def __init__(self, airspace: Airspace):
        self.airspace = airspace
        self.version = airspace.status_version
        n = airspace.n_regions
        self.n_regions = n
        self.partial = airspace.region_partial().copy()
        blocked_region = airspace.region_blocked()
        n_nodes = n + 6 * n
        self.node_position = np.concatenate(
            [airspace.centres, airspace.subcell_centroids.reshape(-1, 3)])
        self.node_region = np.concatenate(
            [np.arange(n), np.repeat(np.arange(n), 6)]).astype(np.int64)
        blocked = np.zeros(n_nodes, dtype=bool)
        blocked[:n] = blocked_region | self.partial
        sub_closed = airspace.closed_subcells.reshape(-1)
        blocked[n:] = np.where(np.repeat(self.partial, 6), sub_closed, True)
        self.blocked = blocked
        adjacency: list[list] = [[] for _ in range(n_nodes)]
        tube_edges = set()

        def add(u: int, v: int, tube: bool = False) -> None:
            w = float(np.linalg.norm(self.node_position[u] - self.node_position[v]))
            adjacency[u].append((v, w))
            adjacency[v].append((u, w))
            if tube:
                tube_edges.add((min(u, v), max(u, v)))

        for a in range(n):
            for s in range(6):
                b = int(airspace.neighbour_table[a, s])
                if b > a:
                    add(self.face(a, s), self.face(b, (s + 3) % 6))
            if self.partial[a]:
                for s in range(6):
                    add(self.sub_node(a, s), self.sub_node(a, (s + 1) % 6))
        for a, b in airspace.tube_pairs:
            a, b = int(a), int(b)
            if self.partial[a] and self.partial[b]:
                for s in range(6):
                    add(self.sub_node(a, s), self.sub_node(b, s), tube=True)
            else:
                for u in self.nodes_of_region(a):
                    for v in self.nodes_of_region(b):
                        add(u, v, tube=True)
        self.adjacency = adjacency
        self.tube_edges = tube_edges
        # The same graph in CSR form for the kernels (candidate_kernels.py), edges in the order
        # of the adjacency lists.
        degree = np.array([len(row) for row in adjacency], dtype=np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(degree)]).astype(np.int64)
        self.indices = np.array([v for row in adjacency for v, _ in row], dtype=np.int64)
        self.weights = np.array([w for row in adjacency for _, w in row], dtype=float)
        self.edge_tube = np.array([(min(u, v), max(u, v)) in tube_edges
                                   for u, row in enumerate(adjacency) for v, _ in row],
                                  dtype=bool)
        self.lattice = self._lattice_bound(airspace)

    def _lattice_bound(self, airspace: Airspace) -> tuple:
        """Data of the A* lower bound (candidate_kernels._heuristic): lattice coordinates of
        the region nodes, the least hop and per-layer tube weights [m]; off (Euclidean bound)
        while some region is represented by sub-cell nodes.
        """
        n = self.n_regions
        per = airspace.regions_per_layer
        axial = np.array(ring_axial_coordinates(airspace.config.rings), dtype=np.int64)
        q = np.tile(axial[:, 0], airspace.n_layers)
        r = np.tile(axial[:, 1], airspace.n_layers)
        layer = np.asarray(airspace.region_layer, dtype=np.int64)
        src = np.repeat(np.arange(len(self.adjacency)), np.diff(self.indptr))
        regional = (src < n) & (self.indices < n)
        hop = regional & ~self.edge_tube
        hop_m = float(self.weights[hop].min()) if hop.any() else 0.0
        layer_m = 0.0
        if (regional & self.edge_tube).any():
            tubes = regional & self.edge_tube
            jumps = np.abs(layer[src[tubes]] - layer[self.indices[tubes]])
            layer_m = float((self.weights[tubes] / np.maximum(jumps, 1)).min())
        use = bool(not self.partial.any() and per == len(axial))
        return (q, r, layer, hop_m * (1.0 - 1e-9), layer_m * (1.0 - 1e-9), use)

    def sub_node(self, region: int, subcell: int) -> int:
        """Node id of sub-cell ``subcell`` of ``region``."""
        return self.n_regions + 6 * int(region) + int(subcell)

    def face(self, region: int, direction: int) -> int:
        """The node of ``region`` that faces its neighbour in direction 60 * direction."""
        return self.sub_node(region, direction) if self.partial[region] else int(region)

    def nodes_of_region(self, region: int) -> list[int]:
        """The routing nodes that represent a region."""
        if self.partial[region]:
            return [self.sub_node(region, s) for s in range(6)]
        return [int(region)]

    def node_of(self, regions: np.ndarray, subcells: np.ndarray) -> np.ndarray:
        """Routing node of points given their region and sub-cell (vectorised; region >= 0)."""
        regions = np.asarray(regions, dtype=np.int64)
        subcells = np.asarray(subcells, dtype=np.int64)
        return np.where(self.partial[regions], self.n_regions + 6 * regions + subcells, regions)

    def shortest_path(self, source: int, target: int, removed: set) -> list[int] | None:
        """Shortest path from ``source`` to ``target`` avoiding the nodes in ``removed``.

        The path of a Dijkstra search that pops (distance, node id) in lexicographic order and
        relaxes only on an improvement of more than 1e-9 m, so ties between equal distances go
        by the smaller node id and the result is deterministic (computed with A*, see
        candidate_kernels.py). Returns the node list or None when no path exists.
        """
        n = self.node_position.shape[0]
        mask = np.zeros(n, dtype=bool)
        if removed:
            mask[np.fromiter(removed, dtype=np.int64)] = True
        mask[source] = False
        out = np.empty(n, dtype=np.int64)
        length = kernels.shortest_path(self.indptr, self.indices, self.weights,
                                       self.node_position, self.lattice, int(source),
                                       int(target), mask,
                                       kernels.make_workspace(n, self.indices.size), out)
        return out[:length].tolist() if length else None


class CandidateStore:
    """Candidate paths of many OD node pairs in flat arrays (what ``candidate_batch`` returns).

    Pair p owns candidates ``pair_first[p] .. pair_first[p] + pair_count[p] - 1``, shortest
    first; candidate c owns ``path_nodes[path_start[c]:...+path_len[c]]`` (origin node to
    destination node), its waypoint nodes ``wp_nodes[wp_start[c]:...+wp_len[c]]`` with their
    cumulative horizontal distance ``wp_cum_m`` [m], its pass-by regions ``cost_regions``
    and in-region distances ``cost_dist_m`` [m] (``cost_start``, ``cost_len``), and the flags of
    ``CandidatePath``. Arrays grow by doubling; ``n_pairs`` / ``n_cand`` say how much is used.
    """

    pair_first: np.ndarray
    pair_count: np.ndarray
    path_start: np.ndarray
    path_len: np.ndarray
    wp_start: np.ndarray
    wp_len: np.ndarray
    cost_start: np.ndarray
    cost_len: np.ndarray
    first_to_cost: np.ndarray
    last_to_cost: np.ndarray
    check_direct: np.ndarray
    dest_node: np.ndarray
    path_nodes: np.ndarray
    wp_nodes: np.ndarray
    wp_cum_m: np.ndarray
    cost_regions: np.ndarray
    cost_dist_m: np.ndarray
    _PAIR = ('pair_first', 'pair_count')
    _CAND = ('path_start', 'path_len', 'wp_start', 'wp_len', 'cost_start', 'cost_len',
             'first_to_cost', 'last_to_cost', 'check_direct', 'dest_node')
    _FLAT = {'path_nodes': 'path', 'wp_nodes': 'wp', 'wp_cum_m': 'wp', 'cost_regions': 'cost',
             'cost_dist_m': 'cost'}

    def __init__(self) -> None:
        self.index: dict[int, int] = {}       # pair key -> pair row
        self.n_pairs = 0
        self.n_cand = 0
        self.used = {'path': 0, 'wp': 0, 'cost': 0}
        bools = ('first_to_cost', 'last_to_cost', 'check_direct')
        for name in self._PAIR + self._CAND:
            setattr(self, name, np.zeros(16, dtype=bool if name in bools else np.int64))
        for name in self._FLAT:
            setattr(self, name, np.zeros(64, dtype=float if name.endswith('_m') else np.int64))

    @staticmethod
    def _room(arr: np.ndarray, needed: int) -> np.ndarray:
        if needed <= arr.size:
            return arr
        grown = np.zeros(max(needed, 2 * arr.size), dtype=arr.dtype)
        grown[:arr.size] = arr
        return grown

    def append(self, keys: np.ndarray, batch: tuple) -> None:
        """Add the pairs ``keys`` with their ``candidate_batch`` result."""
        (pair_count, path_len, wp_len, cost_len, first_to_cost, last_to_cost, check_direct,
         path_nodes, wp_nodes, wp_cum, cost_regions, cost_dist) = batch
        p0, c0 = self.n_pairs, self.n_cand
        p1, c1 = p0 + len(keys), c0 + len(path_len)
        for name in self._PAIR:
            setattr(self, name, self._room(getattr(self, name), p1))
        for name in self._CAND:
            setattr(self, name, self._room(getattr(self, name), c1))
        self.pair_count[p0:p1] = pair_count
        self.pair_first[p0:p1] = c0 + np.concatenate([[0], np.cumsum(pair_count)[:-1]])
        for kind, lengths, flats in (('path', path_len, {'path_nodes': path_nodes}),
                                     ('wp', wp_len, {'wp_nodes': wp_nodes, 'wp_cum_m': wp_cum}),
                                     ('cost', cost_len, {'cost_regions': cost_regions,
                                                         'cost_dist_m': cost_dist})):
            u0 = self.used[kind]
            u1 = u0 + int(lengths.sum())
            getattr(self, f'{kind}_start')[c0:c1] = u0 + np.concatenate(
                [[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
            getattr(self, f'{kind}_len')[c0:c1] = lengths
            for name, values in flats.items():
                arr = self._room(getattr(self, name), u1)
                arr[u0:u1] = values
                setattr(self, name, arr)
            self.used[kind] = u1
        self.first_to_cost[c0:c1] = first_to_cost
        self.last_to_cost[c0:c1] = last_to_cost
        self.check_direct[c0:c1] = check_direct
        ends = self.path_start[c0:c1] + self.path_len[c0:c1] - 1
        self.dest_node[c0:c1] = self.path_nodes[ends] if c1 > c0 else 0
        for k, key in enumerate(keys.tolist()):
            self.index[key] = p0 + k
        self.n_pairs, self.n_cand = p1, c1

    def subset(self, rows: np.ndarray, keys: np.ndarray) -> 'CandidateStore':
        """A new store holding only the pairs ``rows`` (with their ``keys``), in that order."""
        out = CandidateStore()
        if rows.size == 0:
            return out
        counts = self.pair_count[rows]
        cands = (np.repeat(self.pair_first[rows] - np.concatenate([[0], np.cumsum(counts)[:-1]]),
                           counts) + np.arange(int(counts.sum())))

        def gather(kind: str, names: tuple[str, ...]) -> list[np.ndarray]:
            start = getattr(self, f'{kind}_start')[cands]
            length = getattr(self, f'{kind}_len')[cands]
            flat = np.repeat(start - np.concatenate([[0], np.cumsum(length)[:-1]]), length) \
                + np.arange(int(length.sum()))
            return [length] + [getattr(self, name)[flat] for name in names]

        path_len, path_nodes = gather('path', ('path_nodes',))
        wp_len, wp_nodes, wp_cum = gather('wp', ('wp_nodes', 'wp_cum_m'))
        cost_len, cost_regions, cost_dist = gather('cost', ('cost_regions', 'cost_dist_m'))
        out.append(keys, (counts, path_len, wp_len, cost_len, self.first_to_cost[cands],
                          self.last_to_cost[cands], self.check_direct[cands], path_nodes,
                          wp_nodes, wp_cum, cost_regions, cost_dist))
        return out

    def candidate(self, graph: RoutingGraph, c: int) -> CandidatePath:
        """Candidate c as a CandidatePath."""
        nodes = self.path_nodes[self.path_start[c]:self.path_start[c] + self.path_len[c]]
        wp = self.wp_nodes[self.wp_start[c]:self.wp_start[c] + self.wp_len[c]]
        waypoints = graph.node_position[wp].copy() if wp.size else np.zeros((0, 3))
        legs = np.linalg.norm(np.diff(waypoints, axis=0), axis=1) if wp.size > 1 \
            else np.zeros(0)
        cost = slice(self.cost_start[c], self.cost_start[c] + self.cost_len[c])
        dest = int(self.dest_node[c])
        return CandidatePath(
            nodes=tuple(int(u) for u in nodes), waypoints=waypoints,
            waypoint_regions=graph.node_region[wp].astype(np.int64),
            cost_regions=self.cost_regions[cost].copy(),
            inner_distance_m=self.cost_dist_m[cost].copy(),
            first_leg_to_cost=bool(self.first_to_cost[c]),
            last_leg_to_cost=bool(self.last_to_cost[c]), length_m=float(legs.sum()),
            check_direct=bool(self.check_direct[c]),
            fallback_waypoint=graph.node_position[dest].copy(),
            fallback_region=int(graph.node_region[dest]))


def _batch(graph: RoutingGraph, origins: np.ndarray, destinations: np.ndarray,
           max_candidates: int, allow_blocked_origin: bool, tube_foot_waypoints: bool) -> tuple:
    return kernels.candidate_batch(
        graph.indptr, graph.indices, graph.weights, graph.edge_tube, graph.node_position,
        graph.lattice, graph.node_region, graph.blocked, graph.partial, graph.n_regions,
        np.ascontiguousarray(origins, dtype=np.int64),
        np.ascontiguousarray(destinations, dtype=np.int64), int(max_candidates),
        bool(allow_blocked_origin), bool(tube_foot_waypoints))


def candidate_paths(graph: RoutingGraph, origin_node: int, destination_node: int,
                    max_candidates: int = MAX_CANDIDATES,
                    allow_blocked_origin: bool = False,
                    tube_foot_waypoints: bool = False) -> list[CandidatePath]:
    """Algorithm 1: up to ``max_candidates`` paths, shortest first, intermediate regions disjoint.

    Args:
        graph: the routing graph of the current airspace status.
        origin_node, destination_node: routing nodes of the origin and destination points.
        max_candidates: at most this many paths (the paper: 6).
        allow_blocked_origin: start from a blocked origin node (an aircraft already inside a
            closed cell leaves it); otherwise a blocked origin yields no path.
        tube_foot_waypoints: see the module docstring (False: eq. 2, the paper's waypoints).

    Returns:
        The candidate paths; empty when the origin or destination node is blocked or no open
        path exists.
    """
    store = CandidateStore()
    store.append(np.zeros(1, dtype=np.int64),
                 _batch(graph, np.array([origin_node]), np.array([destination_node]),
                        max_candidates, allow_blocked_origin, tube_foot_waypoints))
    return [store.candidate(graph, c) for c in range(store.n_cand)]


class CandidateCache:
    """Candidate paths per (origin node, destination node), valid for one status_version.

    Pairs are computed when first asked for (``lookup``: all missing pairs of a plan at once,
    in chunks on ``threads`` threads; the kernels release the GIL) or ahead of time
    (``prefetch``), and kept until the status changes. When more than ``max_pairs`` are held,
    the pairs neither asked for by the latest ``lookup`` nor prefetched since the latest
    ``prefetch(..., release_earlier=True)`` are dropped (memory stays bounded over long runs,
    whose replans keep asking for new pairs from the aircraft's current regions).

    Args:
        airspace: the airspace (its status_version is checked at every call).
        max_candidates: Alg. 1's limit.
        allow_blocked_origin, tube_foot_waypoints: see ``candidate_paths``.
        threads: threads for large batches of new pairs (results do not depend on it).
        max_pairs: pairs held before the unused ones are dropped.
    """

    _CHUNK = 256       # pairs per kernel call when several threads share a batch

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_blocked_origin: bool = False, threads: int | None = None,
                 max_pairs: int = 40_000, tube_foot_waypoints: bool = False):
        if int(max_candidates) < 1:
            raise ValueError(f'max_candidates must be >= 1, got {max_candidates!r}')
        if threads is not None and int(threads) < 1:
            raise ValueError(f'threads must be >= 1, got {threads!r}')
        if int(max_pairs) < 1:
            raise ValueError(f'max_pairs must be >= 1, got {max_pairs!r}')
        self.airspace = airspace
        self.max_candidates = int(max_candidates)
        self.allow_blocked_origin = bool(allow_blocked_origin)
        self.tube_foot_waypoints = bool(tube_foot_waypoints)
        self.threads = int(threads) if threads is not None else min(4, os.cpu_count() or 1)
        self.max_pairs = int(max_pairs)
        self._graph: RoutingGraph | None = None
        self.store = CandidateStore()
        self._pinned: set[int] = set()   # prefetched pair keys, kept when the store is pruned
        self._lookups = 0
        self.hits = 0
        self.misses = 0
        self.prefetched = 0

    @property
    def graph(self) -> RoutingGraph:
        """The routing graph of the current status (rebuilt when the status changed)."""
        if self._graph is None or self._graph.version != self.airspace.status_version:
            self._graph = RoutingGraph(self.airspace)
            self.store = CandidateStore()
            self._pinned = set()
        return self._graph

    def _compute(self, graph: RoutingGraph, origins: np.ndarray, destinations: np.ndarray
                 ) -> tuple:
        n = origins.size
        if self.threads == 1 or n < 2 * self._CHUNK:
            return _batch(graph, origins, destinations, self.max_candidates,
                          self.allow_blocked_origin, self.tube_foot_waypoints)
        bounds = list(range(0, n, self._CHUNK)) + [n]
        with ThreadPoolExecutor(max_workers=self.threads) as pool:
            parts = list(pool.map(
                lambda ab: _batch(graph, origins[ab[0]:ab[1]], destinations[ab[0]:ab[1]],
                                  self.max_candidates, self.allow_blocked_origin,
                                  self.tube_foot_waypoints),
                zip(bounds[:-1], bounds[1:])))
        return tuple(np.concatenate([part[k] for part in parts]) for k in range(len(parts[0])))

    def lookup(self, origin_nodes: np.ndarray, destination_nodes: np.ndarray) -> np.ndarray:
        """Store rows of the pairs (computing the missing ones), one per given pair.

        Args:
            origin_nodes, destination_nodes: (P,) routing nodes.

        Returns:
            (P,) int64 rows into ``self.store`` (valid until the next ``lookup``).
        """
        graph = self.graph
        unique, inverse = np.unique(self._keys(graph, origin_nodes, destination_nodes),
                                    return_inverse=True)
        index = self.store.index
        rows = np.array([index.get(k, -1) for k in unique.tolist()], dtype=np.int64)
        missing = np.flatnonzero(rows < 0)
        self.hits += int(unique.size - missing.size)
        self.misses += int(missing.size)
        self._lookups += 1
        if missing.size:
            held = rows >= 0
            if self._add(graph, unique[missing], unique[held]):
                rows[held] = np.arange(int(np.count_nonzero(held)))
            rows[missing] = self.store.n_pairs - missing.size + np.arange(missing.size)
        return rows[inverse.reshape(-1)]

    def prefetch(self, origin_nodes: np.ndarray, destination_nodes: np.ndarray,
                 release_earlier: bool = False) -> int:
        """Compute the missing pairs now, for a later ``lookup`` (which counts them as hits).

        Prefetched pairs are kept when the store is pruned, until a prefetch with
        ``release_earlier`` (a new round of guesses) or a status change.

        Args:
            origin_nodes, destination_nodes: (P,) routing nodes.
            release_earlier: forget the earlier prefetches' protection from pruning first.

        Returns:
            How many pairs were computed (the others were held already).
        """
        graph = self.graph
        keys = np.unique(self._keys(graph, origin_nodes, destination_nodes))
        if release_earlier:
            self._pinned = set()
        key_list = keys.tolist()
        self._pinned.update(key_list)
        index = self.store.index
        new_keys = keys[np.array([k not in index for k in key_list], dtype=bool)]
        if new_keys.size:
            self._add(graph, new_keys, np.zeros(0, dtype=np.int64))
        self.prefetched += int(new_keys.size)
        return int(new_keys.size)

    @staticmethod
    def _keys(graph: RoutingGraph, origin_nodes: np.ndarray, destination_nodes: np.ndarray
              ) -> np.ndarray:
        """Pair keys (origin node x node count + destination node)."""
        return (np.asarray(origin_nodes, dtype=np.int64) * graph.node_position.shape[0]
                + np.asarray(destination_nodes, dtype=np.int64))

    def _add(self, graph: RoutingGraph, new_keys: np.ndarray, asked_keys: np.ndarray) -> bool:
        """Compute the pairs ``new_keys`` and append them (rows n_pairs - len .. n_pairs - 1),
        pruning first (to ``asked_keys`` and the pinned pairs) if they would not fit.

        Returns:
            Whether the store was pruned (the asked pairs' rows are then 0, 1, ...).
        """
        pruned = self.store.n_pairs + new_keys.size > self.max_pairs
        if pruned:
            self._prune(asked_keys)
        n_nodes = graph.node_position.shape[0]
        self.store.append(new_keys, self._compute(graph, new_keys // n_nodes,
                                                  new_keys % n_nodes))
        return pruned

    def _prune(self, asked_keys: np.ndarray) -> None:
        """Keep only ``asked_keys`` (held, sorted; they come first, in that order) and the
        pinned pairs.
        """
        index = self.store.index
        asked = set(asked_keys.tolist())
        pinned = np.array(sorted(k for k in self._pinned if k in index and k not in asked),
                          dtype=np.int64)
        keep_keys = np.concatenate([asked_keys.astype(np.int64), pinned])
        keep_rows = np.array([index[k] for k in keep_keys.tolist()], dtype=np.int64)
        self.store = self.store.subset(keep_rows, keep_keys)

    def get(self, origin_node: int, destination_node: int) -> list[CandidatePath]:
        """Cached ``candidate_paths`` for a node pair."""
        row = int(self.lookup(np.array([origin_node]), np.array([destination_node]))[0])
        store = self.store
        first = int(store.pair_first[row])
        return [store.candidate(self.graph, c)
                for c in range(first, first + int(store.pair_count[row]))]
