"""The simulator core: flight life cycle, the step order, exact kinematics, metrics.

One step k (t_k = k dt), in this order, which the distributed ROS system reproduces:

1. flights with departure_s <= t_k become active at their origin with zero velocity, in id
   order, provided no active aircraft (including those activated just before in this step) is
   within ``demand.departure_clearance_m`` of the origin; otherwise they wait on the ground
   and try again at the next step (a departure queue, as in Safadi et al.'s simulator; delays
   are reported). Their initial path is the direct route [origin, destination];
2. traffic_k = the active aircraft sorted by id (ids, positions, velocities, region ids);
3. with guidance: GuidanceManager.update(t_k, ids, positions) may return new paths, which are
   given to the agents (set_path) before
4. the agents compute the velocity commands of every active aircraft from traffic_k;
5. exact first-order kinematics over dt with those commands (kinematics.py); an aircraft without
   a command this step keeps its last command (counted as a command miss);
6. aircraft within arrival_radius_m of their destination become arrived and leave the traffic
   (and guidance: remove_flights);
7. metrics update (metrics.py), then k <- k + 1.

``Simulation`` holds the world (steps 1, 2, 5, 6, 7): ``begin_step()`` runs 1-2 and returns the
traffic, ``end_step(ids, commands)`` runs 5-7. ``InProcessController`` holds guidance and agents
(steps 3-4) for the batch runner; the ROS simulator node drives the same ``Simulation`` with
commands arriving over DDS instead. ``Simulation.step(controller)`` is the whole step in-process.
"""

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from uam_avoidance.agents import AvoidanceAgents
from uam_common.airspace import Airspace
from uam_sim.demand import FlightTable, generate_flights, Refills
from uam_sim.growing import GrowingArrays
from uam_sim.kinematics import track_velocity
from uam_sim.metrics import MetricsRecorder
from uam_sim.scenario import Scenario, STRATEGIES, with_overrides

SCHEDULED, ACTIVE, ARRIVED = 0, 1, 2
# The FlightTable columns that grow with the flights (stream_names does not).
_FLIGHT_COLUMNS = ('ids', 'origins', 'destinations', 'departure_s', 'stream')


@dataclass(frozen=True)
class Traffic:
    """The traffic snapshot of step k: what the simulator publishes on /uam/traffic."""

    step: int
    time_s: float
    ids: np.ndarray          # (N,) int64, sorted
    positions: np.ndarray    # (N, 3) [m]
    velocities: np.ndarray   # (N, 3) [m/s]
    region_ids: np.ndarray   # (N,) int64, -1 outside
    spawned: np.ndarray      # ids that became active at this step (subset of ids)


def _close_pairs(a: np.ndarray, b: np.ndarray | None, clearance2: float,
                 radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i into a, j into b; or i < j within a when b is None) whose squared
    distance, computed as ``einsum('ij,ij->i')`` of the offset, is below ``clearance2``.

    A k-d tree proposes the pairs within a slightly larger radius; the exact test decides.
    """
    from scipy.spatial import cKDTree
    search_m = radius_m * (1.0 + 1e-9) + 1e-9
    tree_a = cKDTree(a)
    if b is None:
        pairs = tree_a.query_pairs(search_m, output_type='ndarray')
        i, j = pairs[:, 0], pairs[:, 1]
        offset = a[j] - a[i]
    else:
        matrix = tree_a.sparse_distance_matrix(cKDTree(b), search_m, output_type='ndarray')
        i, j = matrix['i'].astype(np.int64), matrix['j'].astype(np.int64)
        offset = a[i] - b[j]
    close = np.einsum('ij,ij->i', offset, offset) < clearance2
    return i[close], j[close]


def clearance_conflicts(occupied: np.ndarray, origins: np.ndarray, clearance_m: float
                        ) -> np.ndarray:
    """Which due departures must wait (step 1 of the module docstring).

    Departure k (in the given order) waits when an occupied position, or the origin of an
    earlier departure of the list that was cleared, lies closer than the clearance.

    Args:
        occupied: (N, 3) positions of the active aircraft [m].
        origins: (M, 3) origins of the due departures, in the order they are considered [m].
        clearance_m: the departure clearance [m], > 0.

    Returns:
        (M,) bool, True = waits.
    """
    m = origins.shape[0]
    blocked = np.zeros(m, dtype=bool)
    if m == 0:
        return blocked
    clearance2 = clearance_m * clearance_m
    if len(occupied):
        if m * len(occupied) <= 2_000_000:
            rows = max(1, 2_000_000 // len(occupied))
            for start in range(0, m, rows):
                part = origins[start:start + rows]
                offset = (occupied[None, :, :] - part[:, None, :]).reshape(-1, 3)
                d2 = np.einsum('ij,ij->i', offset, offset).reshape(len(part), -1)
                blocked[start:start + len(part)] = (d2 < clearance2).any(axis=1)
        else:
            i, _ = _close_pairs(origins, occupied, clearance2, clearance_m)
            blocked[i] = True
    if m > 1:
        if m <= 64:
            offset = (origins[None, :, :] - origins[:, None, :]).reshape(-1, 3)
            close = (np.einsum('ij,ij->i', offset, offset) < clearance2).reshape(m, m)
            first, second = np.nonzero(np.triu(close, 1))
        else:
            first, second = _close_pairs(origins, None, clearance2, clearance_m)
        if first.size:
            # Sequential only over the departures that conflict with an earlier one.
            earlier: dict[int, list[int]] = {}
            for a, b in zip(first.tolist(), second.tolist()):
                earlier.setdefault(max(a, b), []).append(min(a, b))
            for k in sorted(earlier):
                if not blocked[k] and any(not blocked[e] for e in earlier[k]):
                    blocked[k] = True
    return blocked


class Simulation:
    """The simulated world of one scenario and seed."""

    def __init__(self, scenario: Scenario, seed: int | None = None, strategy: str | None = None,
                 airspace: Airspace | None = None, flights: FlightTable | None = None):
        """Set up a run (nothing is active before the first ``begin_step``).

        Args:
            scenario: the validated scenario.
            seed: overrides scenario.seed (demand draws).
            strategy: overrides scenario.strategy.
            airspace: an Airspace to share with the controller (built when None).
            flights: a ready flight table (drawn from the scenario and seed when None).
        """
        overrides: dict[str, Any] = {}
        if seed is not None and seed != scenario.seed:
            overrides['seed'] = int(seed)
        if strategy is not None and strategy != scenario.strategy:
            if strategy not in STRATEGIES:
                raise ValueError(f'strategy: expected one of {", ".join(STRATEGIES)}, '
                                 f'got {strategy!r}')
            overrides['strategy'] = strategy
        if overrides:
            scenario = with_overrides(scenario, overrides)
        self.scenario = scenario
        self.seed = scenario.seed
        self.strategy = scenario.strategy
        self.dt_s = scenario.dt_s
        self.airspace = airspace if airspace is not None else Airspace(scenario.airspace)
        self.flights = flights if flights is not None else generate_flights(
            scenario, airspace=self.airspace)
        n = len(self.flights)
        # One row per flight id, in buffers that grow with the flights added during the run.
        self._rows = GrowingArrays()
        for name in _FLIGHT_COLUMNS:
            self._rows.add(name, getattr(self.flights, name))
        for name, array in self._state_columns(self.flights.origins).items():
            self._rows.add(name, array)
        self._take_rows({name: self._rows.view(name) for name in self._rows.names})
        self.step_index = 0
        self.command_misses = 0
        self._next_departure = 0          # flights are sorted by departure time
        self._n_table = n                 # rows of the drawn table; later rows were submitted
        self._submitted: list[int] = []   # submitted flights not yet due
        self._waiting: list[int] = []     # due but held on the ground (origin not clear)
        # Closed-loop demand: flights added at the step they depart (demand.keep_airborne).
        self.refills = (Refills(scenario, self.airspace, self.seed)
                        if scenario.demand.keep_airborne is not None else None)
        self._traffic: Traffic | None = None
        self._arrived_last: np.ndarray = np.zeros(0, dtype=np.int64)
        self.metrics = MetricsRecorder(
            n_flights=n, dt_s=self.dt_s, safety_radius_m=scenario.aircraft.orca.safety_radius_m,
            n_regions=self.airspace.n_regions, circle_centre_m=scenario.measurement.centre_m,
            circle_radius_m=scenario.measurement.radius_m, energy_model=scenario.energy_model,
            record_trajectories=scenario.record_trajectories,
            charge_waiting=scenario.energy_charges_waiting,
            completion_window_s=scenario.completion_window_s)

    # -- state ----------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """t_k of the current (next) step [s]."""
        return self.step_index * self.dt_s

    @property
    def active_ids(self) -> np.ndarray:
        return np.flatnonzero(self.status == ACTIVE)

    @property
    def n_arrived(self) -> int:
        return int(np.count_nonzero(self.status == ARRIVED))

    @property
    def done(self) -> bool:
        """True when the duration is covered, or (stop_when_all_arrived) every flight arrived."""
        if self.step_index >= self.scenario.n_steps:
            return True
        return bool(self.scenario.stop_when_all_arrived and len(self.flights)
                    and self.n_arrived == len(self.flights))

    # -- the step, piece by piece ---------------------------------------------------------------

    def spawn_due(self) -> np.ndarray:
        """Step 1: activate due flights whose origin is clear; returns their ids (sorted)."""
        t = self.time_s + 1e-9 * self.dt_s     # departure exactly at t_k counts
        departures = self.flights.departure_s
        first = self._next_departure
        last = int(np.searchsorted(departures[:self._n_table], t, side='right'))
        self._next_departure = max(first, last)
        submitted_due = [i for i in self._submitted if departures[i] <= t]
        self._submitted = [i for i in self._submitted if departures[i] > t]
        due = self._waiting + list(range(first, last)) + submitted_due
        if self.refills is not None:
            count = self.refills.deficit(int(np.count_nonzero(self.status == ACTIVE)) + len(due))
            if count:
                origins, destinations, streams = self.refills.draw(count)
                due += self._append_flights(origins, destinations, self.time_s,
                                            streams).tolist()
        if not due:
            return np.zeros(0, dtype=np.int64)
        clearance = self.scenario.demand.departure_clearance_m
        if clearance > 0:
            due_ids = np.array(due, dtype=np.int64)
            blocked = clearance_conflicts(self.positions[self.active_ids],
                                          self.flights.origins[due_ids], clearance)
            cleared = due_ids[~blocked].tolist()
            waiting = due_ids[blocked].tolist()
        else:
            cleared, waiting = due, []
        self._waiting = waiting
        ids = np.array(sorted(cleared), dtype=np.int64)
        self.status[ids] = ACTIVE
        self.positions[ids] = self.flights.origins[ids]
        self.velocities[ids] = 0.0
        self.last_commands[ids] = 0.0
        self.activation_time_s[ids] = self.time_s
        return ids

    def submit_flight(self, origin: ArrayLike, destination: ArrayLike,
                      departure_s: float | None = None) -> int:
        """Add a flight during the run (the simulator's SubmitFlight service).

        Args:
            origin, destination: (3,) points inside the airspace [m].
            departure_s: departure time [s]; None or a past time means at the next step.

        Returns:
            The new flight's aircraft id (ids continue after the scenario's flights).

        Raises:
            ValueError: a point that is not finite or lies outside the airspace (named).
        """
        points = {'origin': np.asarray(origin, dtype=float).reshape(-1),
                  'destination': np.asarray(destination, dtype=float).reshape(-1)}
        for name, point in points.items():
            if point.shape != (3,) or not np.isfinite(point).all():
                raise ValueError(f'{name} must be 3 finite coordinates [m], got {point.tolist()}')
            if not bool(self.airspace.is_inside(point[None, :])[0]):
                raise ValueError(f'{name} {point.tolist()} is outside the airspace')
        departure = max(self.time_s, float(departure_s) if departure_s is not None else 0.0)
        (new_id,) = self._append_flights(points['origin'][None, :],
                                         points['destination'][None, :], departure,
                                         np.array([-1]))
        self._submitted.append(int(new_id))
        return int(new_id)

    def _append_flights(self, origins: np.ndarray, destinations: np.ndarray,
                        departure_s: float, streams: np.ndarray) -> np.ndarray:
        """Add k scheduled flights (rows of (k, 3) origins and destinations [m]) departing
        at departure_s [s]; returns their ids (they continue after the existing flights).
        """
        count = len(origins)
        new_ids = np.arange(len(self.flights), len(self.flights) + count, dtype=np.int64)
        self._take_rows(self._rows.append(
            ids=new_ids, origins=origins, destinations=destinations,
            departure_s=np.full(count, departure_s), stream=streams,
            **self._state_columns(origins)))
        self.metrics.add_flights(count)
        return new_ids

    def _take_rows(self, views: dict[str, np.ndarray]) -> None:
        """Point the flight table and the state at the current views of the row buffers."""
        self.flights = replace(self.flights, ids=views['ids'], origins=views['origins'],
                               destinations=views['destinations'],
                               departure_s=views['departure_s'], stream=views['stream'])
        self.positions = views['positions']
        self.velocities = views['velocities']
        self.last_commands = views['last_commands']
        self.status = views['status']
        self.gain_per_s = views['gain_per_s']
        self.activation_time_s = views['activation_time_s']

    def _state_columns(self, origins: np.ndarray) -> dict[str, np.ndarray]:
        """The state of flights not yet departed, one row per origin (k, 3) [m]."""
        count = len(origins)
        return {'positions': origins, 'velocities': np.zeros((count, 3)),
                'last_commands': np.zeros((count, 3)),
                'status': np.full(count, SCHEDULED, dtype=np.int8),
                'gain_per_s': np.full(count, self.scenario.aircraft.control_gain_per_s),
                'activation_time_s': np.full(count, np.nan)}

    def traffic(self, spawned: np.ndarray | None = None) -> Traffic:
        """Step 2: the snapshot of the active aircraft, sorted by id."""
        ids = self.active_ids
        positions = self.positions[ids].copy()
        return Traffic(step=self.step_index, time_s=self.time_s, ids=ids, positions=positions,
                       velocities=self.velocities[ids].copy(),
                       region_ids=self.airspace.region_of(positions) if len(ids)
                       else np.zeros(0, dtype=np.int64),
                       spawned=np.zeros(0, dtype=np.int64) if spawned is None else spawned)

    def begin_step(self) -> Traffic:
        """Steps 1-2: spawn the due flights and return traffic_k."""
        if self._traffic is not None:
            raise RuntimeError(f'step {self.step_index}: begin_step called twice without '
                               f'end_step')
        spawned = self.spawn_due()
        self._traffic = self.traffic(spawned)
        return self._traffic

    def integrate(self, ids: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Step 5: exact kinematics of every active aircraft over dt.

        Args:
            ids: (M,) aircraft the commands are for (active ones; others raise ValueError).
            commands: (M, 3) velocity commands [m/s]; active aircraft not in ``ids`` keep their
                last command (a command miss). Non-finite rows are treated as misses.

        Returns:
            (N, 3) positions of the active aircraft (sorted ids) before the step [m].
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        commands = np.asarray(commands, dtype=float).reshape(-1, 3)
        if len(ids) != len(commands):
            raise ValueError(f'step {self.step_index}: {len(ids)} ids but {len(commands)} '
                             f'commands')
        active = self.active_ids
        if len(ids):
            bad = ids[(ids < 0) | (ids >= len(self.flights))]
            if len(bad) == 0:
                bad = ids[self.status[ids] != ACTIVE]
            if len(bad):
                raise ValueError(f'step {self.step_index}: commands for aircraft '
                                 f'{bad[:5].tolist()} that are not active')
        finite = np.isfinite(commands).all(axis=1)
        self.last_commands[ids[finite]] = commands[finite]
        commanded = np.zeros(len(self.flights), dtype=bool)
        commanded[ids[finite]] = True
        self.command_misses += int(np.count_nonzero(~commanded[active]))
        before = self.positions[active].copy()
        new_positions, new_velocities = track_velocity(
            before, self.velocities[active], self.last_commands[active],
            self.gain_per_s[active], self.dt_s)
        self.positions[active] = new_positions
        self.velocities[active] = new_velocities
        return before

    def arrivals(self) -> np.ndarray:
        """Step 6: aircraft within the arrival radius become arrived; returns their ids."""
        active = self.active_ids
        offset = self.positions[active] - self.flights.destinations[active]
        reached = np.einsum('ij,ij->i', offset, offset) <= \
            self.scenario.aircraft.arrival_radius_m ** 2
        ids = active[reached]
        self.status[ids] = ARRIVED
        self.velocities[ids] = 0.0
        return ids

    def end_step(self, ids: np.ndarray, commands: np.ndarray, excluded_count: int = 0
                 ) -> np.ndarray:
        """Steps 5-7 for the traffic of ``begin_step``; returns the ids that arrived."""
        traffic = self._traffic
        if traffic is None:
            raise RuntimeError(f'step {self.step_index}: end_step called before begin_step')
        self.integrate(ids, commands)
        arrived = self.arrivals()
        self.metrics.update(traffic.time_s, traffic.ids, traffic.positions,
                            self.positions[traffic.ids], traffic.region_ids, arrived,
                            excluded_count=excluded_count, waiting_ids=self._waiting)
        self._traffic = None
        self._arrived_last = arrived
        self.step_index += 1
        return arrived

    def step(self, controller: 'InProcessController') -> np.ndarray:
        """One whole step in-process (1-7) with the controller's guidance and agents."""
        traffic = self.begin_step()
        if len(traffic.spawned):
            spawned = traffic.spawned
            controller.on_spawn(spawned, self.flights.origins[spawned],
                                self.flights.destinations[spawned])
        commands, excluded = controller.commands(traffic)
        arrived = self.end_step(traffic.ids, commands, excluded_count=len(excluded))
        if len(arrived):
            controller.on_arrivals(arrived)
        return arrived

    def summary(self, wall_s: float | None = None) -> dict:
        """Metrics summary plus the run's bookkeeping (see metrics.MetricsRecorder.summary)."""
        out = self.metrics.summary(sim_time_s=self.step_index * self.dt_s, wall_s=wall_s)
        out.update({
            'scenario': self.scenario.name, 'strategy': self.strategy, 'seed': self.seed,
            'dim': self.scenario.dim, 'dt_s': self.dt_s,
            'flights_active_at_end': int(np.count_nonzero(self.status == ACTIVE)),
            'flights_scheduled_not_departed': int(np.count_nonzero(self.status == SCHEDULED)),
            'command_misses': self.command_misses,
            'flights_waiting_at_end': len(self._waiting),
        })
        delay = self.activation_time_s - self.flights.departure_s
        departed = np.isfinite(delay)
        out['mean_departure_delay_s'] = float(delay[departed].mean()) if departed.any() \
            else float('nan')
        out['max_departure_delay_s'] = float(delay[departed].max()) if departed.any() \
            else float('nan')
        return out


class InProcessController:
    """Steps 3-4 in-process: the guidance manager (if the strategy uses it) and the agents."""

    def __init__(self, scenario: Scenario, airspace: Airspace, strategy: str | None = None,
                 asynchronous_guidance: bool = False):
        """Guidance (unless the strategy is 'baseline') and the agents of a scenario.

        Args:
            scenario, airspace: the run's (the airspace is shared with the Simulation).
            strategy: overrides scenario.strategy.
            asynchronous_guidance: replan in a worker thread, paths used from the step after
                they are ready (real-time behaviour; not deterministic, so not for the batch
                runner's reference runs). Call ``close()`` at the end.
        """
        strategy = strategy or scenario.strategy
        self.scenario = scenario
        self.airspace = airspace
        aircraft = scenario.aircraft
        self.agents = AvoidanceAgents(aircraft.orca, scenario.dim, airspace,
                                      waypoint_capture_radius_m=aircraft.waypoint_capture_radius_m,
                                      arrival_radius_m=aircraft.arrival_radius_m,
                                      control_gain_per_s=aircraft.control_gain_per_s)
        self.guidance = None
        self.replans = 0
        self.plan_ms_total = 0.0
        self.plan_failures = 0
        self.excluded_reasons: dict[int, str] = {}
        if strategy != 'baseline':
            from uam_guidance.manager import GuidanceManager
            from uam_guidance.planner import make_planner
            method = 'exhaustive' if strategy == 'exhaustive' else scenario.guidance.planner
            planner = make_planner(method, airspace, **scenario.guidance.planner_kwargs())
            self.guidance = GuidanceManager(
                airspace, planner, replan_period_s=scenario.guidance.replan_period_s,
                replan_on_new_flights=scenario.guidance.replan_on_new_flights,
                # the strategy given here may differ from the scenario's ('incremental' needs
                # the 'fast' planner)
                replan_scope=(scenario.guidance.replan_scope if method == 'fast' else 'all'),
                affected_by_new_flights=scenario.guidance.affected_by_new_flights,
                closures=list(scenario.closures), asynchronous=asynchronous_guidance,
                keep_tube_commitments=scenario.guidance.keep_tube_commitments,
                prefetch_lead_s=scenario.guidance.prefetch_lead_s)

    def close(self) -> None:
        """Stop the guidance worker thread (asynchronous guidance)."""
        if self.guidance is not None:
            self.guidance.close()

    def on_spawn(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray) -> None:
        """New flights: direct route to the agents, flight plans to guidance."""
        self.agents.set_paths(ids, list(np.stack([origins, destinations], axis=1)), revision=0)
        if self.guidance is not None:
            self.guidance.add_flights(ids, origins, destinations)

    def commands(self, traffic: Traffic) -> tuple[np.ndarray, dict[int, str]]:
        """Steps 3-4: replan if due, then the command of every active aircraft."""
        if self.guidance is not None and len(traffic.ids):
            result = self.guidance.update(traffic.time_s, traffic.ids, traffic.positions)
            if result is not None:
                self.replans += 1
                self.plan_ms_total += float(result.plan_ms)
                self.plan_failures += len(result.failures)
                revision = int(self.guidance.revision)
                ids = [i for i in sorted(result.paths) if self.agents.has(i)]
                self.agents.set_paths(ids, [result.paths[i].waypoints for i in ids],
                                      revision=revision)
        commands, excluded = self.agents.commands(traffic.ids, traffic.ids, traffic.positions,
                                                  traffic.velocities)
        if excluded:
            # Keep the first few reasons for the report; the count goes into the metrics.
            for aircraft_id, reason in list(excluded.items())[:10]:
                self.excluded_reasons.setdefault(aircraft_id, reason)
        return commands, excluded

    def on_arrivals(self, ids: np.ndarray) -> None:
        for aircraft_id in ids.tolist():
            self.agents.remove(aircraft_id)
        if self.guidance is not None:
            self.guidance.remove_flights(ids)

    def summary(self) -> dict:
        return {'replans': self.replans, 'plan_ms_total': self.plan_ms_total,
                'plan_failures': self.plan_failures,
                'fence_drops': int(self.agents.fence_drops)}
