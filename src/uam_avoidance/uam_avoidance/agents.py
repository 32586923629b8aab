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
the centroid altitude, and moves vertically only to change layer through a tube). The
destination is always aimed at exactly. In 2D (dim = 2) everything is horizontal.

Preferred velocity: v_max toward the effective target; toward the destination the speed is
min(v_max, d / dt) so that the command does not overshoot it within one step. ORCA's altitude
band (dim 3 with an airspace) is the target layer's band widened to include the current
altitude, so that a climb or descent through a tube stays allowed.
"""

import numpy as np

from uam_avoidance.orca import orca_batch, OrcaParams


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = float(np.sqrt(vector @ vector))
    return vector / norm if norm > 0.0 else np.zeros(3)


class AvoidanceAgents:
    """Per-aircraft avoidance agents: each holds only its own path and target waypoint, and
    computes its command from its own state and the neighbour states it received (within r_d).
    """

    def __init__(self, params: OrcaParams, dim: int, airspace=None,
                 waypoint_capture_radius_m: float = 100.0, arrival_radius_m: float = 50.0):
        """Create an empty host.

        Args:
            params: ORCA parameters (time_step_s is the control period dt [s]).
            dim: 2 or 3.
            airspace: uam_guidance.airspace.Airspace for altitude bands (dim 3); optional.
            waypoint_capture_radius_m: distance at which a target waypoint counts as reached [m].
            arrival_radius_m: arrival distance to the destination [m] (informational: the
                simulator decides arrival; the agent stops slowing down inside it).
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
        self._paths: dict[int, np.ndarray] = {}
        self._bands: dict[int, np.ndarray] = {}      # (m, 2) layer band of every waypoint
        self._target: dict[int, int] = {}
        self._revision: dict[int, int] = {}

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
        if self.dim == 3 and self.airspace is not None:
            bands = np.asarray(self.airspace.band_of(path), dtype=float).reshape(-1, 2)
        else:
            bands = np.column_stack([path[:, 2], path[:, 2]])
        self._paths[aircraft_id] = path
        self._bands[aircraft_id] = bands
        self._target[aircraft_id] = 1
        self._revision[aircraft_id] = int(revision)

    def remove(self, aircraft_id: int) -> None:
        """Forget an aircraft (arrived or cancelled); unknown ids are ignored."""
        aircraft_id = int(aircraft_id)
        for table in (self._paths, self._bands, self._target, self._revision):
            table.pop(aircraft_id, None)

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

    def _effective(self, aircraft_id: int, index: int, z_m: float) -> tuple[np.ndarray, tuple]:
        """Aim point of waypoint ``index`` for an aircraft at altitude z_m, and its band."""
        path = self._paths[aircraft_id]
        point = path[index].copy()
        band = self._bands[aircraft_id][index]
        if self.dim == 3 and self.airspace is not None and index < len(path) - 1:
            point[2] = min(max(z_m, band[0]), band[1])
        return point, (float(band[0]), float(band[1]))

    def _advance(self, aircraft_id: int, position: np.ndarray) -> None:
        path = self._paths[aircraft_id]
        last = len(path) - 1
        index = self._target[aircraft_id]
        capture2 = self.waypoint_capture_radius_m ** 2
        while index < last:
            target, _ = self._effective(aircraft_id, index, position[2])
            offset = position - target
            if self.dim == 2:
                offset[2] = 0.0
            if offset @ offset <= capture2:
                index += 1
                continue
            previous, _ = self._effective(aircraft_id, index - 1, position[2])
            following, _ = self._effective(aircraft_id, index + 1, position[2])
            incoming = target - previous
            outgoing = following - target
            if self.dim == 2:
                incoming[2] = outgoing[2] = 0.0
            normal = _unit(incoming) + _unit(outgoing)
            if normal @ normal > 1e-12 and offset @ normal > 0.0:
                index += 1
                continue
            break
        self._target[aircraft_id] = index

    def preferred_velocity(self, aircraft_id: int, position: np.ndarray
                           ) -> tuple[np.ndarray, tuple[float, float]]:
        """Advance the target and return the preferred velocity [m/s] and the ORCA z band [m]."""
        aircraft_id = int(aircraft_id)
        position = np.asarray(position, dtype=float)
        self._advance(aircraft_id, position)
        index = self._target[aircraft_id]
        target, band = self._effective(aircraft_id, index, position[2])
        offset = target - position
        if self.dim == 2:
            offset[2] = 0.0
        distance = float(np.sqrt(offset @ offset))
        speed = self.params.max_speed_mps
        if index == len(self._paths[aircraft_id]) - 1:
            speed = min(speed, distance / self.params.time_step_s)
        preferred = offset * (speed / distance) if distance > 0.0 else np.zeros(3)
        z_band = (min(band[0], position[2]), max(band[1], position[2]))
        return preferred, z_band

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
        sorter = np.argsort(traffic_ids, kind='stable')
        sorted_ids = traffic_ids[sorter]
        slot = np.minimum(np.searchsorted(sorted_ids, own_ids), max(n - 1, 0))
        found = (n > 0) & (sorted_ids[slot] == own_ids) if n else np.zeros(m, dtype=bool)
        rows = sorter[slot] if n else np.zeros(m, dtype=np.int64)

        preferred = np.zeros((n, 3))
        if self.dim == 3 and self.airspace is not None:
            bands = np.asarray(self.airspace.band_of(positions), dtype=float).reshape(-1, 2) \
                if n else np.zeros((0, 2))
        else:
            bands = None
        run = []       # (own position r, traffic row)
        for r, aircraft_id in enumerate(own_ids.tolist()):
            if not found[r]:
                excluded[aircraft_id] = f'aircraft {aircraft_id}: not in the traffic'
                continue
            if aircraft_id not in self._paths:
                excluded[aircraft_id] = f'aircraft {aircraft_id}: no path (set_path never called)'
                continue
            row = int(rows[r])
            if not (np.isfinite(positions[row]).all() and np.isfinite(velocities[row]).all()):
                excluded[aircraft_id] = f'aircraft {aircraft_id}: non-finite position or velocity'
                continue
            pref, z_band = self.preferred_velocity(aircraft_id, positions[row])
            preferred[row] = pref
            if bands is not None:
                bands[row] = z_band
            run.append((r, row))
        if run:
            own_r = np.array([r for r, _ in run], dtype=np.int64)
            agent_rows = np.array([row for _, row in run], dtype=np.int64)
            result = orca_batch(traffic_ids, positions, velocities, preferred, self.params,
                                dim=self.dim, z_bands=bands, agent_index=agent_rows)
            commands[own_r] = result.velocities
            for aircraft_id, reason in result.excluded.items():
                excluded[int(aircraft_id)] = reason
        return commands, excluded
