"""Uniform-grid spatial index for the whole fleet's neighbour search (numba kernels).

Cells are cubes (squares in 2D) at least as wide as the search radius, so every neighbour of a
point lies in its own cell or one of the adjacent ones (9 in 2D, 27 in 3D). Cells are keyed
x-fastest and the rows sorted by key, so the three cells adjacent in x form one contiguous run.
Its ends come from a table of the first row of every cell when the grid has at most
DENSE_CELLS_PER_POINT cells per point (O(1) per run: the binary searches cost more than the
whole neighbour selection in a dense fleet), else from two binary searches, so a sparse fleet
spread over a large area costs nothing extra. Building is O(N log N) (+ the table), a query
O(1) or O(log N) per run, + O(k).

Measured against ``scipy.spatial.cKDTree`` in ``bench/benchmarks/orca_circle.py`` (see
docs/orca.md): the grid is used because it runs inside the numba batch kernel with no Python
round trip per agent.
"""

import math

import numpy as np
import numpy.typing as npt

from uam_common.numba_cache import njit_cached

# At most this many cells per axis, so the int64 cell key cannot overflow (2**60 < 2**63).
MAX_CELLS_PER_AXIS = 1 << 20
# A table of every cell's first row is built when the grid has at most this many cells per
# valid point (plus DENSE_CELLS_MIN): filling it costs ~1 ns a cell, a query saves ~0.2 us.
DENSE_CELLS_PER_POINT = 64
DENSE_CELLS_MIN = 4096


class Grid:
    """Python view of a built grid (see :func:`build_grid`)."""

    def __init__(self, positions: npt.ArrayLike, valid: npt.ArrayLike, radius_m: float,
                 dim: int) -> None:
        self.positions = np.ascontiguousarray(positions, dtype=np.float64)
        (self.order, self.sorted_keys, self.origin, self.cell_m,
         self.shape, self.cell_start) = build_grid(
            self.positions, np.ascontiguousarray(valid, dtype=np.bool_), float(radius_m),
            int(dim))


@njit_cached(error_model='numpy')
def build_grid(positions: np.ndarray, valid: np.ndarray, radius_m: float, dim: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """Sort the valid rows of ``positions`` (N, 3) [m] into grid cells.

    Args:
        positions: (N, 3) positions [m]; rows with ``valid`` False are left out.
        valid: (N,) bool.
        radius_m: search radius [m] (> 0); the cell side is at least this.
        dim: 2 (cells in x, y; z ignored) or 3.

    Returns:
        order (K,) row indices sorted by cell key, sorted_keys (K,) int64, origin (3,) [m],
        cell side [m], shape (3,) int64 cells per axis, cell_start: (cells + 1,) int64 with
        the first position in ``order`` of every cell, or (0,) when the grid is too sparse
        for the table (then queries search ``sorted_keys``).
    """
    n = positions.shape[0]
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    n_valid = 0
    for i in range(n):
        if valid[i]:
            n_valid += 1
            for c in range(dim):
                lo[c] = min(lo[c], positions[i, c])
                hi[c] = max(hi[c], positions[i, c])
    shape = np.ones(3, dtype=np.int64)
    origin = np.zeros(3)
    cell = radius_m
    if n_valid == 0:
        return (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), origin, cell, shape,
                np.zeros(0, dtype=np.int64))
    extent = 0.0
    for c in range(dim):
        origin[c] = lo[c]
        extent = max(extent, hi[c] - lo[c])
    cell = max(radius_m, extent / (MAX_CELLS_PER_AXIS - 1))
    for c in range(dim):
        shape[c] = int(math.floor((hi[c] - lo[c]) / cell)) + 1
    keys = np.empty(n_valid, dtype=np.int64)
    rows = np.empty(n_valid, dtype=np.int64)
    k = 0
    for i in range(n):
        if valid[i]:
            keys[k] = cell_key(positions[i], origin, cell, shape, dim)
            rows[k] = i
            k += 1
    n_cells = shape[0] * shape[1] * shape[2]
    if n_cells > DENSE_CELLS_PER_POINT * n_valid + DENSE_CELLS_MIN:
        perm = np.argsort(keys, kind='mergesort')
        return rows[perm], keys[perm], origin, cell, shape, np.zeros(0, dtype=np.int64)
    # counting sort by cell (stable: rows keep their order within a cell), which leaves the
    # first position of every cell in cell_start
    cell_start = np.zeros(n_cells + 1, dtype=np.int64)
    for k in range(n_valid):
        cell_start[keys[k] + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    order = np.empty(n_valid, dtype=np.int64)
    sorted_keys = np.empty(n_valid, dtype=np.int64)
    for k in range(n_valid):
        at = fill[keys[k]]
        order[at] = rows[k]
        sorted_keys[at] = keys[k]
        fill[keys[k]] = at + 1
    return order, sorted_keys, origin, cell, shape, cell_start


@njit_cached(error_model='numpy', _nrt=False)
def cell_index(x: float, lo: float, cell: float, count: int) -> int:
    """Cell index of coordinate x along one axis, clamped into [0, count)."""
    idx = int(math.floor((x - lo) / cell))
    if idx < 0:
        return 0
    if idx >= count:
        return count - 1
    return idx


@njit_cached(error_model='numpy', _nrt=False)
def cell_key(point: np.ndarray, origin: np.ndarray, cell: float, shape: np.ndarray,
             dim: int) -> int:
    """Cell key (x fastest) of a point [m]."""
    ix = cell_index(point[0], origin[0], cell, shape[0])
    iy = cell_index(point[1], origin[1], cell, shape[1])
    iz = 0
    if dim == 3:
        iz = cell_index(point[2], origin[2], cell, shape[2])
    return ix + shape[0] * (iy + shape[1] * iz)


@njit_cached(error_model='numpy', _nrt=False)
def _first_at_least(sorted_keys: np.ndarray, key: int) -> int:
    """Index of the first entry >= key in the ascending ``sorted_keys`` (its length if none)."""
    lo = 0
    hi = sorted_keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit_cached(error_model='numpy', _nrt=False)
def _run_bounds(sorted_keys: np.ndarray, cell_start: np.ndarray, first_key: int,
                last_key: int) -> tuple[int, int]:
    """(start, stop) in ``order`` of the rows in the cells first_key..last_key (a run of cells
    adjacent in x): from the first-row table when there is one, else by binary search.
    """
    if cell_start.shape[0]:
        return cell_start[first_key], cell_start[last_key + 1]
    return _first_at_least(sorted_keys, first_key), _first_at_least(sorted_keys, last_key + 1)


@njit_cached(error_model='numpy', _nrt=False)
def gather_candidates(points: np.ndarray, i: int, order: np.ndarray, sorted_keys: np.ndarray,
                      origin: np.ndarray, cell: float, shape: np.ndarray,
                      cell_start: np.ndarray, dim: int, out: np.ndarray) -> int:
    """Write into ``out`` the rows in the cells around point ``points[i]``; return how many.

    The rows are a superset of those within the cell side of ``point``; the caller filters by
    distance. ``out`` must hold at least len(order) entries.
    """
    n_out = 0
    if order.shape[0] == 0:
        return 0
    # floor without clamping: a query point outside the grid still finds its adjacent cells
    fx = int(math.floor((points[i, 0] - origin[0]) / cell))
    fy = int(math.floor((points[i, 1] - origin[1]) / cell))
    fz = 0
    if dim == 3:
        fz = int(math.floor((points[i, 2] - origin[2]) / cell))
    x0 = max(fx - 1, 0)
    x1 = min(fx + 1, shape[0] - 1)
    if x0 > x1:
        return 0
    z_lo = 0
    z_hi = 0
    if dim == 3:
        z_lo = max(fz - 1, 0)
        z_hi = min(fz + 1, shape[2] - 1)
    for iz in range(z_lo, z_hi + 1):
        for iy in range(max(fy - 1, 0), min(fy + 1, shape[1] - 1) + 1):
            base = shape[0] * (iy + shape[1] * iz)
            start, stop = _run_bounds(sorted_keys, cell_start, base + x0, base + x1)
            for s in range(start, stop):
                out[n_out] = order[s]
                n_out += 1
    return n_out


@njit_cached(error_model='numpy')
def _pairs_within(positions: np.ndarray, valid: np.ndarray, radius_m: float, dim: int,
                  order: np.ndarray, sorted_keys: np.ndarray, origin: np.ndarray, cell: float,
                  shape: np.ndarray, cell_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = positions.shape[0]
    counts = np.zeros(n + 1, dtype=np.int64)
    buf = np.empty(max(order.shape[0], 1), dtype=np.int64)
    r_sq = radius_m * radius_m
    # two passes (count, fill) keep memory at exactly the number of pairs
    total = 0
    for i in range(n):
        if not valid[i]:
            continue
        m = gather_candidates(positions, i, order, sorted_keys, origin, cell, shape,
                              cell_start, dim, buf)
        for s in range(m):
            j = buf[s]
            if j == i:
                continue
            d_sq = 0.0
            for c in range(dim):
                d = positions[j, c] - positions[i, c]
                d_sq += d * d
            if d_sq <= r_sq:
                counts[i + 1] += 1
        total += counts[i + 1]
    indptr = np.cumsum(counts)
    indices = np.empty(total, dtype=np.int64)
    fill = indptr[:-1].copy()
    for i in range(n):
        if not valid[i]:
            continue
        m = gather_candidates(positions, i, order, sorted_keys, origin, cell, shape,
                              cell_start, dim, buf)
        for s in range(m):
            j = buf[s]
            if j == i:
                continue
            d_sq = 0.0
            for c in range(dim):
                d = positions[j, c] - positions[i, c]
                d_sq += d * d
            if d_sq <= r_sq:
                indices[fill[i]] = j
                fill[i] += 1
    return indptr, indices


def neighbours_within(positions: npt.ArrayLike, radius_m: float, dim: int = 3,
                      valid: npt.ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """All neighbours of every row within ``radius_m`` (grid search).

    Args:
        positions: (N, 3) positions [m].
        radius_m: search radius [m] (> 0); a neighbour at exactly this distance is included.
        dim: 2 (horizontal distance) or 3.
        valid: optional (N,) bool; invalid rows neither search nor are found.

    Returns:
        (indptr, indices): CSR lists, row i's neighbours are indices[indptr[i]:indptr[i+1]]
        (unordered, never i itself).
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f'positions: expected shape (N, 3), got {positions.shape}')
    if valid is None:
        valid = np.isfinite(positions).all(axis=1)
    if not radius_m > 0:
        raise ValueError(f'radius_m: expected > 0, got {radius_m}')
    grid = Grid(positions, valid, radius_m, dim)
    return _pairs_within(positions, np.ascontiguousarray(valid, dtype=np.bool_), float(radius_m),
                         int(dim), grid.order, grid.sorted_keys, grid.origin, grid.cell_m,
                         grid.shape, grid.cell_start)


@njit_cached(error_model='numpy')
def _nearest(positions: np.ndarray, max_shells: int, order: np.ndarray, sorted_keys: np.ndarray,
             origin: np.ndarray, cell: float, shape: np.ndarray, cell_start: np.ndarray
             ) -> np.ndarray:
    n = positions.shape[0]
    nearest = np.full(n, np.nan)
    widest = max(shape[0], max(shape[1], shape[2]))
    for i in range(n):
        fx = cell_index(positions[i, 0], origin[0], cell, shape[0])
        fy = cell_index(positions[i, 1], origin[1], cell, shape[1])
        fz = cell_index(positions[i, 2], origin[2], cell, shape[2])
        best_sq = np.inf
        # Shells of cells at Chebyshev distance s from the point's own; a row in shell s + 1
        # lies more than s cell sides away, so the best is final once within s cell sides
        # (or once the shells cover the grid).
        for s in range(min(max_shells + 1, widest)):
            for iz in range(max(fz - s, 0), min(fz + s, shape[2] - 1) + 1):
                for iy in range(max(fy - s, 0), min(fy + s, shape[1] - 1) + 1):
                    base = shape[0] * (iy + shape[1] * iz)
                    # on the shell's faces in y or z the whole x run, inside only its two ends
                    full_run = abs(iz - fz) == s or abs(iy - fy) == s
                    for side in range(1 if full_run else 2):
                        if full_run:
                            x0 = max(fx - s, 0)
                            x1 = min(fx + s, shape[0] - 1)
                        else:
                            x0 = fx - s if side == 0 else fx + s
                            x1 = x0
                            if x0 < 0 or x0 >= shape[0]:
                                continue
                        start, stop = _run_bounds(sorted_keys, cell_start, base + x0,
                                                  base + x1)
                        for k in range(start, stop):
                            j = order[k]
                            if j == i:
                                continue
                            dx = positions[j, 0] - positions[i, 0]
                            dy = positions[j, 1] - positions[i, 1]
                            dz = positions[j, 2] - positions[i, 2]
                            d_sq = dx * dx + dy * dy + dz * dz
                            if d_sq < best_sq:
                                best_sq = d_sq
            reach = s * cell
            if best_sq <= reach * reach or s == widest - 1:
                nearest[i] = math.sqrt(best_sq)
                break
    return nearest


def nearest_distances(positions: npt.ArrayLike, max_shells: int = 3) -> np.ndarray:
    """Distance from every row to its nearest other row, in 3D (grid search, exact).

    Args:
        positions: (N, 3) finite positions [m].
        max_shells: how many shells of cells around a row's own cell to search at most.

    Returns:
        (N,) distances [m]: inf for a lone row, NaN where the nearest row lies beyond
        ``max_shells`` shells (the caller finishes those another way: a cluster far from
        everything else, or a fleet spread along a line, which cubic cells do not fit).

    The cell side is the mean horizontal spacing (about one row per column of cells), so in
    a fleet spread over an area the search usually ends after the first shell.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f'positions: expected shape (N, 3), got {positions.shape}')
    if not np.isfinite(positions).all():
        raise ValueError('positions: expected finite values')
    n = len(positions)
    if n < 2:
        return np.full(n, np.inf)
    extent = positions.max(axis=0) - positions.min(axis=0)
    cell_m = max(math.sqrt(max(extent[0], 1.0) * max(extent[1], 1.0) / n), 1.0)
    grid = Grid(positions, np.ones(n, dtype=np.bool_), cell_m, 3)
    return _nearest(positions, int(max_shells), grid.order, grid.sorted_keys, grid.origin,
                    grid.cell_m, grid.shape, grid.cell_start)
