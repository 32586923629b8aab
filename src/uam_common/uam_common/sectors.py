"""Sectors of the airspace for the spatial split of the traffic between avoidance hosts.

With the split (``traffic_split: sectors``), avoidance host i owns sector i, and the simulator
sends it only the traffic of its sector plus a halo, instead of the whole fleet to every host
(docs/distributed.md, "Spatial split"). The sectors are vertical strips (all layers together)
cut at x boundaries placed so that each strip holds the same number of region centres: strip k
is ``bounds[k] <= x < bounds[k + 1]`` with ``bounds[0] = -inf`` and ``bounds[-1] = +inf``, so
every position, inside the airspace or not, lies in exactly one sector. The simulator and every
host compute the same sectors from the airspace and the host count alone; no message carries
them.

The halo of a sector is every aircraft whose x lies within ``halo_m`` of the strip. An agent
takes as neighbours only aircraft within its detection radius r_d (distance in 2D or 3D, never
less than |dx|), so with ``halo_m >= r_d`` a sector's message holds every neighbour each of its
aircraft would find in the whole traffic, and its commands are the same bit for bit (neighbours
are ordered by (distance, id), not by row).

numpy in, numpy out; no ROS. Units: metres, ENU.
"""

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from uam_common.airspace import Airspace

# Added to the detection radius for the halo [m]: a neighbour exactly at r_d stays in.
HALO_MARGIN_M = 1.0

BROADCAST = 'broadcast'
SECTORS = 'sectors'
TRAFFIC_SPLITS = (BROADCAST, SECTORS)
TRAFFIC_SPLIT_DESCRIPTION = (
    "'broadcast': every host takes /uam/traffic and serves the aircraft with id % host_count "
    "== host_index; 'sectors': host i takes /uam/traffic/sector_<i> (its sector and halo) and "
    'serves the aircraft in sector i, passing agents on at the borders (/uam/handover)')


def check_traffic_split(value: str) -> str | None:
    """None if ``value`` names a traffic split, else what was expected (a parameter check)."""
    if value in TRAFFIC_SPLITS:
        return None
    return f"expected one of {', '.join(TRAFFIC_SPLITS)}, got {value!r}"


class Sectors:
    """``count`` vertical strips over the regions of an airspace (module docstring).

    Args:
        region_centres_xy: (R, 2) horizontal centres of the regions of one layer [m].
        count: number of sectors (= avoidance hosts), >= 1.
        halo_m: halo width [m], at least the detection radius.
    """

    def __init__(self, region_centres_xy: np.ndarray, count: int, halo_m: float):
        centres = np.asarray(region_centres_xy, dtype=float).reshape(-1, 2)
        count = int(count)
        if count < 1:
            raise ValueError(f'sectors: count must be >= 1, got {count}')
        if len(centres) < count:
            raise ValueError(f'sectors: {count} sectors need at least as many regions, the '
                             f'airspace has {len(centres)}')
        if not (np.isfinite(halo_m) and halo_m >= 0):
            raise ValueError(f'sectors: halo_m must be finite and >= 0 [m], got {halo_m!r}')
        self.count = count
        self.halo_m = float(halo_m)
        # Cut half-way between two columns of centres (the pointy-top grid's centres share x
        # values), at the column gap whose cumulative count of centres is nearest each quantile.
        columns, per_column = np.unique(np.round(centres[:, 0], 6), return_counts=True)
        if len(columns) < count:
            raise ValueError(f'sectors: {count} sectors need at least as many columns of '
                             f'regions, the airspace has {len(columns)}')
        before = np.cumsum(per_column)[:-1]            # centres west of gap j (j = 0..C-2)
        cuts: list[float] = []
        previous = -1
        for k in range(1, count):
            gap = max(int(np.argmin(np.abs(before - k * len(centres) / count))), previous + 1)
            if gap >= len(before):
                raise ValueError(f"sectors: {count} sectors do not fit the airspace's "
                                 f'{len(columns)} columns of regions')
            cuts.append(0.5 * (columns[gap] + columns[gap + 1]))
            previous = gap
        self.bounds = np.concatenate([[-np.inf], np.asarray(cuts, dtype=float), [np.inf]])

    @classmethod
    def of_airspace(cls, airspace: 'Airspace', count: int, detection_radius_m: float
                    ) -> 'Sectors':
        """The sectors of a ``uam_common.airspace.Airspace`` for ``count`` hosts, with a halo of
        the detection radius (plus HALO_MARGIN_M).
        """
        return cls(airspace.centres[:airspace.regions_per_layer, :2], count,
                   float(detection_radius_m) + HALO_MARGIN_M)

    def sector_of(self, positions: np.ndarray) -> np.ndarray:
        """(N,) int64 sector of each (N, 3) or (N, 2) position [m]."""
        x = np.asarray(positions, dtype=float)[:, 0]
        return np.searchsorted(self.bounds, x, side='right').astype(np.int64) - 1

    def rows_for(self, sector: int, positions: np.ndarray) -> np.ndarray:
        """(N,) bool: the rows sector ``sector``'s message holds: its own and its halo."""
        x = np.asarray(positions, dtype=float)[:, 0]
        low, high = self.bounds[sector], self.bounds[sector + 1]
        return (x >= low - self.halo_m) & (x < high + self.halo_m)
