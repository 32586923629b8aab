"""Per-aircraft avoidance agents: path following plus ORCA, many agents per host.

Each agent holds only its own path (waypoints, revision) and target waypoint index, and computes
its command from its own state and the traffic it received, so a subset of the fleet computed in
another process from the same traffic gives exactly the same commands as the whole fleet at once
(the ROS avoidance host relies on this).

Target waypoint (path = origin or current position, region waypoints, destination; the first
target is waypoint 1). Before each command the target advances from waypoint i to i + 1 (never
past the destination), repeatedly, while either
- the aircraft is within ``waypoint_capture_radius_m`` of the target, or
- the target is behind it with respect to the next segment: (p - w_i) . n > 0 with
  n = unit(w_i - w_{i-1}) + unit(w_{i+1} - w_i), i.e. the aircraft has crossed the plane
  through w_i that bisects the incoming and the next leg (ORCA pushed it past the waypoint
  without coming close; turning back would only add conflicts). On a straight path this is
  the plane normal to the next leg. The plain test against the next leg alone,
  (p - w_i) . (w_{i+1} - w_i) > 0, would skip every waypoint at a turn sharper than 90 degrees
  as soon as it became the target (cutting the corner through other regions); the bisector
  does not, and for a U-turn (n = 0) only the capture radius applies.

Effective target point. In 3D with an airspace, a region waypoint stands for its region, a
prism over its layer's band: the agent aims at the waypoint's (x, y) and at its own altitude
clipped into that layer's band (so traffic spreads over a thick band instead of being pulled to
the centroid altitude, and moves vertically only to change layer through a tube). While the
aircraft is outside the band of its target's layer, the vertical part of the preferred velocity
comes first (up to v_max, at most the remaining height per step) and the horizontal part gets
the rest of v_max (at most the remaining horizontal distance per step): a layer change climbs
in the tube instead of drifting diagonally between the layers, outside every band. The
destination is always aimed at exactly. In 2D (dim = 2) everything is horizontal.

Preferred velocity: v_max toward the effective target; toward the destination the speed is
min(v_max, d / dt) so that the command does not overshoot it within one step. ORCA's altitude
band (dim 3 with an airspace) is the target layer's band widened to include the current
altitude, so that a climb or descent through a tube stays allowed, and (given the control gain)
corrected for the velocity lag so that the aircraft's position after the step stays inside.

Geofence (no-fly zones). With an airspace, every closed cell (a closed hexagon, or a closed
triangular sub-cell of an open hexagon) of the aircraft's own layer (``Airspace.layer_of`` of its
altitude; none between the bands) becomes one HARD half-plane of ORCA, n . v_xy <= offset, where
n is the unit vector from the aircraft to the closest point of the cell polygon and
offset = (d - lag n . v) / (dt - lag) with d = distance to the polygon - FENCE_MARGIN_M: the
aircraft's position after the step (first-order tracking, lag as for the band; lag = 0 without
a control gain: offset = d / dt) is at most d further toward the cell, so it stays outside (the
cell is convex and lies beyond the line n . x = n . p + d + margin). Offsets are kept
>= -FENCE_TOLERANCE_FRACTION v_max (and at most half the horizontal speed the altitude band
leaves) so that the hard set stays feasible with the speed bound; the price is that an aircraft
already within the margin and moving toward the cell may drift further in by at most its lag
distance (lag v_max = 4 m at l = 5 1/s, dt = 1 s), which the 5 m margin absorbs. A fence with
offset >= v_max is inactive (the speed bound implies it) and is not passed. An aircraft inside a
closed cell gets no fence from that cell, so it can leave (guidance routes it out). If ORCA
finds the hard set empty anyway (several fences around a corner), it drops that aircraft's
fences for the step and keeps the band; ``fence_drops`` counts these. When nothing is closed no
fence work is done and ORCA gets ``fences=None`` (results identical to an airspace without the
feature). Not covered: entering a closed prism vertically (fences are horizontal) and aircraft
between two bands (no layer, no fences).
"""

from collections.abc import Sequence
from typing import cast, TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from uam_avoidance.orca import orca_batch, OrcaParams

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from uam_common.airspace import Airspace

# Distance kept from a closed cell's boundary [m]; must exceed the lag distance lag * v_max
# (4 m at the simulator's l = 5 1/s, dt = 1 s) for the guarantee in the module docstring.
FENCE_MARGIN_M = 5.0
# Fence offsets are kept >= -this * v_max [m/s] (hard set feasible with the speed bound).
FENCE_TOLERANCE_FRACTION = 0.05
# Aircraft ids below this have their slot in an array as well as in the dict.
_DENSE_IDS = 1 << 22


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (M, 3) arrays, written out so that every row's result is the
    same whatever the batch it is computed in (subset hosts must match the whole fleet).
    """
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    norm = np.sqrt(_dot(vectors, vectors))
    safe = np.where(norm > 0.0, norm, 1.0)
    return np.where((norm > 0.0)[:, None], vectors / safe[:, None], 0.0)


class AvoidanceAgents:
    """Per-aircraft avoidance agents: each holds only its own path and target waypoint, and
    computes its command from its own state and the neighbour states it received (within r_d).
    """

    def __init__(self, params: OrcaParams, dim: int, airspace: 'Airspace | None' = None,
                 waypoint_capture_radius_m: float = 100.0, arrival_radius_m: float = 50.0,
                 control_gain_per_s: float | None = None):
        """Create an empty host.

        Args:
            params: ORCA parameters (time_step_s is the control period dt [s]).
            dim: 2 or 3.
            airspace: uam_common.airspace.Airspace for altitude bands (dim 3); optional.
            waypoint_capture_radius_m: distance at which a target waypoint counts as reached [m].
            arrival_radius_m: arrival distance to the destination [m] (informational: the
                simulator decides arrival).
            control_gain_per_s: the aircraft's velocity-tracking gain l [1/s]. When given (3D
                with an airspace), the altitude band handed to ORCA is corrected for the
                first-order lag so that the position after one step, not the command, stays in
                the band (without it a climb at 20 m/s overshoots a band edge by about
                v_z (1 - e^(-l dt)) / l = 4 m at l = 5). Every host of a fleet must use the
                same value as the simulator's scenario for identical results.
        """
        if not isinstance(params, OrcaParams):
            raise TypeError(f'params: expected OrcaParams, got {type(params).__name__}')
        if dim not in (2, 3):
            raise ValueError(f'dim: expected 2 or 3, got {dim!r}')
        if not waypoint_capture_radius_m > 0:
            raise ValueError('waypoint_capture_radius_m: expected a radius > 0 [m], got '
                             f'{waypoint_capture_radius_m!r}')
        self.params = params
        self.dim = dim
        self.airspace = airspace
        self.waypoint_capture_radius_m = float(waypoint_capture_radius_m)
        self.arrival_radius_m = float(arrival_radius_m)
        self._clip_z = dim == 3 and airspace is not None
        self._lag_s = None
        if control_gain_per_s is not None:
            if not control_gain_per_s > 0:
                raise ValueError('control_gain_per_s: expected a gain > 0 [1/s], got '
                                 f'{control_gain_per_s!r}')
            dt = params.time_step_s
            lag = -np.expm1(-control_gain_per_s * dt) / control_gain_per_s
            if dt - lag > 1e-6 * dt:
                self._lag_s = float(lag)
        self._paths: dict[int, np.ndarray] = {}
        self._bands: dict[int, np.ndarray] = {}      # (m, 2) layer band of every waypoint
        self._target: dict[int, int] = {}
        self._revision: dict[int, int] = {}
        # Per-agent cache of the waypoints around the target (rows = slots), so that a step is
        # a few vectorised operations; refreshed only when a target or a path changes.
        self._slot: dict[int, int] = {}
        self._free: list[int] = []
        # the same mapping as an array for ids below _DENSE_IDS (-1: no agent), so that a step
        # looks the slots of all its aircraft up at once
        self._slot_of = np.full(0, -1, dtype=np.int64)
        # rows of the cache (set by _allocate): previous / target / next waypoint [m], their
        # layer bands [m], whether each aims at the own altitude, whether a next one exists
        self._prev: np.ndarray
        self._tgt: np.ndarray
        self._nxt: np.ndarray
        self._prev_band: np.ndarray
        self._tgt_band: np.ndarray
        self._nxt_band: np.ndarray
        self._tgt_clip: np.ndarray
        self._nxt_clip: np.ndarray
        self._has_next: np.ndarray
        self._capacity = 0
        self._allocate(64)
        self._cells_version: int | None = None
        self._cells: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.fence_drops = 0                  # agent-steps whose fences ORCA had to drop
        self.last_fence_dropped: list[int] = []   # aircraft ids of the last commands() call

    def _allocate(self, capacity: int) -> None:
        old = self._capacity
        names = {'_prev': 3, '_tgt': 3, '_nxt': 3, '_prev_band': 2, '_tgt_band': 2,
                 '_nxt_band': 2}
        for name, width in names.items():
            grown: np.ndarray = np.zeros((capacity, width))
            if old:
                grown[:old] = getattr(self, name)
            setattr(self, name, grown)
        for name in ('_tgt_clip', '_nxt_clip', '_has_next'):
            grown = np.zeros(capacity, dtype=bool)
            if old:
                grown[:old] = getattr(self, name)
            setattr(self, name, grown)
        self._free.extend(range(capacity - 1, old - 1, -1))
        self._capacity = capacity

    def _assign_slot(self, aircraft_id: int) -> None:
        if aircraft_id in self._slot:
            return
        if not self._free:
            self._allocate(2 * self._capacity)
        slot = self._free.pop()
        self._slot[aircraft_id] = slot
        if 0 <= aircraft_id < _DENSE_IDS:
            if aircraft_id >= self._slot_of.size:
                grown = np.full(max(aircraft_id + 1, 2 * self._slot_of.size), -1, dtype=np.int64)
                grown[:self._slot_of.size] = self._slot_of
                self._slot_of = grown
            self._slot_of[aircraft_id] = slot

    def _slots(self, aircraft_ids: np.ndarray) -> np.ndarray:
        """(M,) slot of each aircraft id, -1 for ids without an agent."""
        ids = np.asarray(aircraft_ids, dtype=np.int64)
        out = np.full(ids.size, -1, dtype=np.int64)
        dense = (ids >= 0) & (ids < self._slot_of.size)
        out[dense] = self._slot_of[ids[dense]]
        for k in np.flatnonzero(~dense & (ids >= _DENSE_IDS) | ~dense & (ids < 0)).tolist():
            out[k] = self._slot.get(int(ids[k]), -1)
        return out

    def _load(self, aircraft_id: int) -> None:
        """Refresh the cache rows of an aircraft from its path and target index."""
        slot = self._slot[aircraft_id]
        path = self._paths[aircraft_id]
        bands = self._bands[aircraft_id]
        index = self._target[aircraft_id]
        last = len(path) - 1
        self._prev[slot] = path[index - 1]
        self._prev_band[slot] = bands[index - 1]
        self._tgt[slot] = path[index]
        self._tgt_band[slot] = bands[index]
        self._tgt_clip[slot] = index < last
        self._has_next[slot] = index < last
        if index < last:
            self._nxt[slot] = path[index + 1]
            self._nxt_band[slot] = bands[index + 1]
            self._nxt_clip[slot] = index + 1 < last

    # -- paths ----------------------------------------------------------------------------------

    def set_path(self, aircraft_id: int, waypoints: np.ndarray, revision: int = 0) -> None:
        """Give an aircraft a new path; its target becomes waypoint 1.

        Args:
            aircraft_id: the aircraft.
            waypoints: (m, 3) with m >= 2: start (origin or current position), region
                waypoints, destination [m].
            revision: the guidance revision the path belongs to.

        Raises:
            ValueError naming the aircraft when the waypoints are not (m >= 2, 3) and finite.
        """
        aircraft_id = int(aircraft_id)
        path = np.array(waypoints, dtype=float)
        if path.ndim != 2 or path.shape[1] != 3 or path.shape[0] < 2:
            raise ValueError(f'aircraft {aircraft_id}: waypoints must have shape (m >= 2, 3), '
                             f'got {path.shape}')
        if not np.isfinite(path).all():
            raise ValueError(f'aircraft {aircraft_id}: waypoints must be finite [m]')
        if self._clip_z:
            bands = np.asarray(cast('Airspace', self.airspace).band_of(path),
                               dtype=float).reshape(-1, 2)
        else:
            bands = np.column_stack([path[:, 2], path[:, 2]])
        self._assign_slot(aircraft_id)
        self._paths[aircraft_id] = path
        self._bands[aircraft_id] = bands
        self._target[aircraft_id] = 1
        self._revision[aircraft_id] = int(revision)
        self._load(aircraft_id)

    def set_paths(self, aircraft_ids: npt.ArrayLike, waypoint_lists: Sequence[npt.ArrayLike],
                  revision: int = 0) -> None:
        """``set_path`` for many aircraft at once (one band lookup, cache rows in bulk).

        Args:
            aircraft_ids: (M,) aircraft.
            waypoint_lists: M arrays (m_i >= 2, 3) [m], as for ``set_path``.
            revision: the guidance revision the paths belong to.

        Raises:
            ValueError naming the first aircraft whose waypoints are malformed (none is set).
        """
        ids = [int(a) for a in np.asarray(aircraft_ids, dtype=np.int64).reshape(-1)]
        if len(ids) != len(waypoint_lists):
            raise ValueError(f'set_paths: {len(ids)} aircraft but {len(waypoint_lists)} paths')
        if not ids:
            return
        paths = [np.asarray(w, dtype=float) for w in waypoint_lists]
        for aircraft_id, path in zip(ids, paths):
            if path.ndim != 2 or path.shape[1] != 3 or path.shape[0] < 2:
                raise ValueError(f'aircraft {aircraft_id}: waypoints must have shape (m >= 2, 3), '
                                 f'got {path.shape}')
        flat = np.concatenate(paths)        # a copy: later changes of the inputs do not leak
        if not np.isfinite(flat).all():
            bad = next(a for a, p in zip(ids, paths) if not np.isfinite(p).all())
            raise ValueError(f'aircraft {bad}: waypoints must be finite [m]')
        if self._clip_z:
            flat_bands = np.asarray(cast('Airspace', self.airspace).band_of(flat),
                                    dtype=float).reshape(-1, 2)
        else:
            flat_bands = np.column_stack([flat[:, 2], flat[:, 2]])
        bounds = np.cumsum([len(p) for p in paths])[:-1]
        revision = int(revision)
        for aircraft_id, path, bands in zip(ids, np.split(flat, bounds),
                                            np.split(flat_bands, bounds)):
            self._assign_slot(aircraft_id)
            self._paths[aircraft_id] = path
            self._bands[aircraft_id] = bands
            self._target[aircraft_id] = 1
            self._revision[aircraft_id] = revision
        # Cache rows of target 1 for all of them at once (what _load does one by one).
        slots = np.array([self._slot[a] for a in ids], dtype=np.int64)
        start = np.concatenate([[0], bounds])
        length = np.diff(np.concatenate([start, [len(flat)]]))
        has_next = length > 2
        self._prev[slots] = flat[start]
        self._prev_band[slots] = flat_bands[start]
        self._tgt[slots] = flat[start + 1]
        self._tgt_band[slots] = flat_bands[start + 1]
        self._tgt_clip[slots] = has_next
        self._has_next[slots] = has_next
        nxt = np.flatnonzero(has_next)
        self._nxt[slots[nxt]] = flat[start[nxt] + 2]
        self._nxt_band[slots[nxt]] = flat_bands[start[nxt] + 2]
        self._nxt_clip[slots[nxt]] = length[nxt] > 3

    def remove(self, aircraft_id: int) -> None:
        """Forget an aircraft (arrived or cancelled); unknown ids are ignored."""
        aircraft_id = int(aircraft_id)
        for table in (self._paths, self._bands, self._target, self._revision):
            table.pop(aircraft_id, None)
        slot = self._slot.pop(aircraft_id, None)
        if slot is not None:
            self._free.append(slot)
            if 0 <= aircraft_id < self._slot_of.size:
                self._slot_of[aircraft_id] = -1

    def has(self, aircraft_id: int) -> bool:
        return int(aircraft_id) in self._paths

    def path(self, aircraft_id: int) -> np.ndarray:
        """(m, 3) current waypoints of the aircraft [m] (a copy)."""
        return self._paths[int(aircraft_id)].copy()

    def target_index(self, aircraft_id: int) -> int:
        return self._target[int(aircraft_id)]

    def revision(self, aircraft_id: int) -> int:
        return self._revision[int(aircraft_id)]

    @property
    def ids(self) -> np.ndarray:
        return np.array(sorted(self._paths), dtype=np.int64)

    # -- commands -------------------------------------------------------------------------------

    def _aim(self, points: np.ndarray, bands: np.ndarray, clip: np.ndarray,
             z_m: np.ndarray) -> np.ndarray:
        """Effective aim points: region waypoints take the own altitude clipped to their band."""
        out = points.copy()
        if self._clip_z:
            out[:, 2] = np.where(clip, np.minimum(np.maximum(z_m, bands[:, 0]), bands[:, 1]),
                                 points[:, 2])
        return out

    def _flat(self, vectors: np.ndarray) -> np.ndarray:
        if self.dim == 2:
            vectors[:, 2] = 0.0
        return vectors

    def _advance_check(self, slots: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """(M,) bool: the target of each aircraft is captured or behind (module docstring)."""
        z = positions[:, 2]
        has_next = self._has_next[slots]
        always = np.ones(len(slots), dtype=bool)
        target = self._aim(self._tgt[slots], self._tgt_band[slots], self._tgt_clip[slots], z)
        previous = self._aim(self._prev[slots], self._prev_band[slots], always, z)
        following = self._aim(self._nxt[slots], self._nxt_band[slots], self._nxt_clip[slots], z)
        offset = self._flat(positions - target)
        captured = _dot(offset, offset) <= self.waypoint_capture_radius_m ** 2
        normal = (_unit_rows(self._flat(target - previous))
                  + _unit_rows(self._flat(following - target)))
        behind = (_dot(normal, normal) > 1e-12) & (_dot(offset, normal) > 0.0)
        return has_next & (captured | behind)

    def _preferred(self, aircraft_ids: Sequence[int] | np.ndarray, positions: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Advance targets, then (M, 3) preferred velocities [m/s] and (M, 2) z bands [m]."""
        slots = self._slots(np.asarray(aircraft_ids, dtype=np.int64))
        pending = np.arange(len(aircraft_ids))
        while pending.size:
            advance = self._advance_check(slots[pending], positions[pending])
            moved = pending[advance]
            for k in moved.tolist():
                aircraft_id = int(aircraft_ids[k])
                self._target[aircraft_id] += 1
                self._load(aircraft_id)
            pending = moved
        z = positions[:, 2]
        target = self._aim(self._tgt[slots], self._tgt_band[slots], self._tgt_clip[slots], z)
        offset = self._flat(target - positions)
        distance = np.sqrt(_dot(offset, offset))
        v_max = self.params.max_speed_mps
        final = ~self._has_next[slots]
        speed = np.where(final, np.minimum(v_max, distance / self.params.time_step_s), v_max)
        scale = np.where(distance > 0.0, speed / np.where(distance > 0.0, distance, 1.0), 0.0)
        preferred = offset * scale[:, None]
        band = self._tgt_band[slots]
        if self._clip_z:
            # Outside the target layer's band (a layer change, or left between layers by a
            # replan): the vertical part first, at up to v_max, the horizontal one gets the rest.
            climb = np.minimum(np.maximum(z, band[:, 0]), band[:, 1]) - z
            level = ~final & (climb != 0.0)
            if level.any():
                dt = self.params.time_step_s
                v_z = np.sign(climb) * np.minimum(v_max, np.abs(climb) / dt)
                horizontal = offset[:, :2]
                h_norm = np.sqrt(horizontal[:, 0] ** 2 + horizontal[:, 1] ** 2)
                h_speed = np.minimum(np.sqrt(np.maximum(v_max ** 2 - v_z ** 2, 0.0)), h_norm / dt)
                h_scale = np.where(h_norm > 0.0, h_speed / np.where(h_norm > 0.0, h_norm, 1.0),
                                   0.0)
                preferred[level, :2] = horizontal[level] * h_scale[level, None]
                preferred[level, 2] = v_z[level]
        z_bands = np.column_stack([np.minimum(band[:, 0], z), np.maximum(band[:, 1], z)])
        return preferred, z_bands

    def preferred_velocity(self, aircraft_id: int, position: np.ndarray
                           ) -> tuple[np.ndarray, tuple[float, float]]:
        """Advance the target and return the preferred velocity [m/s] and the ORCA z band [m]."""
        preferred, z_bands = self._preferred([int(aircraft_id)],
                                             np.asarray(position, dtype=float).reshape(1, 3))
        return preferred[0], (float(z_bands[0, 0]), float(z_bands[0, 1]))

    def _closed_cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Closed cells of the airspace, cached per status_version, or None if none is closed.

        Returns (vertices (C, 6, 2) counter-clockwise, triangles repeat their last vertex;
        layer (C,); centre (C, 2) of the bounding circle; radius (C,) [m]).
        """
        airspace = cast('Airspace', self.airspace)     # only called with an airspace
        version = airspace.status_version
        if version == self._cells_version:
            return self._cells
        closed = np.asarray(airspace.closed_regions, dtype=bool)
        subcells = np.asarray(airspace.closed_subcells, dtype=bool) & ~closed[:, None]
        polygons, regions = [], []
        for rid in np.flatnonzero(closed).tolist():
            polygons.append(airspace.hexagon_vertices(rid)[:, :2])
            regions.append(rid)
        for rid, sub in zip(*np.nonzero(subcells)):
            tri = airspace.subcell_vertices(int(rid), int(sub))[:, :2]
            polygons.append(np.vstack([tri, tri[[2, 2, 2]]]))
            regions.append(int(rid))
        cells = None
        if polygons:
            vertices = np.array(polygons, dtype=float)
            centre = vertices.mean(axis=1)
            radius = np.sqrt(((vertices - centre[:, None, :]) ** 2).sum(axis=2)).max(axis=1)
            layer = np.asarray(airspace.region_layer)[np.array(regions, dtype=np.int64)]
            cells = (vertices, layer.astype(np.int64), centre, radius)
        self._cells = cells
        self._cells_version = version
        return cells

    def fences(self, positions: np.ndarray, velocities: np.ndarray,
               z_bands: np.ndarray | None = None) -> np.ndarray | None:
        """Geofence half-planes of aircraft (module docstring) in orca_batch's layout.

        Args:
            positions: (M, 3) [m]. velocities: (M, 3) [m/s] (finite).
            z_bands: (M, 2) the altitude bands handed to ORCA [m] (3D), to keep the fences
                feasible with the vertical speed the band forces; None in 2D.

        Returns:
            (M, K, 3) rows (n_x, n_y, offset [m/s]) meaning n . v_xy <= offset, NaN rows
            unused, ordered by cell; None when no aircraft has an active fence. Each row
            depends only on that aircraft's own state (subset hosts agree with the fleet).
        """
        if self.airspace is None:
            return None
        cells = self._closed_cells()
        if cells is None:
            return None
        vertices, cell_layer, centre, radius = cells
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
        m = positions.shape[0]
        if m == 0:
            return None
        v_max = self.params.max_speed_mps
        dt = self.params.time_step_s
        lag = self._lag_s if self._lag_s is not None else 0.0
        # a cell further than this cannot give an active fence (offset < v_max)
        reach = v_max * dt + FENCE_MARGIN_M + lag * v_max + 1.0
        layer = self.airspace.layer_of(positions[:, 2])
        xy = positions[:, :2]
        gap_x = xy[:, None, 0] - centre[None, :, 0]
        gap_y = xy[:, None, 1] - centre[None, :, 1]
        near = ((np.sqrt(gap_x * gap_x + gap_y * gap_y) < radius[None, :] + reach)
                & (layer[:, None] == cell_layer[None, :]) & (layer[:, None] >= 0))
        agent, cell = np.nonzero(near)          # row-major: by agent, then by cell
        if agent.size == 0:
            return None
        p = xy[agent]                                            # (P, 2)
        a = vertices[cell]                                       # (P, 6, 2)
        edge = np.roll(a, -1, axis=1) - a
        rel_x = p[:, None, 0] - a[:, :, 0]
        rel_y = p[:, None, 1] - a[:, :, 1]
        edge_sq = edge[:, :, 0] * edge[:, :, 0] + edge[:, :, 1] * edge[:, :, 1]
        degenerate = edge_sq <= 0.0
        safe_sq = np.where(degenerate, 1.0, edge_sq)
        t = np.clip((rel_x * edge[:, :, 0] + rel_y * edge[:, :, 1]) / safe_sq, 0.0, 1.0)
        to_x = a[:, :, 0] + t * edge[:, :, 0] - p[:, None, 0]   # aircraft -> closest point
        to_y = a[:, :, 1] + t * edge[:, :, 1] - p[:, None, 1]
        dist_edge = np.sqrt(to_x * to_x + to_y * to_y)
        dist_edge = np.where(degenerate & (np.arange(6) > 0)[None, :], np.inf, dist_edge)
        cross = edge[:, :, 0] * rel_y - edge[:, :, 1] * rel_x
        inside = np.where(degenerate, True, cross > 0.0).all(axis=1)
        k = np.argmin(dist_edge, axis=1)
        rows = np.arange(agent.size)
        dist = dist_edge[rows, k]
        ex = edge[rows, k, 0]
        ey = edge[rows, k, 1]
        e_len = np.sqrt(np.where(degenerate[rows, k], 1.0, edge_sq[rows, k]))
        # on the boundary the direction to the closest point is undefined: the inward normal
        # of that edge (counter-clockwise polygon: left of the edge)
        on = dist <= 0.0
        safe_dist = np.where(on, 1.0, dist)
        n_x = np.where(on, -ey / e_len, to_x[rows, k] / safe_dist)
        n_y = np.where(on, ex / e_len, to_y[rows, k] / safe_dist)
        d = dist - FENCE_MARGIN_M
        v = velocities[agent]
        offset = (d - lag * (n_x * v[:, 0] + n_y * v[:, 1])) / (dt - lag)
        floor = FENCE_TOLERANCE_FRACTION * v_max
        if z_bands is not None:
            # the band may force a vertical speed; keep the fences within half of the
            # horizontal speed it leaves (the band's own bounds stay inside 0.999 v_max)
            z = positions[agent, 2]
            bands = np.asarray(z_bands, dtype=float).reshape(-1, 2)[agent]
            cap = 0.999 * v_max
            v_z = np.maximum(np.maximum(np.minimum((bands[:, 0] - z) / dt, cap),
                                        -np.maximum((bands[:, 1] - z) / dt, -cap)), 0.0)
            floor = np.minimum(floor, 0.5 * np.sqrt(np.maximum(v_max * v_max - v_z * v_z, 0.0)))
        offset = np.maximum(offset, -floor)
        # An aircraft caught inside a closed cell gets no fence at all until it is out: a fence
        # of a neighbouring closed cell (R1 beside a closed R0, or the next closed sub-cell)
        # would otherwise trap it at their shared edge.
        caught = np.zeros(m, dtype=bool)
        caught[agent[inside]] = True
        keep = ~caught[agent] & (offset < v_max)
        if not keep.any():
            return None
        agent = agent[keep]
        # rank of every fence within its agent (agents are sorted): the row it goes into
        first = np.searchsorted(agent, agent, side='left')
        slot = np.arange(agent.size) - first
        out = np.full((m, int(slot.max()) + 1, 3), np.nan)
        out[agent, slot, 0] = n_x[keep]
        out[agent, slot, 1] = n_y[keep]
        out[agent, slot, 2] = offset[keep]
        return out

    def commands(self, own_ids: np.ndarray, traffic_ids: np.ndarray, positions: np.ndarray,
                 velocities: np.ndarray) -> tuple[np.ndarray, dict[int, str]]:
        """Velocity commands of this host's aircraft for one step.

        Args:
            own_ids: (M,) aircraft to compute commands for; each must be in traffic_ids and have
                a path.
            traffic_ids: (N,) every aircraft of the traffic (own and neighbours).
            positions: (N, 3) positions [m]. velocities: (N, 3) velocities [m/s].

        Returns:
            ((M, 3) velocity commands [m/s], {aircraft id: reason} for the excluded ones, whose
            rows are zero). An excluded aircraft does not stop the others.
        """
        own_ids = np.asarray(own_ids, dtype=np.int64).reshape(-1)
        traffic_ids = np.asarray(traffic_ids, dtype=np.int64).reshape(-1)
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
        n = len(traffic_ids)
        if positions.shape[0] != n or velocities.shape[0] != n:
            raise ValueError(f'positions and velocities must have one row per traffic id '
                             f'({n}), got {positions.shape} and {velocities.shape}')
        m = len(own_ids)
        commands = np.zeros((m, 3))
        excluded: dict[int, str] = {}
        if n:
            sorter = np.argsort(traffic_ids, kind='stable')
            sorted_ids = traffic_ids[sorter]
            slot = np.minimum(np.searchsorted(sorted_ids, own_ids), n - 1)
            found = sorted_ids[slot] == own_ids
            rows = sorter[slot]
        else:
            found = np.zeros(m, dtype=bool)
            rows = np.zeros(m, dtype=np.int64)
        finite = np.zeros(m, dtype=bool)
        finite[found] = (np.isfinite(positions[rows[found]]).all(axis=1)
                         & np.isfinite(velocities[rows[found]]).all(axis=1))
        has_path = self._slots(own_ids) >= 0
        runs = found & has_path & finite
        for r in np.flatnonzero(~runs).tolist():
            aircraft_id = int(own_ids[r])
            if not found[r]:
                excluded[aircraft_id] = f'aircraft {aircraft_id}: not in the traffic'
            elif not has_path[r]:
                excluded[aircraft_id] = f'aircraft {aircraft_id}: no path (set_path never called)'
            else:
                excluded[aircraft_id] = f'aircraft {aircraft_id}: non-finite position or velocity'
        if not runs.any():
            return commands, excluded
        own_r = np.flatnonzero(runs)
        agent_rows = rows[own_r]
        preferred_own, bands_own = self._preferred(own_ids[own_r], positions[agent_rows])
        preferred = np.zeros((n, 3))
        preferred[agent_rows] = preferred_own
        bands = None
        if self._clip_z:
            # Only the agents' own rows are used; the others get a harmless valid band.
            bands = np.column_stack([positions[:, 2], positions[:, 2]])
            bands[~np.isfinite(bands)] = 0.0
            if self._lag_s is not None:
                # z(t + dt) = z + v_c dt - (v_c - v_z) lag: bound that, not z + v_c dt.
                dt = self.params.time_step_s
                z = positions[agent_rows, 2]
                drift = velocities[agent_rows, 2] * self._lag_s
                bands_own = z[:, None] + dt * (bands_own - z[:, None] - drift[:, None]) / (
                    dt - self._lag_s)
            bands[agent_rows] = bands_own
        fences = None
        own_fences = self.fences(positions[agent_rows], velocities[agent_rows],
                                 bands_own if self._clip_z else None)
        if own_fences is not None:
            fences = np.full((n, own_fences.shape[1], 3), np.nan)
            fences[agent_rows] = own_fences
        result = orca_batch(traffic_ids, positions, velocities, preferred, self.params,
                            dim=self.dim, z_bands=bands, agent_index=agent_rows,
                            fences=fences)
        self.last_fence_dropped = []
        if fences is not None and result.fence_dropped is not None \
                and result.fence_dropped.any():
            self.last_fence_dropped = own_ids[own_r][result.fence_dropped].tolist()
            self.fence_drops += len(self.last_fence_dropped)
        commands[own_r] = result.velocities
        for aircraft_id, reason in result.excluded.items():
            excluded[int(aircraft_id)] = reason
        return commands, excluded
