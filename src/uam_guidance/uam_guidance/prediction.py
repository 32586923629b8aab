"""Aircraft 4D trajectory prediction (paper Algorithm 2), vectorised over aircraft.

Every step of length dt: count the aircraft of every region at the start of the step (the
accumulation N), give each aircraft the speed of eq. 3 of the region it is in, and move it that
far along its waypoint polyline. Two refinements over the paper's pseudo-code, both so that the
predicted travel time does not depend on dt more than necessary:

* an aircraft that reaches a waypoint within a step carries the rest of its step distance on to
  the next leg (the paper moves V U dt towards the target and may overshoot it);
* the arrival time is interpolated within the step (distance flown / speed), instead of being
  rounded up to the next step at which the aircraft is within epsilon of its destination.

An aircraft outside every region (e.g. climbing in a tube between two layer bands) takes the
speed of the nearest region of the nearest layer. Aircraft that have not arrived by the horizon
are given the cost ``horizon + remaining path length / current speed``.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from uam_common.airspace import Airspace
from uam_guidance.speed_rule import sigmoid_speed


@dataclass
class PredictionResult:
    """Output of ``predict_trajectories``.

    Attributes:
        arrival_time_s: (N,) time from the start at which each aircraft reaches its destination
            [s]; inf when not within the horizon.
        travel_time_s: (N,) the path cost C_i [s] (arrival time, or the estimate above).
        arrived: (N,) bool.
        times_s: (K,) start time of every simulated step [s].
        accumulation: (K, R) aircraft per region at the start of every step.
        n_active: (K,) aircraft not yet arrived at the start of every step.
        positions: (K + 1, N, 3) positions [m] when recorded (arrived aircraft stay at their
            destination), else None.
        total_cost_s: sum of travel_time_s [s] (the J of eq. 1 under this prediction).
    """

    arrival_time_s: np.ndarray
    travel_time_s: np.ndarray
    arrived: np.ndarray
    times_s: np.ndarray
    accumulation: np.ndarray
    n_active: np.ndarray
    positions: np.ndarray | None
    total_cost_s: float


def _pad_waypoints(waypoint_lists: Sequence[npt.ArrayLike]) -> tuple[np.ndarray, np.ndarray]:
    """(N, W, 3) waypoints padded with each path's destination, and the (N,) path lengths."""
    paths = [np.asarray(w, dtype=float) for w in waypoint_lists]
    n = len(paths)
    for i, w in enumerate(paths):
        if w.ndim != 2 or w.shape[1] != 3:
            raise ValueError(f'predict_trajectories: path {i} must be a finite (m, 3) array')
    lengths = np.array([len(w) for w in paths], dtype=np.int64)
    if n and lengths.min() < 2:
        bad = int(np.argmin(lengths))
        raise ValueError(f'predict_trajectories: path {bad} needs at least an origin and a '
                         f'destination waypoint, got {lengths[bad]}')
    width = int(lengths.max()) if n else 2
    if n == 0:
        return np.empty((0, width, 3)), lengths
    flat = np.concatenate(paths)
    if not np.isfinite(flat).all():
        bad = next(i for i, w in enumerate(paths) if not np.isfinite(w).all())
        raise ValueError(f'predict_trajectories: path {bad} must be a finite (m, 3) array')
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    column = np.minimum(np.arange(width)[None, :], lengths[:, None] - 1)
    return flat[starts[:, None] + column], lengths


def _regional_speed(airspace: Airspace, positions: np.ndarray, regions: np.ndarray,
                    counts: np.ndarray) -> np.ndarray:
    lookup = regions.copy()
    outside = np.flatnonzero(lookup < 0)
    if outside.size:
        z = positions[outside, 2]
        gap = np.maximum(np.maximum(airspace.layer_z_min_m[None, :] - z[:, None],
                                    z[:, None] - airspace.layer_z_max_m[None, :]), 0.0)
        lookup[outside] = airspace.nearest_in_layer(positions[outside, :2], gap.argmin(axis=1))
    return sigmoid_speed(counts[lookup], airspace.critical_accumulation[lookup],
                         airspace.max_speed_mps[lookup])


def predict_trajectories(airspace: Airspace, waypoint_lists: Sequence[npt.ArrayLike],
                         time_step_s: float = 1.0,
                         horizon_s: float = 3600.0,
                         record_positions: bool = False) -> PredictionResult:
    """Algorithm 2 for a joint path.

    Args:
        airspace: regions, N_cr and V_max (current status).
        waypoint_lists: N arrays (m_i + 2, 3): origin, region waypoints, destination [m].
        time_step_s: prediction step dt [s].
        horizon_s: stop predicting after this time [s].
        record_positions: keep every step's positions.

    Returns:
        PredictionResult.
    """
    if not time_step_s > 0 or not horizon_s > 0:
        raise ValueError(f'predict_trajectories: time_step_s and horizon_s must be > 0, got '
                         f'{time_step_s!r}, {horizon_s!r}')
    wp, lengths = _pad_waypoints(waypoint_lists)
    n = wp.shape[0]
    rows = np.arange(n)
    pos = wp[:, 0].copy() if n else np.zeros((0, 3))
    target = np.ones(n, dtype=np.int64)
    arrived = np.zeros(n, dtype=bool)
    arrival = np.full(n, np.inf)
    speed = np.zeros(n)
    same = np.linalg.norm(wp[rows, lengths - 1] - pos, axis=1) <= 1e-9 if n else arrived
    arrived[same] = True
    arrival[same] = 0.0
    times, accumulation, active_counts = [], [], []
    trace: list[np.ndarray] = [pos.copy()] if record_positions else []
    t = 0.0
    step = 0
    while not arrived.all() and t < horizon_s - 1e-9:
        active = np.flatnonzero(~arrived)
        regions = airspace.region_of(pos[active])
        counts = np.bincount(regions[regions >= 0], minlength=airspace.n_regions)
        times.append(t)
        accumulation.append(counts)
        active_counts.append(active.size)
        speed[active] = _regional_speed(airspace, pos[active], regions, counts)
        budget = speed[active] * time_step_s
        moving = active
        for _ in range(wp.shape[1]):
            if moving.size == 0:
                break
            vec = wp[moving, target[moving]] - pos[moving]
            dist = np.linalg.norm(vec, axis=1)
            move = np.minimum(budget, dist)
            unit = np.divide(vec, dist[:, None], out=np.zeros_like(vec),
                             where=dist[:, None] > 0)
            pos[moving] += unit * move[:, None]
            budget = budget - move
            reached = move >= dist - 1e-9
            at_end = reached & (target[moving] >= lengths[moving] - 1)
            if at_end.any():
                done = moving[at_end]
                pos[done] = wp[done, lengths[done] - 1]
                flown = speed[done] * time_step_s - budget[at_end]
                arrival[done] = t + flown / speed[done]
                arrived[done] = True
            advance = reached & ~at_end
            target[moving[advance]] += 1
            keep = advance & (budget > 1e-12)
            moving, budget = moving[keep], budget[keep]
        t = (step + 1) * time_step_s
        step += 1
        if record_positions:
            trace.append(pos.copy())
    travel = arrival.copy()
    left = np.flatnonzero(~arrived)
    if left.size:
        remaining = np.linalg.norm(wp[left, target[left]] - pos[left], axis=1)
        legs = np.linalg.norm(np.diff(wp[left], axis=1), axis=2)        # (k, W - 1)
        later = np.arange(legs.shape[1])[None, :] >= target[left][:, None]
        remaining += np.where(later, legs, 0.0).sum(axis=1)
        travel[left] = t + remaining / np.maximum(speed[left], 1e-300)
    return PredictionResult(
        arrival_time_s=arrival, travel_time_s=travel, arrived=arrived,
        times_s=np.array(times), n_active=np.array(active_counts, dtype=np.int64),
        accumulation=(np.array(accumulation, dtype=np.int64) if accumulation
                      else np.zeros((0, airspace.n_regions), dtype=np.int64)),
        positions=np.array(trace) if record_positions else None,
        total_cost_s=float(travel.sum()))
