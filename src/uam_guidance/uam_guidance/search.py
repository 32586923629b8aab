"""Joint path search on the Alg. 3 cost: prioritised search (Alg. 4) and exact search.

Both work on a candidate table: ``cand_regions`` (n, K, M) pass-by regions of candidate k of
aircraft i padded with -1, ``cand_dist`` (n, K, M) their in-region distances [m], ``n_cand`` (n,)
the number of candidates of each aircraft (>= 1).

Incremental cost. With per-cell sums S_{j,r} (distance of the aircraft in column j, region r)
and counts N_{j,r}, J = sum_{j,r} S_{j,r} / V_r(N_{j,r}). Adding aircraft i on candidate k
changes J by the marginal

    dJ = sum_j [(S + d_j) / V_r(N + 1) - S / V_r(N)]     at r = R_{i,k,j},

so Alg. 4's "evaluate J(P_1..P_{i-1}, P_i) for every P_i" costs O(K M) per aircraft, not O(N M).

Exact search: depth-first branch and bound over the aircraft in Alg. 4's order, candidates tried
in ascending marginal order, started from the Alg. 4 solution as incumbent. Since 1/V(N) and its
increments grow with N, every marginal is non-decreasing as aircraft are added, so
``J_partial + sum over unassigned aircraft of min_k marginal (at the partial state)`` is a lower
bound on every completion; a branch is cut when that bound reaches the incumbent. (The bound is
valid while N - N_cr stays below the exponent cap of the speed rule, i.e. always for the small
fleets this search is for.) A solution replaces the incumbent only when it is cheaper by more than
a relative 1e-12, so the exact cost never exceeds Alg. 4's and ties keep Alg. 4's choice.
"""

import numpy as np

from uam_common.numba_cache import njit_cached
from uam_guidance.speed_rule import inverse_sigmoid_speed, inverse_sigmoid_speed_scalar


@njit_cached
def _marginal(i: int, k: int, cand_regions: np.ndarray, cand_dist: np.ndarray,
              counts: np.ndarray, sums: np.ndarray, ncr: np.ndarray, vmax: np.ndarray) -> float:
    total = 0.0
    for j in range(cand_regions.shape[2]):
        r = cand_regions[i, k, j]
        if r < 0:
            break
        c = counts[j, r]
        s = sums[j, r]
        total += ((s + cand_dist[i, k, j]) * inverse_sigmoid_speed_scalar(c + 1, ncr[r], vmax[r])
                  - s * inverse_sigmoid_speed_scalar(c, ncr[r], vmax[r]))
    return total


@njit_cached
def _apply(i: int, k: int, sign: int, cand_regions: np.ndarray, cand_dist: np.ndarray,
           counts: np.ndarray, sums: np.ndarray) -> None:
    for j in range(cand_regions.shape[2]):
        r = cand_regions[i, k, j]
        if r < 0:
            break
        counts[j, r] += sign
        if counts[j, r] == 0:
            sums[j, r] = 0.0          # no rounding residue in empty cells
        else:
            sums[j, r] += sign * cand_dist[i, k, j]


@njit_cached
def greedy_search(order: np.ndarray, cand_regions: np.ndarray, cand_dist: np.ndarray,
                  n_cand: np.ndarray, ncr: np.ndarray, vmax: np.ndarray
                  ) -> tuple[np.ndarray, float]:
    """Alg. 4: assign aircraft in ``order``, each to its candidate of least marginal cost.

    Args:
        order: (n,) aircraft rows in priority order (ascending OD distance).
        cand_regions, cand_dist, n_cand: the candidate table (module docstring).
        ncr, vmax: (R,) N_cr [aircraft] and V_max [m/s] per region.

    Returns:
        (choice (n,) candidate index per aircraft row, J [s]); ties go to the lower index,
        i.e. the shorter candidate.
    """
    n, _, m = cand_regions.shape
    counts = np.zeros((m, ncr.size), dtype=np.int64)
    sums = np.zeros((m, ncr.size))
    return greedy_search_from(order, cand_regions, cand_dist, n_cand, ncr, vmax, counts, sums)


@njit_cached
def greedy_search_from(order: np.ndarray, cand_regions: np.ndarray, cand_dist: np.ndarray,
                       n_cand: np.ndarray, ncr: np.ndarray, vmax: np.ndarray,
                       counts: np.ndarray, sums: np.ndarray) -> tuple[np.ndarray, float]:
    """Alg. 4 continued from a state: ``counts`` (M, R) and ``sums`` (M, R) of the aircraft
    already placed (fixed), updated in place as the aircraft of ``order`` are added.

    Returns:
        (choice (n,), J increase of the added aircraft [s]).
    """
    n = cand_regions.shape[0]
    choice = np.zeros(n, dtype=np.int64)
    total = 0.0
    for i in order:
        best_k = 0
        best = np.inf
        for k in range(n_cand[i]):
            value = _marginal(i, k, cand_regions, cand_dist, counts, sums, ncr, vmax)
            if value < best:
                best = value
                best_k = k
        choice[i] = best_k
        total += best
        _apply(i, best_k, 1, cand_regions, cand_dist, counts, sums)
    return choice, total


@njit_cached
def improve_choice(order: np.ndarray, choice: np.ndarray, cand_regions: np.ndarray,
                   cand_dist: np.ndarray, n_cand: np.ndarray, ncr: np.ndarray,
                   vmax: np.ndarray, passes: int) -> tuple[np.ndarray, float, int]:
    """Best-response sweeps after Alg. 4 (an extension; the paper stops at Alg. 4).

    Each pass takes every aircraft out in ``order`` and puts it back on its candidate of least
    marginal cost given all the others; it keeps its current candidate unless another is cheaper
    by more than a relative 1e-12. J never increases. Stops early when a pass changes nothing.

    Returns:
        (choice (n,), J [s], number of changed assignments).
    """
    n, _, m = cand_regions.shape
    counts = np.zeros((m, ncr.size), dtype=np.int64)
    sums = np.zeros((m, ncr.size))
    choice = choice.copy()
    for i in range(n):
        _apply(i, choice[i], 1, cand_regions, cand_dist, counts, sums)
    changed = 0
    for _ in range(passes):
        changed_now = 0
        for i in order:
            _apply(i, choice[i], -1, cand_regions, cand_dist, counts, sums)
            current = _marginal(i, choice[i], cand_regions, cand_dist, counts, sums, ncr, vmax)
            best_k = choice[i]
            best = current
            for k in range(n_cand[i]):
                value = _marginal(i, k, cand_regions, cand_dist, counts, sums, ncr, vmax)
                if value < best - 1e-12 * abs(current):
                    best = value
                    best_k = k
            if best_k != choice[i]:
                changed_now += 1
                choice[i] = best_k
            _apply(i, choice[i], 1, cand_regions, cand_dist, counts, sums)
        changed += changed_now
        if changed_now == 0:
            break
    total = 0.0
    for j in range(m):
        for r in range(ncr.size):
            if counts[j, r] > 0:
                total += sums[j, r] * inverse_sigmoid_speed_scalar(counts[j, r], ncr[r],
                                                                vmax[r])
    return choice, total, changed


@njit_cached
def branch_and_bound(order: np.ndarray, cand_regions: np.ndarray, cand_dist: np.ndarray,
                     n_cand: np.ndarray, ncr: np.ndarray, vmax: np.ndarray,
                     init_choice: np.ndarray, init_cost: float, max_nodes: int,
                     prune: bool) -> tuple[np.ndarray, float, int, bool]:
    """Exact minimum of J over the joint decision (see the module docstring).

    Args:
        order: (n,) depth order of the aircraft rows.
        cand_regions, cand_dist, n_cand, ncr, vmax: as for ``greedy_search``.
        init_choice, init_cost: the incumbent (Alg. 4's solution and its J [s]).
        max_nodes: stop after this many branches (then the result may not be optimal).
        prune: False enumerates every joint decision (the plain exhaustive search).

    Returns:
        (choice (n,), J [s], nodes visited, complete: True when the search space was exhausted).
    """
    n, kmax, m = cand_regions.shape
    counts = np.zeros((m, ncr.size), dtype=np.int64)
    sums = np.zeros((m, ncr.size))
    best = init_cost
    best_choice = init_choice.copy()
    tol = 1e-12 * abs(init_cost)
    marg = np.empty((n, kmax))
    korder = np.zeros((n, kmax), dtype=np.int64)
    ptr = np.zeros(n, dtype=np.int64)
    partial = np.zeros(n + 1)
    choice = init_choice.copy()
    nodes = 0
    complete = True
    if n == 0:
        return best_choice, best, nodes, complete

    d = 0
    i0 = order[0]
    for k in range(n_cand[i0]):
        marg[0, k] = _marginal(i0, k, cand_regions, cand_dist, counts, sums, ncr, vmax)
    korder[0, :n_cand[i0]] = np.argsort(marg[0, :n_cand[i0]])
    while True:
        i = order[d]
        if ptr[d] >= n_cand[i]:
            if d == 0:
                break
            d -= 1
            _apply(order[d], choice[order[d]], -1, cand_regions, cand_dist, counts, sums)
            continue
        k = korder[d, ptr[d]]
        ptr[d] += 1
        nodes += 1
        if nodes > max_nodes:
            complete = False
            break
        value = partial[d] + marg[d, k]
        if prune and value >= best - tol:
            ptr[d] = n_cand[i]        # candidates are sorted: the rest cannot do better
            continue
        choice[i] = k
        if d == n - 1:
            if value < best - tol:
                best = value
                best_choice[:] = choice
            continue
        _apply(i, k, 1, cand_regions, cand_dist, counts, sums)
        if prune:
            bound = value
            for e in range(d + 1, n):
                ie = order[e]
                low = np.inf
                for kk in range(n_cand[ie]):
                    v = _marginal(ie, kk, cand_regions, cand_dist, counts, sums, ncr, vmax)
                    if v < low:
                        low = v
                bound += low
                if bound >= best - tol:
                    break
            if bound >= best - tol:
                _apply(i, k, -1, cand_regions, cand_dist, counts, sums)
                continue
        d += 1
        partial[d] = value
        ie = order[d]
        for kk in range(n_cand[ie]):
            marg[d, kk] = _marginal(ie, kk, cand_regions, cand_dist, counts, sums, ncr, vmax)
        korder[d, :n_cand[ie]] = np.argsort(marg[d, :n_cand[ie]])
        ptr[d] = 0
    return best_choice, best, nodes, complete


def priority_order(origins: np.ndarray, destinations: np.ndarray,
                   aircraft_ids: np.ndarray) -> np.ndarray:
    """Alg. 4's priority: ascending straight OD distance, ties by ascending aircraft id.

    Args:
        origins, destinations: (n, 3) [m].
        aircraft_ids: (n,) ids.

    Returns:
        (n,) row indices in priority order.
    """
    dist = np.linalg.norm(np.asarray(destinations) - np.asarray(origins), axis=1)
    return np.lexsort((np.asarray(aircraft_ids), dist)).astype(np.int64)


def joint_cost_of_choice(choice: np.ndarray, cand_regions: np.ndarray, cand_dist: np.ndarray,
                         ncr: np.ndarray, vmax: np.ndarray) -> float:
    """J of one joint decision from the candidate table (for checks; numpy, not incremental)."""
    n = cand_regions.shape[0]
    regions = cand_regions[np.arange(n), choice]
    dist = cand_dist[np.arange(n), choice]
    m = regions.shape[1]
    valid = regions >= 0
    cols = np.broadcast_to(np.arange(m), regions.shape)
    flat = (cols * ncr.size + np.where(valid, regions, 0))[valid]
    counts = np.bincount(flat, minlength=m * ncr.size).reshape(m, ncr.size)
    safe = np.where(valid, regions, 0)
    inv_v = inverse_sigmoid_speed(counts[cols, safe], ncr[safe], vmax[safe])
    return float(np.where(valid, dist * inv_v, 0.0).sum())
