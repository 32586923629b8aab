"""Fast path cost estimation (paper Algorithm 3) in matrix form.

The joint path is a pass-by region matrix ``regions`` (N, M), row i = the pass-by regions
R_{i,1..m_i} of aircraft i padded with -1, column j = the j-th region of every aircraft
("temporal alignment": all aircraft change column together). For each column j the accumulation
N_{j,r} is the number of rows whose column j is region r; the speed of that cell is eq. 3,
``V = V_max / (1 + exp(N_{j,r} - N_cr,r))``, its travel time ``D_ij / V`` and
``J = sum_ij D_ij / V_ij``.

D_ij, the distance flown in the cell. The paper uses one constant L, "the average travel distance
within each region". With waypoints at region centroids (Alg. 1), every leg joins the centroids
of two adjacent regions and is sqrt(3) R long, and the hexagon edge they share bisects it (the
edge is the perpendicular bisector of the two centres). A pass-by region therefore holds half of
its incoming leg and half of its outgoing leg, whatever the turn angle:

    L = sqrt(3) R / 2 + sqrt(3) R / 2 = sqrt(3) R      (433 m for R = 250 m)

exactly, not on average. (For comparison, the mean chord of random straight lines crossing a
hexagon, Cauchy's pi A / P, is pi sqrt(3) R / 4 = 340 m; it does not describe centroid-routed
paths.) ``mean_region_travel_distance_m`` returns this L, and ``joint_cost`` uses it when no
distance matrix is given. The planners pass the per-cell distance of the same half-leg rule
instead, which equals L for every ordinary pass-by region and differs only where the paper's
assumption fails: the first and last pass-by regions (half of the leg from the actual origin or to
the actual destination), regions crossed through their open sub-cells, and tube ends.
"""

from collections.abc import Sequence
import math
from typing import cast

import numpy as np
import numpy.typing as npt

from uam_common.airspace import Airspace
from uam_guidance.speed_rule import inverse_sigmoid_speed


def mean_region_travel_distance_m(airspace: Airspace) -> float:
    """The paper's L for centroid-routed paths: sqrt(3) R [m] (derivation in the module doc)."""
    return math.sqrt(3.0) * airspace.region_radius_m


def pass_by_matrix(region_rows: Sequence[npt.ArrayLike],
                   distance_rows: Sequence[npt.ArrayLike] | None = None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
    """Pad per-aircraft region sequences into the matrices of Alg. 3.

    Args:
        region_rows: N sequences of region ids (pass-by regions).
        distance_rows: N sequences of in-region distances [m] of the same lengths, or None.

    Returns:
        (regions (N, M) int64 padded with -1, distances (N, M) padded with 0 or None).
    """
    rows = [np.asarray(r, dtype=np.int64).reshape(-1) for r in region_rows]
    m = max((r.size for r in rows), default=0)
    regions = np.full((len(rows), m), -1, dtype=np.int64)
    distances = None if distance_rows is None else np.zeros((len(rows), m))
    for i, r in enumerate(rows):
        regions[i, :r.size] = r
        if distances is not None:
            # distances is not None exactly when distance_rows is not None
            d = np.asarray(cast('Sequence[npt.ArrayLike]', distance_rows)[i],
                           dtype=float).reshape(-1)
            if d.size != r.size:
                raise ValueError(f'pass_by_matrix: row {i} has {r.size} regions but {d.size} '
                                 'distances')
            distances[i, :r.size] = d
    return regions, distances


def column_accumulation(regions: np.ndarray, n_regions: int) -> np.ndarray:
    """(M, R) number of aircraft per column and region (Alg. 3, first loop)."""
    n, m = regions.shape
    valid = regions >= 0
    cols = np.broadcast_to(np.arange(m), (n, m))
    flat = (cols * n_regions + np.where(valid, regions, 0))[valid]
    return np.bincount(flat, minlength=m * n_regions).reshape(m, n_regions)


def cell_state(regions: np.ndarray, distances: np.ndarray, n_regions: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 3's state of a set of aircraft: per column j and region r, the aircraft N_{j,r} and
    their summed in-region distance S_{j,r} [m].

    Args:
        regions: (N, M) pass-by region matrix, -1 padded.
        distances: (N, M) in-region distances [m].
        n_regions: R.

    Returns:
        (counts (M, R) int64, sums (M, R) [m]).
    """
    regions = np.asarray(regions, dtype=np.int64)
    if regions.ndim != 2:
        raise ValueError(f'regions must be an (N, M) matrix, got shape {regions.shape}')
    m = max(regions.shape[1], 1)
    valid = regions >= 0
    cols = np.broadcast_to(np.arange(regions.shape[1]), regions.shape)[valid]
    flat = cols * n_regions + regions[valid]
    counts = np.bincount(flat, minlength=m * n_regions).reshape(m, n_regions)
    sums = np.bincount(flat, weights=np.asarray(distances, dtype=float)[valid],
                       minlength=m * n_regions).reshape(m, n_regions)
    return counts.astype(np.int64), sums


def travel_time_matrix(airspace: Airspace, regions: np.ndarray,
                       distances: np.ndarray | None = None) -> np.ndarray:
    """The regional travel time matrix T of Alg. 3 [s] (zeros in padded cells).

    Args:
        airspace: gives N_cr and V_max per region (current values).
        regions: (N, M) pass-by region matrix, -1 padded.
        distances: (N, M) in-region distances [m]; None = the paper's constant L.
    """
    regions = np.asarray(regions, dtype=np.int64)
    if regions.ndim != 2:
        raise ValueError(f'regions must be an (N, M) matrix, got shape {regions.shape}')
    valid = regions >= 0
    if distances is None:
        distances = np.where(valid, mean_region_travel_distance_m(airspace), 0.0)
    counts = column_accumulation(regions, airspace.n_regions)
    safe = np.where(valid, regions, 0)
    n_cell = counts[np.arange(regions.shape[1])[None, :], safe]
    inv_v = inverse_sigmoid_speed(n_cell, airspace.critical_accumulation[safe],
                                  airspace.max_speed_mps[safe])
    return np.where(valid, distances * inv_v, 0.0)


def joint_cost(airspace: Airspace, regions: np.ndarray,
               distances: np.ndarray | None = None) -> float:
    """Estimated total cost J = sum(T) of Alg. 3 [s]."""
    return float(travel_time_matrix(airspace, regions, distances).sum())
