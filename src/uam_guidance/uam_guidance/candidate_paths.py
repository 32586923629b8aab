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
"""

from dataclasses import dataclass
import heapq

import numpy as np

from uam_common.airspace import Airspace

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

        def add(u, v, tube=False):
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
        """Dijkstra from ``source`` to ``target`` avoiding the nodes in ``removed``.

        Ties between equal distances are broken by the smaller node id, so the result is
        deterministic. Returns the node list or None when no path exists.
        """
        if source == target:
            return [source]
        dist = {source: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, source)]
        done = set()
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
            for v, w in self.adjacency[u]:
                if v in removed or v in done:
                    continue
                nd = d + w
                if nd < dist.get(v, np.inf) - 1e-9:
                    dist[v] = nd
                    prev[v] = u
                    heapq.heappush(heap, (nd, v))
        return None

    def make_candidate(self, path: list[int]) -> CandidatePath:
        """Waypoints and cost data of one node path (see CandidatePath)."""
        region = self.node_region
        inner = list(path[1:-1])
        if len(path) >= 2:
            if (min(path[0], path[1]), max(path[0], path[1])) in self.tube_edges:
                inner.insert(0, path[0])      # fly the tube vertically from its foot
            if (min(path[-2], path[-1]), max(path[-2], path[-1])) in self.tube_edges:
                inner.append(path[-1])        # and leave it vertically at its head
        waypoints = self.node_position[inner].copy() if inner else np.zeros((0, 3))
        wp_regions = region[inner].astype(np.int64) if inner else np.zeros(0, np.int64)
        r_o, r_d = int(region[path[0]]), int(region[path[-1]])
        # Groups of consecutive waypoints in one region.
        groups: list[tuple[int, list[int]]] = []
        for k, r in enumerate(wp_regions):
            if groups and groups[-1][0] == r:
                groups[-1][1].append(k)
            else:
                groups.append((int(r), [k]))
        dist = np.zeros(len(groups))
        group_of = np.zeros(len(wp_regions), dtype=np.int64)
        for g, (_, members) in enumerate(groups):
            group_of[members] = g
        legs = np.linalg.norm(np.diff(waypoints, axis=0), axis=1) if len(inner) > 1 \
            else np.zeros(0)
        for k, length in enumerate(legs):
            dist[group_of[k]] += 0.5 * length
            dist[group_of[k + 1]] += 0.5 * length
        keep = np.ones(len(groups), dtype=bool)
        if groups and groups[0][0] == r_o:
            keep[0] = False
        if groups and groups[-1][0] == r_d:
            keep[-1] = False
        kept = np.flatnonzero(keep)
        first_to_cost = bool(len(groups) and keep[0])
        last_to_cost = bool(len(groups) and keep[-1])
        check_direct = (len(inner) == 0 and r_o != r_d)
        return CandidatePath(
            nodes=tuple(int(u) for u in path), waypoints=waypoints, waypoint_regions=wp_regions,
            cost_regions=np.array([groups[g][0] for g in kept], dtype=np.int64),
            inner_distance_m=dist[kept], first_leg_to_cost=first_to_cost,
            last_leg_to_cost=last_to_cost, length_m=float(legs.sum()),
            check_direct=check_direct, fallback_waypoint=self.node_position[path[-1]].copy(),
            fallback_region=r_d)


def candidate_paths(graph: RoutingGraph, origin_node: int, destination_node: int,
                    max_candidates: int = MAX_CANDIDATES,
                    allow_blocked_origin: bool = False) -> list[CandidatePath]:
    """Algorithm 1: up to ``max_candidates`` paths, shortest first, intermediate regions disjoint.

    Args:
        graph: the routing graph of the current airspace status.
        origin_node, destination_node: routing nodes of the origin and destination points.
        max_candidates: at most this many paths (the paper: 6).
        allow_blocked_origin: start from a blocked origin node (an aircraft already inside a
            closed cell leaves it); otherwise a blocked origin yields no path.

    Returns:
        The candidate paths; empty when the origin or destination node is blocked or no open
        path exists.
    """
    if graph.blocked[destination_node]:
        return []
    if graph.blocked[origin_node] and not allow_blocked_origin:
        return []
    removed = set(np.flatnonzero(graph.blocked).tolist())
    removed.discard(origin_node)
    r_o = int(graph.node_region[origin_node])
    r_d = int(graph.node_region[destination_node])
    out: list = []
    while len(out) < max_candidates:
        path = graph.shortest_path(origin_node, destination_node, removed)
        if path is None:
            break
        out.append(graph.make_candidate(path))
        intermediate = {int(graph.node_region[u]) for u in path[1:-1]} - {r_o, r_d}
        if not intermediate:
            break
        for r in intermediate:
            removed.update(graph.nodes_of_region(r))
    return out


class CandidateCache:
    """Candidate paths per (origin node, destination node), valid for one status_version.

    Args:
        airspace: the airspace (its status_version is checked at every ``get``).
        max_candidates: Alg. 1's limit.
        allow_blocked_origin: see ``candidate_paths``.
    """

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_blocked_origin: bool = False):
        if int(max_candidates) < 1:
            raise ValueError(f'max_candidates must be >= 1, got {max_candidates!r}')
        self.airspace = airspace
        self.max_candidates = int(max_candidates)
        self.allow_blocked_origin = bool(allow_blocked_origin)
        self._graph: RoutingGraph | None = None
        self._paths: dict = {}
        self.hits = 0
        self.misses = 0

    @property
    def graph(self) -> RoutingGraph:
        """The routing graph of the current status (rebuilt when the status changed)."""
        if self._graph is None or self._graph.version != self.airspace.status_version:
            self._graph = RoutingGraph(self.airspace)
            self._paths = {}
        return self._graph

    def get(self, origin_node: int, destination_node: int) -> list[CandidatePath]:
        """Cached ``candidate_paths`` for a node pair."""
        graph = self.graph
        key = (int(origin_node), int(destination_node))
        found = self._paths.get(key)
        if found is None:
            self.misses += 1
            found = candidate_paths(graph, key[0], key[1], self.max_candidates,
                                    self.allow_blocked_origin)
            self._paths[key] = found
        else:
            self.hits += 1
        return found
