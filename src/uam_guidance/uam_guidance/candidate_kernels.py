"""Numba kernels of Algorithm 1 (candidate paths) for many OD node pairs at once.

``candidate_paths.py`` says what the paths are; this module computes them fast enough for a city
(thousands of new OD pairs per replan on a graph of thousands of regions).

Shortest path, exactly as a Dijkstra search that pops (distance, node id) in lexicographic order
and relaxes only on an improvement of more than 1e-9 m would find it, but explored with A*.
Such a Dijkstra gives every node v the predecessor u that is popped first among its *tight*
neighbours (those with dist(u) + w(u, v) = dist(v), within floating-point noise of about 1e-11 m):
the tight neighbour of least (dist(u), u), with dist(u) itself the float sum along u's own chosen
predecessors. That rule does not depend on the order in which other nodes were explored, so:

1. A* from the source with the Euclidean heuristic (consistent: every edge weight is the
   distance of its two node positions), continued until the least f = g + h in the queue
   exceeds the target's distance: every node on any shortest path has been settled;
2. the nodes with a chain of tight edges to the target are collected backwards;
3. in ascending distance, each of them gets the predecessor of least (dist, id) among its tight
   neighbours, and its float distance as that predecessor's plus the edge weight;
4. the path is read back from the target.

The result is the Dijkstra path node for node (tested against a plain Dijkstra on random
airspaces with closures, sub-cells and tubes), at the cost of exploring the ellipse of A*
instead of the disc of Dijkstra.

Candidate data (waypoints with the tube rule, pass-by regions and in-region distances) are
computed from each node path as ``candidate_paths.CandidatePath`` documents, with the same
arithmetic (so the costs are bit for bit those of the per-path construction).

Every kernel releases the GIL (``nogil``), so a planner can run several chunks of pairs in
threads, or beside the simulation.
"""


import numpy as np

from uam_common.numba_cache import njit_cached

# Tight edges: within this of the shortest distance [m] (floating-point noise is ~1e-11 m, the
# smallest real difference between two path lengths of these graphs is millimetres).
_TIGHT_M = 1e-6
# Relaxation threshold of the reference Dijkstra [m].
_IMPROVE_M = 1e-9


@njit_cached(nogil=True, inline='always')
def _push(heap_f: np.ndarray, heap_u: np.ndarray, size: int, f: float, u: int) -> int:
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if heap_f[parent] <= f:
            break
        heap_f[i] = heap_f[parent]
        heap_u[i] = heap_u[parent]
        i = parent
    heap_f[i] = f
    heap_u[i] = u
    return size + 1


@njit_cached(nogil=True, inline='always')
def _pop(heap_f: np.ndarray, heap_u: np.ndarray, size: int) -> int:
    """Remove the least entry (the caller read it at index 0); returns the new size."""
    size -= 1
    if size == 0:
        return 0
    f = heap_f[size]
    u = heap_u[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap_f[child + 1] < heap_f[child]:
            child += 1
        if heap_f[child] >= f:
            break
        heap_f[i] = heap_f[child]
        heap_u[i] = heap_u[child]
        i = child
    heap_f[i] = f
    heap_u[i] = u
    return size


@njit_cached(nogil=True, inline='always')
def _heuristic(pos: np.ndarray, lattice: tuple, u: int, target: int) -> float:
    """Lower bound of the distance from u to the target [m], consistent with the weights.

    ``lattice`` = (q, r, layer, hop_m, layer_m, use): with ``use`` and both nodes region nodes,
    the hexagonal lattice distance (hops x the least hop weight) plus the layers to change
    (x the least tube weight per layer), exact on an open single layer; otherwise the
    Euclidean distance of the node positions. Both are scaled down by 1e-9 so that rounding
    never makes them inconsistent.
    """
    q, r, layer, hop_m, layer_m, use = lattice
    if use and u < q.size and target < q.size:
        dq = q[u] - q[target]
        dr = r[u] - r[target]
        hops = max(abs(dq), abs(dr), abs(dq + dr))
        return hops * hop_m + abs(layer[u] - layer[target]) * layer_m
    dx = pos[u, 0] - pos[target, 0]
    dy = pos[u, 1] - pos[target, 1]
    dz = pos[u, 2] - pos[target, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz) * (1.0 - 1e-9)


@njit_cached(nogil=True)
def shortest_path(indptr: np.ndarray, indices: np.ndarray, weights: np.ndarray,
                  pos: np.ndarray, lattice: tuple, source: int, target: int,
                  removed: np.ndarray, work: tuple, out: np.ndarray) -> int:
    """The reference Dijkstra's path from source to target avoiding ``removed`` nodes.

    Args:
        indptr, indices, weights: the graph in CSR form (undirected: both directions listed).
        pos: (n, 3) node positions [m] (the weights are their distances).
        lattice: the A* heuristic's lattice data (see ``_heuristic``).
        source, target: node ids.
        removed: (n,) bool, nodes that cannot be entered (the source may be among them).
        work: a ``Workspace`` tuple (see ``make_workspace``); its stamp is advanced.
        out: (n,) int64, receives the path.

    Returns:
        The number of nodes of the path written to ``out`` (source first), 0 if none.
    """
    (stamp_arr, g, g_stamp, closed, heap_f, heap_u, settled, member, order, g_d, pred) = work
    if source == target:
        out[0] = source
        return 1
    stamp_arr[0] += 1
    stamp = stamp_arr[0]
    g[source] = 0.0
    g_stamp[source] = stamp
    size = _push(heap_f, heap_u, 0, _heuristic(pos, lattice, source, target), source)
    n_settled = 0
    best = np.inf
    while size > 0:
        f = heap_f[0]
        u = heap_u[0]
        size = _pop(heap_f, heap_u, size)
        if f > best + _TIGHT_M:
            break
        if closed[u] == stamp:
            continue
        closed[u] = stamp
        settled[n_settled] = u
        n_settled += 1
        gu = g[u]
        if u == target:
            best = gu
            continue
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            if removed[v] or closed[v] == stamp:
                continue
            nd = gu + weights[e]
            if g_stamp[v] != stamp or nd < g[v] - _IMPROVE_M:
                g[v] = nd
                g_stamp[v] = stamp
                size = _push(heap_f, heap_u, size, nd + _heuristic(pos, lattice, v, target), v)
    if best == np.inf:
        return 0
    # Backwards: the nodes with a chain of tight edges to the target.
    member[target] = stamp
    order[0] = target
    n_member = 1
    k = 0
    while k < n_member:
        v = order[k]
        k += 1
        if v == source:
            continue
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            if closed[u] != stamp or member[u] == stamp or removed[u] and u != source:
                continue
            if abs(g[u] + weights[e] - g[v]) <= _TIGHT_M:
                member[u] = stamp
                order[n_member] = u
                n_member += 1
    # Forwards in ascending distance: the reference's predecessor and float distance.
    chosen = order[:n_member]
    keys = np.empty(n_member)
    for i in range(n_member):
        keys[i] = g[chosen[i]]
    ranked = chosen[np.argsort(keys)]
    for i in range(n_member):
        v = ranked[i]
        if v == source:
            g_d[v] = 0.0
            pred[v] = -1
            continue
        best_u = -1
        best_g = np.inf
        best_w = 0.0
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            if member[u] != stamp or u == v:
                continue
            if abs(g[u] + weights[e] - g[v]) > _TIGHT_M:
                continue
            gu = g_d[u]
            if gu < best_g or (gu == best_g and u < best_u):
                best_u = u
                best_g = gu
                best_w = weights[e]
        pred[v] = best_u
        g_d[v] = best_g + best_w
    n = 0
    v = target
    while v != -1:
        out[n] = v
        n += 1
        v = pred[v]
    out[:n] = out[:n][::-1].copy()
    return n


@njit_cached(nogil=True)
def make_workspace(n_nodes: int, n_edges: int) -> tuple[np.ndarray, ...]:
    """Work arrays of ``shortest_path`` for a graph of this size (one per thread)."""
    return (np.zeros(1, dtype=np.int64), np.zeros(n_nodes), np.zeros(n_nodes, dtype=np.int64),
            np.zeros(n_nodes, dtype=np.int64), np.zeros(n_edges + 2),
            np.zeros(n_edges + 2, dtype=np.int64), np.zeros(n_nodes, dtype=np.int64),
            np.zeros(n_nodes, dtype=np.int64), np.zeros(n_nodes, dtype=np.int64),
            np.zeros(n_nodes), np.zeros(n_nodes, dtype=np.int64))


@njit_cached(nogil=True)
def _is_tube(indptr: np.ndarray, indices: np.ndarray, edge_tube: np.ndarray, u: int,
             v: int) -> bool:
    for e in range(indptr[u], indptr[u + 1]):
        if indices[e] == v:
            return edge_tube[e]
    return False


@njit_cached(nogil=True)
def _grow_int(arr: np.ndarray, needed: int) -> np.ndarray:
    if needed <= arr.size:
        return arr
    out = np.empty(max(needed, 2 * arr.size), dtype=arr.dtype)
    out[:arr.size] = arr
    return out


@njit_cached(nogil=True)
def _grow_float(arr: np.ndarray, needed: int) -> np.ndarray:
    if needed <= arr.size:
        return arr
    out = np.empty(max(needed, 2 * arr.size), dtype=arr.dtype)
    out[:arr.size] = arr
    return out


@njit_cached(nogil=True)
def candidate_batch(indptr: np.ndarray, indices: np.ndarray, weights: np.ndarray,
                    edge_tube: np.ndarray, pos: np.ndarray, lattice: tuple,
                    node_region: np.ndarray, blocked: np.ndarray, partial: np.ndarray,
                    n_regions: int, origins: np.ndarray, destinations: np.ndarray,
                    max_candidates: int, allow_blocked_origin: bool,
                    tube_foot_waypoints: bool) -> tuple[np.ndarray, ...]:
    """Algorithm 1 and the candidate data for many (origin node, destination node) pairs.

    Args:
        indptr, indices, weights, edge_tube: the routing graph in CSR form, with a tube flag
            per edge.
        pos: (n, 3) node positions [m]; lattice: see ``_heuristic``; node_region: (n,) region
            of every node.
        blocked: (n,) bool; partial: (R,) bool, regions represented by their sub-cell nodes.
        n_regions: R.
        origins, destinations: (P,) node pairs.
        max_candidates: Alg. 1's limit; allow_blocked_origin: start from a blocked origin.
        tube_foot_waypoints: a path that enters (leaves) by a tube at its origin (destination)
            region also gets that region's centroid as its first (last) waypoint.

    Returns:
        (pair_count (P,), then per candidate in pair order: path_len, wp_len, cost_len,
        first_to_cost, last_to_cost, check_direct; then the flat arrays: path nodes, waypoint
        nodes, waypoint cumulative horizontal distance [m], cost regions, cost distances [m]).
    """
    n_nodes = pos.shape[0]
    work = make_workspace(n_nodes, indices.size)
    removed = np.empty(n_nodes, dtype=np.bool_)
    path = np.empty(n_nodes, dtype=np.int64)
    inner = np.empty(n_nodes + 2, dtype=np.int64)
    group_region = np.empty(n_nodes + 2, dtype=np.int64)
    group_dist = np.empty(n_nodes + 2)
    group_of = np.empty(n_nodes + 2, dtype=np.int64)
    is_intermediate = np.zeros(n_regions, dtype=np.bool_)
    intermediate = np.empty(n_nodes, dtype=np.int64)
    n_pairs = origins.size
    pair_count = np.zeros(n_pairs, dtype=np.int64)
    cap = 8 * max(n_pairs, 1)
    path_len = np.empty(cap, dtype=np.int64)
    wp_len = np.empty(cap, dtype=np.int64)
    cost_len = np.empty(cap, dtype=np.int64)
    first_to_cost = np.empty(cap, dtype=np.bool_)
    last_to_cost = np.empty(cap, dtype=np.bool_)
    check_direct = np.empty(cap, dtype=np.bool_)
    path_flat = np.empty(64 * max(n_pairs, 1), dtype=np.int64)
    wp_flat = np.empty(64 * max(n_pairs, 1), dtype=np.int64)
    cum_flat = np.empty(64 * max(n_pairs, 1))
    cost_flat = np.empty(64 * max(n_pairs, 1), dtype=np.int64)
    dist_flat = np.empty(64 * max(n_pairs, 1))
    n_cand = 0
    n_path = 0
    n_wp = 0
    n_cost = 0
    for p in range(n_pairs):
        o = origins[p]
        d = destinations[p]
        if blocked[d] or (blocked[o] and not allow_blocked_origin):
            continue
        removed[:] = blocked
        removed[o] = False
        r_o = node_region[o]
        r_d = node_region[d]
        while pair_count[p] < max_candidates:
            length = shortest_path(indptr, indices, weights, pos, lattice, o, d, removed, work,
                                   path)
            if length == 0:
                break
            # -- candidate data (CandidatePath) ------------------------------------------
            if n_cand + 1 > path_len.size:
                path_len = _grow_int(path_len, n_cand + 1)
                wp_len = _grow_int(wp_len, n_cand + 1)
                cost_len = _grow_int(cost_len, n_cand + 1)
                first_to_cost = _grow_bool(first_to_cost, n_cand + 1)
                last_to_cost = _grow_bool(last_to_cost, n_cand + 1)
                check_direct = _grow_bool(check_direct, n_cand + 1)
            path_flat = _grow_int(path_flat, n_path + length)
            path_flat[n_path:n_path + length] = path[:length]
            n_path += length
            path_len[n_cand] = length
            m = 0
            if tube_foot_waypoints and length >= 2 and _is_tube(indptr, indices, edge_tube,
                                                                 path[0], path[1]):
                inner[m] = path[0]          # fly the tube vertically from its foot
                m += 1
            for k in range(1, length - 1):
                inner[m] = path[k]
                m += 1
            if tube_foot_waypoints and length >= 2 and _is_tube(
                    indptr, indices, edge_tube, path[length - 2], path[length - 1]):
                inner[m] = path[length - 1]  # and leave it vertically at its head
                m += 1
            wp_flat = _grow_int(wp_flat, n_wp + m)
            cum_flat = _grow_float(cum_flat, n_wp + m)
            cum = 0.0
            for k in range(m):
                wp_flat[n_wp + k] = inner[k]
                if k > 0:
                    dx = pos[inner[k], 0] - pos[inner[k - 1], 0]
                    dy = pos[inner[k], 1] - pos[inner[k - 1], 1]
                    cum += np.sqrt(dx * dx + dy * dy)
                cum_flat[n_wp + k] = cum
            n_wp += m
            wp_len[n_cand] = m
            # groups of consecutive waypoints in one region, half of each leg to either end
            n_groups = 0
            for k in range(m):
                r = node_region[inner[k]]
                if n_groups == 0 or group_region[n_groups - 1] != r:
                    group_region[n_groups] = r
                    group_dist[n_groups] = 0.0
                    n_groups += 1
                group_of[k] = n_groups - 1
            for k in range(m - 1):
                a = inner[k]
                b = inner[k + 1]
                dx = pos[b, 0] - pos[a, 0]
                dy = pos[b, 1] - pos[a, 1]
                dz = pos[b, 2] - pos[a, 2]
                leg = np.sqrt(dx * dx + dy * dy + dz * dz)
                group_dist[group_of[k]] += 0.5 * leg
                group_dist[group_of[k + 1]] += 0.5 * leg
            g0 = 0
            g1 = n_groups
            if n_groups and group_region[0] == r_o:
                g0 = 1
            if n_groups and group_region[n_groups - 1] == r_d:
                g1 = n_groups - 1
            # group k is kept when g0 <= k < g1
            first_to_cost[n_cand] = n_groups > 0 and g0 == 0 and g1 > 0
            last_to_cost[n_cand] = n_groups > 0 and g1 == n_groups and n_groups - 1 >= g0
            check_direct[n_cand] = m == 0 and r_o != r_d
            kept = max(g1 - g0, 0)
            cost_flat = _grow_int(cost_flat, n_cost + kept)
            dist_flat = _grow_float(dist_flat, n_cost + kept)
            for k in range(kept):
                cost_flat[n_cost + k] = group_region[g0 + k]
                dist_flat[n_cost + k] = group_dist[g0 + k]
            n_cost += kept
            cost_len[n_cand] = kept
            n_cand += 1
            pair_count[p] += 1
            # -- Alg. 1: remove the intermediate regions and search again ------------------
            n_inter = 0
            for k in range(1, length - 1):
                r = node_region[path[k]]
                if r != r_o and r != r_d and not is_intermediate[r]:
                    is_intermediate[r] = True
                    intermediate[n_inter] = r
                    n_inter += 1
            if n_inter == 0:
                break
            for k in range(n_inter):
                r = intermediate[k]
                is_intermediate[r] = False
                if partial[r]:
                    for s in range(6):
                        removed[n_regions + 6 * r + s] = True
                else:
                    removed[r] = True
    return (pair_count, path_len[:n_cand].copy(), wp_len[:n_cand].copy(),
            cost_len[:n_cand].copy(), first_to_cost[:n_cand].copy(),
            last_to_cost[:n_cand].copy(), check_direct[:n_cand].copy(),
            path_flat[:n_path].copy(), wp_flat[:n_wp].copy(), cum_flat[:n_wp].copy(),
            cost_flat[:n_cost].copy(), dist_flat[:n_cost].copy())


@njit_cached(nogil=True)
def _grow_bool(arr: np.ndarray, needed: int) -> np.ndarray:
    if needed <= arr.size:
        return arr
    out = np.empty(max(needed, 2 * arr.size), dtype=arr.dtype)
    out[:arr.size] = arr
    return out
