"""Run metrics (the paper's Table 3 and more), computed from global truth, step by step.

Definitions (all from the per-step traffic snapshot at t_k, i.e. exactly what the simulator
publishes as traffic, and the positions after the step at t_k + dt):

- average minimum separation [m]: for each aircraft, the minimum over the steps it is active of
  the centre distance to the nearest other active aircraft (any distance: global truth, not
  limited to the detection radius); averaged over the aircraft that ever shared the sky with
  another one.
- time-average nearest-neighbour distance [m] (``average_nearest_neighbour_distance_m``): for
  each aircraft, the mean over the steps it is active with at least one other aircraft of the
  centre distance to the nearest other active aircraft; averaged over those aircraft. The
  paper's "average minimum separation" read as the average over time of the minimum over the
  other aircraft (the minimum over a whole flight saturates at one ORCA encounter, 2 r_s).
- average travel speed [m/s]: total distance flown / total time flown over all active
  aircraft-steps (TTD/TTT, the space-mean speed). Also ``mean_trip_speed_mps``: the mean over
  completed trips of distance flown / flight time.
- trip completion rate [trip/s]: completed trips per second of simulated time (the MFD sense).
- trip completion rate in a window [trip/s] (``window_trip_completion_rate_per_s``, when a
  completion window (t0, t1) is given): trips whose arrival time t_a (the end of the step in
  which they arrived) satisfies t0 < t_a <= t1, divided by t1 - t0; NaN when the run ended
  before t1.
- energy per trip [kWh/trip]: mean over completed trips of the energy of the trip, each step
  costing P(v) dt with v = (p_{k+1} - p_k) / dt the mean velocity over the step and P the
  scenario's power model (energy.py); with ``charge_waiting`` every step an aircraft waits on
  the ground for its departure costs ``energy.waiting_power_w`` dt to that aircraft (Safadi's
  queue term). ``energy_per_trip_kwh_by_model`` gives the same figure for every model of
  energy.py, computed from the same steps.
- loss of separation: a pair closer than 2 r_s (centre distance). ``los_pair_steps`` counts
  (pair, step) samples, ``los_events`` counts onsets (a pair in LoS at step k and not at k-1).
- per-region accumulation [aircraft] at each step (region of the position at t_k).
- measurement circle (a vertical cylinder over a plan circle): accumulation at t_k, distance flown
  during step k by the aircraft inside at t_k [m], exits during step k (inside at t_k and outside
  at t_k + dt, or arrived), entries.
"""

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from uam_avoidance.neighbours import nearest_distances
from uam_sim import energy
from uam_sim.growing import GrowingArrays

# The scalar per-step series and their types.
_SERIES_DTYPES = {'time_s': np.float64, 'active': np.int64, 'los_pairs': np.int64,
                  'arrivals': np.int64, 'waiting': np.int64, 'circle_accumulation': np.int64,
                  'circle_distance_m': np.float64, 'circle_exits': np.int64,
                  'circle_entries': np.int64}


def nearest_neighbour_m(positions: np.ndarray) -> np.ndarray:
    """Distance from each of N >= 2 points (N, 3) [m] to its nearest other one, (N,) [m].

    The fleet's grid finds nearly all (one pass over the adjacent cells, no tree to build: 1-2
    ms at 10 000 aircraft against ~15 ms for a k-d tree); a k-d tree finishes the few it leaves.
    """
    distance = nearest_distances(positions)
    missing = np.flatnonzero(np.isnan(distance))
    if len(missing):
        distance[missing] = cKDTree(positions).query(positions[missing], k=2)[0][:, 1]
    return distance


def warm_up() -> None:
    """Load the kernels of the per-step metrics (numba's, from its disk cache) now.

    The first call of ``nearest_neighbour_m`` in a process loads them: about 0.4 s, which a
    real-time simulator must not spend inside its first step.
    """
    nearest_neighbour_m(np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [50.0, 0.0, 0.0]]))


def closest_pair_m(positions: np.ndarray) -> float:
    """The smallest distance between two of the points (N, 3) [m]; inf below two points."""
    return float(nearest_neighbour_m(positions).min()) if len(positions) >= 2 else float('inf')


class MetricsRecorder:
    """Accumulates metrics over a run; ``update`` once per step, then ``summary``."""

    def __init__(self, n_flights: int, dt_s: float, safety_radius_m: float, n_regions: int,
                 circle_centre_m: ArrayLike = (0.0, 0.0), circle_radius_m: float = 400.0,
                 energy_model: str = 'safadi', record_trajectories: bool = True,
                 charge_waiting: bool = False,
                 completion_window_s: tuple[float, float] | None = None) -> None:
        """Create an empty recorder.

        Args:
            n_flights: number of scheduled flights; aircraft ids are 0..n_flights-1.
            dt_s: step length [s].
            safety_radius_m: r_s [m]; a loss of separation is a distance < 2 r_s.
            n_regions: number of airspace regions (columns of the accumulation series).
            circle_centre_m: (x, y) of the measurement circle [m].
            circle_radius_m: radius of the measurement circle [m].
            energy_model: one of energy.MODELS.
            record_trajectories: keep every aircraft's position at every step.
            charge_waiting: charge aircraft waiting to depart (the ``waiting_ids`` of
                ``update``) the model's waiting power every step.
            completion_window_s: (t0, t1) [s] of the windowed trip completion rate, or None.
        """
        energy.power_w(energy_model, np.zeros((1, 3)))   # validates the name
        if completion_window_s is not None:
            t0, t1 = (float(t) for t in completion_window_s)
            if not (np.isfinite(t0) and np.isfinite(t1) and 0.0 <= t0 < t1):
                raise ValueError(f'completion_window_s must be (t0, t1) with 0 <= t0 < t1, got '
                                 f'{completion_window_s!r}')
            completion_window_s = (t0, t1)
        self.charge_waiting = bool(charge_waiting)
        self.completion_window_s = completion_window_s
        self.n_flights = int(n_flights)
        self.dt_s = float(dt_s)
        self.los_distance_m = 2.0 * float(safety_radius_m)
        self.n_regions = int(n_regions)
        self.circle_centre_m = np.asarray(circle_centre_m, dtype=float)[:2]
        self.circle_radius_m = float(circle_radius_m)
        self.energy_model = energy_model
        self.record_trajectories = record_trajectories
        # Per-flight figures, one row per flight id (views of growing buffers: add_flights).
        self._flight_rows = GrowingArrays()
        for name, array, axis in self._flight_columns(self.n_flights):
            self._flight_rows.add(name, array, axis)
        self._take_flight_rows({name: self._flight_rows.view(name)
                                for name in self._flight_rows.names})
        self.steps = 0
        self.los_pair_steps = 0
        self.los_events = 0
        self.excluded_agent_steps = 0
        self._los_pairs_prev = np.zeros(0, dtype=np.int64)
        # Per-step series, one row per step, in growing buffers (no Python object per value).
        self._series = GrowingArrays()
        for key, dtype in _SERIES_DTYPES.items():
            self._series.add(key, np.zeros(0, dtype=dtype))
        self._series.add('region_accumulation', np.zeros((0, self.n_regions), dtype=np.int32))
        self._traj_step: list[np.ndarray] = []
        self._traj_id: list[np.ndarray] = []
        self._traj_pos: list[np.ndarray] = []

    def add_flights(self, count: int) -> None:
        """Room for ``count`` more flights (submitted during the run), ids continuing on."""
        count = int(count)
        self.n_flights += count
        self._take_flight_rows(self._flight_rows.append(
            **{name: array for name, array, _axis in self._flight_columns(count)}))

    def _take_flight_rows(self, views: dict[str, np.ndarray]) -> None:
        """Point the per-flight figures at the current views of their buffers."""
        self.min_separation_m = views['min_separation_m']
        self.flown_m = views['flown_m']
        self.flight_s = views['flight_s']
        self.arrival_time_s = views['arrival_time_s']
        self.nn_distance_sum_m = views['nn_distance_sum_m']
        self.nn_samples = views['nn_samples']
        self.energy_kwh_by_model = views['energy_kwh_by_model']
        self.waiting_s = views['waiting_s']
        self.energy_kwh = self.energy_kwh_by_model[energy.MODELS.index(self.energy_model)]

    @staticmethod
    def _flight_columns(count: int) -> list[tuple[str, np.ndarray, int]]:
        """(name, the initial value of ``count`` new flights, growing axis) per figure."""
        return [('min_separation_m', np.full(count, np.inf), 0),
                ('flown_m', np.zeros(count), 0),
                ('flight_s', np.zeros(count), 0),
                ('arrival_time_s', np.full(count, np.nan), 0),
                ('nn_distance_sum_m', np.zeros(count), 0),
                ('nn_samples', np.zeros(count, dtype=np.int64), 0),
                ('energy_kwh_by_model', np.zeros((len(energy.MODELS), count)), 1),
                ('waiting_s', np.zeros(count), 0)]

    def update(self, time_s: float, ids: np.ndarray, positions: np.ndarray,
               new_positions: np.ndarray, region_ids: np.ndarray, arrived_ids: ArrayLike = (),
               excluded_count: int = 0, waiting_ids: ArrayLike = ()) -> None:
        """Add step k.

        Args:
            time_s: t_k [s].
            ids: (N,) ids of the aircraft active during the step (the traffic of step k).
            positions: (N, 3) their positions at t_k [m].
            new_positions: (N, 3) their positions at t_k + dt [m].
            region_ids: (N,) region of each at t_k (-1 outside).
            arrived_ids: ids (a subset of ``ids``) that arrived at the end of the step.
            excluded_count: agents whose command could not be computed this step.
            waiting_ids: ids of flights due but held on the ground during the step (not in
                ``ids``); charged the waiting power when ``charge_waiting``.
        """
        ids = np.asarray(ids, dtype=np.int64)
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        new_positions = np.asarray(new_positions, dtype=float).reshape(-1, 3)
        n = len(ids)
        arrived = np.isin(ids, np.asarray(arrived_ids, dtype=np.int64))
        self.steps += 1
        self.excluded_agent_steps += int(excluded_count)

        # Separation from global truth: nearest other aircraft, and pairs in LoS.
        n_los = 0
        if n >= 2:
            nearest_m = nearest_neighbour_m(positions)
            np.minimum.at(self.min_separation_m, ids, nearest_m)
            self.nn_distance_sum_m[ids] += nearest_m
            self.nn_samples[ids] += 1
            # query_pairs takes r inclusive; LoS is strictly closer than 2 r_s. Both aircraft of
            # such a pair have their nearest neighbour that close: search among those only.
            close = np.flatnonzero(nearest_m < self.los_distance_m)
            pairs = np.zeros((0, 2), dtype=np.intp)
            if len(close) >= 2:
                pairs = close[cKDTree(positions[close]).query_pairs(
                    np.nextafter(self.los_distance_m, 0.0), output_type='ndarray')]
            n_los = len(pairs)
            if n_los:
                a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
                # pair key independent of the flight count (flights may be added mid-run)
                keys = np.minimum(a, b).astype(np.int64) * (1 << 32) + np.maximum(a, b)
                self.los_events += int(np.count_nonzero(~np.isin(keys, self._los_pairs_prev)))
                self._los_pairs_prev = np.sort(keys)
            else:
                self._los_pairs_prev = np.zeros(0, dtype=np.int64)
        else:
            self._los_pairs_prev = np.zeros(0, dtype=np.int64)
        self.los_pair_steps += n_los

        step_vectors = new_positions - positions
        step_m = np.linalg.norm(step_vectors, axis=1)
        self.flown_m[ids] += step_m
        self.flight_s[ids] += self.dt_s
        velocities = step_vectors / self.dt_s
        for m, model in enumerate(energy.MODELS):
            self.energy_kwh_by_model[m, ids] += energy.step_energy_kwh(model, velocities,
                                                                       self.dt_s)
        waiting = np.asarray(waiting_ids, dtype=np.int64).reshape(-1)
        self.waiting_s[waiting] += self.dt_s
        if self.charge_waiting and len(waiting):
            for m, model in enumerate(energy.MODELS):
                self.energy_kwh_by_model[m, waiting] += (energy.waiting_power_w(model)
                                                         * self.dt_s / energy.J_PER_KWH)
        self.energy_kwh = self.energy_kwh_by_model[energy.MODELS.index(self.energy_model)]
        self.arrival_time_s[ids[arrived]] = time_s + self.dt_s

        inside = self._inside_circle(positions)
        inside_next = self._inside_circle(new_positions) & ~arrived
        region_ids = np.asarray(region_ids, dtype=np.int64)
        counts = np.bincount(region_ids[region_ids >= 0], minlength=self.n_regions)
        self._series.append(
            time_s=[time_s], active=[n], los_pairs=[n_los], arrivals=[int(arrived.sum())],
            waiting=[len(waiting)], circle_accumulation=[int(inside.sum())],
            circle_distance_m=[float(step_m[inside].sum())],
            circle_exits=[int(np.count_nonzero(inside & ~inside_next))],
            circle_entries=[int(np.count_nonzero(~inside & inside_next))],
            region_accumulation=counts[None, :self.n_regions])
        if self.record_trajectories:
            self._traj_step.append(np.full(n, self.steps - 1, dtype=np.int32))
            self._traj_id.append(ids.astype(np.int32))
            self._traj_pos.append(positions.astype(np.float32))

    def _inside_circle(self, positions: np.ndarray) -> np.ndarray:
        offset = positions[:, :2] - self.circle_centre_m
        return np.einsum('ij,ij->i', offset, offset) <= self.circle_radius_m ** 2

    @property
    def circle_area_m2(self) -> float:
        """Plan area of the measurement circle [m^2]."""
        return float(np.pi * self.circle_radius_m ** 2)

    def summary(self, sim_time_s: float, wall_s: float | None = None) -> dict:
        """The run's figures (units in the key names; definitions in the module docstring).

        Args:
            sim_time_s: simulated time covered by the run [s].
            wall_s: wall time of the stepping loop [s], for steps per wall second.
        """
        completed = np.isfinite(self.arrival_time_s)
        shared = np.isfinite(self.min_separation_m)
        flown_total = float(self.flown_m.sum())
        time_total = float(self.flight_s.sum())
        n_completed = int(completed.sum())
        trip_speeds = self.flown_m[completed] / np.maximum(self.flight_s[completed], 1e-12)
        sampled = self.nn_samples > 0
        return {
            'flights_scheduled': self.n_flights,
            'flights_departed': int(np.count_nonzero(self.flight_s > 0)),
            'trips_completed': n_completed,
            'steps': self.steps,
            'sim_time_s': float(sim_time_s),
            'average_min_separation_m': (float(self.min_separation_m[shared].mean())
                                         if shared.any() else float('nan')),
            'average_travel_speed_mps': flown_total / time_total if time_total else float('nan'),
            'mean_trip_speed_mps': float(trip_speeds.mean()) if n_completed else float('nan'),
            'trip_completion_rate_per_s': n_completed / sim_time_s if sim_time_s else 0.0,
            'energy_per_trip_kwh': (float(self.energy_kwh[completed].mean())
                                    if n_completed else float('nan')),
            'energy_total_kwh': float(self.energy_kwh.sum()),
            'energy_model': self.energy_model,
            'average_nearest_neighbour_distance_m': (
                float((self.nn_distance_sum_m[sampled] / self.nn_samples[sampled]).mean())
                if sampled.any() else float('nan')),
            **self._window_completion(sim_time_s),
            'energy_charges_waiting': self.charge_waiting,
            'energy_per_trip_kwh_by_model': {
                model: (float(self.energy_kwh_by_model[m, completed].mean())
                        if n_completed else float('nan'))
                for m, model in enumerate(energy.MODELS)},
            'waiting_aircraft_s': float(self.waiting_s.sum()),
            'los_events': self.los_events,
            'los_pair_steps': self.los_pair_steps,
            'excluded_agent_steps': self.excluded_agent_steps,
            'wall_s': float(wall_s) if wall_s is not None else float('nan'),
            'steps_per_wall_s': (self.steps / wall_s) if wall_s else float('nan'),
        }

    def _window_completion(self, sim_time_s: float) -> dict:
        if self.completion_window_s is None:
            return {}
        t0, t1 = self.completion_window_s
        arrivals = self.arrival_time_s
        with np.errstate(invalid='ignore'):
            count = int(np.count_nonzero((arrivals > t0 + 1e-9) & (arrivals <= t1 + 1e-9)))
        covered = sim_time_s >= t1 - 1e-9
        return {'completion_window_s': [t0, t1],
                'trips_completed_in_window': count if covered else None,
                'window_trip_completion_rate_per_s': (count / (t1 - t0) if covered
                                                      else float('nan'))}

    def timeseries(self) -> dict[str, np.ndarray]:
        """Per-step series (time_s, active, region_accumulation (K, R), circle_*, los_pairs,
        arrivals), per-flight figures, and trajectories as flat rows (traj_step, traj_id,
        traj_pos [m]).
        """
        out = {key: self._series.view(key).copy()
               for key in (*_SERIES_DTYPES, 'region_accumulation')}
        out['flight_min_separation_m'] = self.min_separation_m.copy()
        out['flight_flown_m'] = self.flown_m.copy()
        out['flight_time_s'] = self.flight_s.copy()
        out['flight_energy_kwh'] = self.energy_kwh.copy()
        out['flight_arrival_time_s'] = self.arrival_time_s.copy()
        out['flight_mean_nn_distance_m'] = np.divide(
            self.nn_distance_sum_m, self.nn_samples, out=np.full(self.n_flights, np.nan),
            where=self.nn_samples > 0)
        out['flight_waiting_s'] = self.waiting_s.copy()
        if self.record_trajectories and self._traj_step:
            out['traj_step'] = np.concatenate(self._traj_step)
            out['traj_id'] = np.concatenate(self._traj_id)
            out['traj_pos'] = np.concatenate(self._traj_pos)
        else:
            out['traj_step'] = np.zeros(0, dtype=np.int32)
            out['traj_id'] = np.zeros(0, dtype=np.int32)
            out['traj_pos'] = np.zeros((0, 3), dtype=np.float32)
        return out
