"""When to replan and with what: the system manager of the paper's framework (section 2.2).

Shared by the batch runner and the ROS guidance node. ``GuidanceManager.update`` is called every
step with the active aircraft; it applies the closure schedule, decides whether to replan and
plans every active aircraft from its current position.

Replan triggers (any one):
    * no plan has been made yet;
    * ``replan_period_s`` has elapsed since the last replan;
    * a flight was added, or an active aircraft has no path yet (with replan_on_new_flights);
    * the airspace status changed (closure start or end, capacity, any ``set_*`` call);
    * ``request_replan`` was called.

Closures: a ``Closure`` is active for ``start_s <= t < end_s``. The manager closes what an active
closure covers and reopens it when no active closure covers it any more; it never reopens a region
or sub-cell that was already closed by someone else when the closure started.
"""

from dataclasses import dataclass
import math

import numpy as np

from uam_common.airspace import Airspace
from uam_guidance.planner import PlannedPath, Planner, PlanResult


@dataclass(frozen=True)
class Closure:
    """A scheduled no-fly zone.

    Attributes:
        region_ids: the regions concerned.
        start_s, end_s: active for start_s <= t < end_s [s].
        subcells: sub-cells 0..5 closed in each of the regions; None = whole hexagons.
    """

    region_ids: tuple[int, ...]
    start_s: float
    end_s: float
    subcells: tuple[int, ...] | None = None

    def __post_init__(self):
        if not (math.isfinite(self.start_s) and not math.isnan(self.end_s)
                and self.start_s < self.end_s):
            raise ValueError(f'Closure needs finite start_s < end_s, got start_s={self.start_s!r}'
                             f', end_s={self.end_s!r}')
        if not self.region_ids:
            raise ValueError('Closure.region_ids must name at least one region')
        if self.subcells is not None and any(not 0 <= int(s) <= 5 for s in self.subcells):
            raise ValueError(f'Closure.subcells must be in 0..5, got {self.subcells!r}')

    def active(self, time_s: float) -> bool:
        """Whether the closure applies at time_s."""
        return self.start_s <= time_s < self.end_s

    def cells(self) -> list[tuple[int, int | None]]:
        """(region, sub-cell or None) pairs it covers."""
        if self.subcells is None:
            return [(int(r), None) for r in self.region_ids]
        return [(int(r), int(s)) for r in self.region_ids for s in self.subcells]


class GuidanceManager:
    """Decides when to replan and plans every active aircraft from its current position.

    Args:
        airspace: the airspace whose status the closures change.
        planner: any Planner (make_planner).
        replan_period_s: periodic replanning interval [s]; inf = never periodically.
        replan_on_new_flights: replan when flights are added / become active without a path.
        closures: the closure schedule.

    Attributes:
        revision: bumped at every replan that produced at least one path.
        paths: aircraft id -> latest PlannedPath.
        last_result: the latest PlanResult (or None).
        last_replan_s: time of the latest replan [s] (or None).
        replan_reasons: the triggers of the latest replan.
    """

    def __init__(self, airspace: Airspace, planner: Planner, replan_period_s: float = 60.0,
                 replan_on_new_flights: bool = True, closures=()):
        if not replan_period_s > 0:
            raise ValueError(f'replan_period_s must be > 0, got {replan_period_s!r}')
        self.airspace = airspace
        self.planner = planner
        self.replan_period_s = float(replan_period_s)
        self.replan_on_new_flights = bool(replan_on_new_flights)
        self.closures = list(closures)
        for k, closure in enumerate(self.closures):
            if not isinstance(closure, Closure):
                raise ValueError(f'closures[{k}] must be a Closure, got {type(closure).__name__}')
            for r in closure.region_ids:
                if not 0 <= int(r) < airspace.n_regions:
                    raise ValueError(f'closures[{k}]: region id {r} outside '
                                     f'0..{airspace.n_regions - 1}')
        self.revision = 0
        self.paths: dict[int, PlannedPath] = {}
        self.last_result: PlanResult | None = None
        self.last_replan_s: float | None = None
        self.replan_reasons: list[str] = []
        self._destinations: dict[int, np.ndarray] = {}
        self._origins: dict[int, np.ndarray] = {}
        self._new_flights = False
        self._requested = False
        self._planned_version: int | None = None
        self._owned: set = set()       # cells the schedule closed (and may reopen)
        self._seen: set = set()        # ids included in a plan (planned or failed)

    # ------------------------------------------------------------------ flights
    def add_flights(self, ids, origins, destinations) -> None:
        """Flights known to guidance (destination per id; origin kept for reference) [m]."""
        ids = np.atleast_1d(np.asarray(ids)).astype(np.int64)
        o = np.asarray(origins, dtype=float).reshape(-1, 3)
        d = np.asarray(destinations, dtype=float).reshape(-1, 3)
        if o.shape[0] != ids.size or d.shape[0] != ids.size:
            raise ValueError(f'add_flights: {ids.size} ids but {o.shape[0]} origins and '
                             f'{d.shape[0]} destinations')
        for k, fid in enumerate(ids):
            self._destinations[int(fid)] = d[k].copy()
            self._origins[int(fid)] = o[k].copy()
        if ids.size:
            self._new_flights = True

    def remove_flights(self, ids) -> None:
        """Arrived or cancelled flights."""
        for fid in np.atleast_1d(np.asarray(ids)).astype(np.int64):
            self._destinations.pop(int(fid), None)
            self._origins.pop(int(fid), None)
            self.paths.pop(int(fid), None)
            self._seen.discard(int(fid))

    def destination_of(self, aircraft_id: int) -> np.ndarray | None:
        """(3,) destination of a known flight [m], or None."""
        return self._destinations.get(int(aircraft_id))

    def request_replan(self) -> None:
        """Replan at the next update."""
        self._requested = True

    # ------------------------------------------------------------------ closures
    def apply_closures(self, time_s: float) -> None:
        """Bring the airspace status in line with the schedule at time_s."""
        wanted = set()
        for closure in self.closures:
            if closure.active(time_s):
                wanted.update(closure.cells())
        closed_r = self.airspace.closed_regions
        closed_s = self.airspace.closed_subcells
        for region, sub in sorted(wanted - self._owned, key=str):
            already = closed_r[region] if sub is None else closed_s[region, sub]
            if already:
                continue            # closed by someone else: not ours to reopen
            if sub is None:
                self.airspace.set_region_closed([region], True)
            else:
                self.airspace.set_subcells_closed(region, [sub], True)
            self._owned.add((region, sub))
        for region, sub in sorted(self._owned - wanted, key=str):
            if sub is None:
                self.airspace.set_region_closed([region], False)
            else:
                self.airspace.set_subcells_closed(region, [sub], False)
            self._owned.discard((region, sub))

    # ------------------------------------------------------------------ update
    def update(self, time_s: float, active_ids, positions) -> PlanResult | None:
        """Apply the schedule and replan if a trigger fired (module docstring).

        Args:
            time_s: current (sim) time [s].
            active_ids: (N,) ids of the aircraft in the air.
            positions: (N, 3) their current positions [m] (the new origins).

        Returns:
            The PlanResult of the replan, or None when no replan happened. Active aircraft
            without a known flight appear in its failures.
        """
        ids = np.atleast_1d(np.asarray(active_ids)).astype(np.int64)
        pos = np.asarray(positions, dtype=float).reshape(-1, 3) if ids.size else np.zeros((0, 3))
        if pos.shape[0] != ids.size:
            raise ValueError(f'update: {ids.size} active ids but {pos.shape[0]} positions')
        self.apply_closures(time_s)
        reasons = []
        if self.last_replan_s is None:
            reasons.append('first plan')
        elif time_s - self.last_replan_s >= self.replan_period_s:
            reasons.append('period')
        if self.replan_on_new_flights:
            if self._new_flights:
                reasons.append('new flights')
            elif any(int(i) not in self._seen for i in ids):
                reasons.append('aircraft without path')
        if self._planned_version is not None \
                and self.airspace.status_version != self._planned_version:
            reasons.append('airspace status')
        if self._requested:
            reasons.append('request')
        if not reasons or ids.size == 0:
            return None
        known = np.array([int(i) in self._destinations for i in ids], dtype=bool)
        dest = np.array([self._destinations[int(i)] for i in ids[known]]).reshape(-1, 3)
        result = self.planner.plan(ids[known], pos[known], dest, time_s=time_s)
        for fid in ids[~known]:
            result.failures[int(fid)] = (f'aircraft {fid}: active but has no flight plan '
                                         '(destination unknown to guidance)')
        self.paths.update(result.paths)
        self._seen.update(int(i) for i in ids)
        if result.paths:
            self.revision += 1
        self.last_result = result
        self.last_replan_s = float(time_s)
        self.replan_reasons = reasons
        self._planned_version = self.airspace.status_version
        self._new_flights = False
        self._requested = False
        return result
