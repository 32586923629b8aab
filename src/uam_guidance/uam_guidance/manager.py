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

Replan scope (``replan_scope``):
    * 'all' (the default; the paper's method): every trigger replans every active aircraft from
      its current position;
    * 'incremental': 'new flights' / 'aircraft without path' plan only those aircraft, and an
      'airspace status' change only the aircraft whose predicted regions (the pass-by regions
      still ahead of them on their current path, or the region they are in) the change
      touches; each time against the others' current paths, which stay as they are (Alg. 4
      continued from the fixed aircraft's cells). 'first plan', 'period' and 'request' still
      replan every aircraft, so the periodic replan of the paper keeps re-optimising the whole
      fleet. With ``affected_by_new_flights``, the aircraft that share an Alg. 3 cell (column,
      region) with a new flight's chosen path are re-chosen with it (a trial plan finds those
      cells; it runs within ``update``, also in asynchronous mode).

Tube commitments (``keep_tube_commitments``, default true): in a multi-layer airspace an
aircraft that has left its destination's layer (climbing or descending in a tube, or flying
in another layer, which it can only leave through a tube) keeps the path it is flying at
every replan until it is back in its destination's layer; the planner sees it as background
(its remaining pass-by cells load the regions like any other aircraft's). Without this a replan
caught an aircraft in the middle of a climb and, planning from the tube end nearer its
destination's layer, sent it back down, and every replan could flip an aircraft between the
layers, so few aircraft ever used the second layer. The paper does not describe replanning an
aircraft inside a tube; ``False`` restores the behaviour before (every aircraft replanned).

Asynchronous mode (``asynchronous=True``, for real time): ``update`` never waits for a plan. A
triggered replan is computed in a worker thread on a ``snapshot()`` of the airspace and the
positions of that step; its result is applied and returned by the first ``update`` after it is
ready (so a new path snapshot is used from the step after it is ready), and triggers that fire
meanwhile start the next one. The worker is a daemon thread: stopping the process does not wait
for a running replan. The synchronous default plans within ``update`` (lock-step runs
and the batch runner: deterministic).

Prefetching (``prefetch_lead_s``, default 10 s; 0 = off): the periodic replan plans every
aircraft from the region it is in by then, so it meets about one new OD pair per aircraft
(Alg. 1 for each: at city scale most of its cost). In the last ``prefetch_lead_s`` before it,
each ``update`` computes the candidates of a share of the aircraft (all of them by the last
step) from a guess of where each will be at the replan: its position moved on at its
velocity of the latest step (estimated from the positions of the previous ``update``). The
replan then finds most of its pairs cached and computes only the misses. The results do not
depend on it (a pair's candidates are the same whenever they are computed); only where the
time goes does: synchronous, within those ``update`` calls; asynchronous, in the worker after
that step's replan, if any.

Closures: a ``Closure`` is active for ``start_s <= t < end_s``. The manager closes what an active
closure covers and reopens it when no active closure covers it any more; it never reopens a region
or sub-cell that was already closed by someone else when the closure started.
"""

from collections.abc import Iterable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
import math
import threading

import numpy as np
import numpy.typing as npt

from uam_common.airspace import Airspace
from uam_common.numba_cache import njit_cached
from uam_guidance.cost import cell_state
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

    def __post_init__(self) -> None:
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


REPLAN_SCOPES = ('all', 'incremental')

# Aircraft ids below this are kept in dense per-id arrays (the simulator numbers its flights
# 0..F-1); larger ids still work, but are planned as 'all' would (never as a background).
_DENSE_IDS = 1 << 22


class _PassByTable:
    """Per aircraft id: the Alg. 3 pass-by cells of its current path and how far it got."""

    def __init__(self) -> None:
        self.regions = np.full((0, 1), -1, dtype=np.int64)    # (ids, M) -1 padded
        self.dist_m = np.zeros((0, 1))
        self.progress = np.zeros(0, dtype=np.int64)          # first pass-by region ahead
        self.valid = np.zeros(0, dtype=bool)

    def _room(self, max_id: int, width: int) -> None:
        rows, cols = self.regions.shape
        if max_id < rows and width <= cols:
            return
        new_rows = max(rows, max_id + 1, 2 * rows if max_id >= rows else rows)
        new_cols = max(cols, width)
        regions = np.full((new_rows, new_cols), -1, dtype=np.int64)
        dist = np.zeros((new_rows, new_cols))
        regions[:rows, :cols] = self.regions
        dist[:rows, :cols] = self.dist_m
        self.regions, self.dist_m = regions, dist
        self.progress = np.concatenate([self.progress, np.zeros(new_rows - rows, np.int64)])
        self.valid = np.concatenate([self.valid, np.zeros(new_rows - rows, dtype=bool)])

    def set(self, ids: np.ndarray, regions: np.ndarray, dist_m: np.ndarray) -> None:
        dense = (ids >= 0) & (ids < _DENSE_IDS)
        ids, regions, dist_m = ids[dense], regions[dense], dist_m[dense]
        if ids.size == 0:
            return
        self._room(int(ids.max()), regions.shape[1])
        self.regions[ids] = -1
        self.dist_m[ids] = 0.0
        self.regions[ids, :regions.shape[1]] = regions
        self.dist_m[ids, :regions.shape[1]] = dist_m
        self.progress[ids] = 0
        self.valid[ids] = True

    def clear(self, ids: np.ndarray) -> None:
        ids = ids[(ids >= 0) & (ids < self.valid.size)]
        self.valid[ids] = False

    def tracked(self, ids: np.ndarray) -> np.ndarray:
        """(N,) bool: ids with known pass-by cells."""
        out = np.zeros(ids.size, dtype=bool)
        inside = (ids >= 0) & (ids < self.valid.size)
        out[inside] = self.valid[ids[inside]]
        return out

    def remaining(self, ids: np.ndarray, current_regions: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Advance each aircraft's progress to its current region, then its cells ahead.

        An aircraft in the k-th pass-by region (looked for among the next 4) has the cells
        after it ahead: a replan from there would leave its origin region out, as Alg. 3 does.

        Returns:
            (regions (N, M), distances (N, M) [m]) shifted to start at the cells ahead.
        """
        _advance(self.regions, self.progress, ids, current_regions)
        width = self.regions.shape[1]
        cols = self.progress[ids][:, None] + np.arange(width)[None, :]
        inside = cols < width
        safe = np.where(inside, cols, 0)
        regions = np.where(inside, self.regions[ids[:, None], safe], -1)
        dist = np.where(inside, self.dist_m[ids[:, None], safe], 0.0)
        return regions, dist

    def cell_state(self, ids: np.ndarray, current_regions: np.ndarray, n_regions: int
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``remaining`` summed into Alg. 3's cell state (aircraft and distance per column and
        region), without building the (N, M) matrices.
        """
        _advance(self.regions, self.progress, ids, current_regions)
        return _cell_state(self.regions, self.dist_m, self.progress, ids, n_regions)


@njit_cached
def _advance(regions: np.ndarray, progress: np.ndarray, ids: np.ndarray,
             current: np.ndarray) -> None:
    """Progress of each aircraft past the first of its next 4 pass-by regions it is in."""
    width = regions.shape[1]
    for k in range(ids.size):
        i = ids[k]
        if current[k] < 0:
            continue
        for offset in range(4):
            col = progress[i] + offset
            if col >= width:
                break
            if regions[i, col] == current[k]:
                progress[i] = col + 1
                break


@njit_cached
def _cell_state(regions: np.ndarray, dist: np.ndarray, progress: np.ndarray, ids: np.ndarray,
                n_regions: int) -> tuple[np.ndarray, np.ndarray]:
    width = regions.shape[1]
    counts = np.zeros((width, n_regions), dtype=np.int64)
    sums = np.zeros((width, n_regions))
    for k in range(ids.size):
        i = ids[k]
        for col in range(progress[i], width):
            r = regions[i, col]
            if r < 0:
                break
            counts[col - progress[i], r] += 1
            sums[col - progress[i], r] += dist[i, col]
    return counts, sums


class _IdFlags:
    """A set of aircraft ids with vectorised membership (dense flags, a set for odd ids)."""

    def __init__(self) -> None:
        self.flags = np.zeros(0, dtype=bool)
        self.other: set = set()

    def add(self, ids: np.ndarray) -> None:
        dense = (ids >= 0) & (ids < _DENSE_IDS)
        if dense.any():
            top = int(ids[dense].max())
            if top >= self.flags.size:
                grown = np.zeros(max(top + 1, 2 * self.flags.size), dtype=bool)
                grown[:self.flags.size] = self.flags
                self.flags = grown
            self.flags[ids[dense]] = True
        self.other.update(int(i) for i in ids[~dense])

    def discard(self, ids: np.ndarray) -> None:
        inside = (ids >= 0) & (ids < self.flags.size)
        self.flags[ids[inside]] = False
        self.other.difference_update(int(i) for i in ids[~inside])

    def contains(self, ids: np.ndarray) -> np.ndarray:
        out = np.zeros(ids.size, dtype=bool)
        inside = (ids >= 0) & (ids < self.flags.size)
        out[inside] = self.flags[ids[inside]]
        if self.other:
            rest = np.flatnonzero(~inside)
            out[rest] = [int(i) in self.other for i in ids[rest]]
        return out


@dataclass
class _Job:
    """One replan: its inputs, and the result once computed."""

    time_s: float
    reasons: list
    ids: np.ndarray                 # the aircraft planned
    positions: np.ndarray
    destinations: np.ndarray
    unknown: np.ndarray             # active ids without a flight plan
    version: int                    # airspace status_version the plan sees
    status: tuple                   # (closed_regions, closed_subcells, N_cr) at that time
    background: tuple | None
    background_ids: np.ndarray
    future: Future | None = None
    result: PlanResult | None = None


class GuidanceManager:
    """Decides when to replan and plans the active aircraft from their current positions.

    Args:
        airspace: the airspace whose status the closures change.
        planner: any Planner (make_planner).
        replan_period_s: periodic replanning interval [s]; inf = never periodically.
        replan_on_new_flights: replan when flights are added / become active without a path.
        closures: the closure schedule.
        replan_scope: 'all' (default) or 'incremental' (module docstring); 'incremental'
            needs a planner that plans against a background ('fast'), else ValueError.
        affected_by_new_flights: with 'incremental', also re-choose the aircraft that share an
            Alg. 3 cell with a new flight's path.
        asynchronous: plan in a worker thread, never blocking ``update`` (module docstring).
        keep_tube_commitments: aircraft out of their destination's layer keep their paths
            (module docstring).
        prefetch_lead_s: how long before each periodic replan to start computing its
            candidates from guessed positions [s]; 0 = never (module docstring).

    Attributes:
        revision: bumped at every replan that produced at least one path.
        paths: aircraft id -> latest PlannedPath.
        last_result: the latest PlanResult (or None).
        last_replan_s: time of the latest replan [s] (or None); in asynchronous mode, the time
            whose positions the latest started replan used.
        replan_reasons: the triggers of the latest replan.
        replanned_aircraft: how many aircraft the latest replan planned.
        prefetched_pairs: OD pairs computed ahead of the periodic replans so far.
    """

    def __init__(self, airspace: Airspace, planner: Planner, replan_period_s: float = 60.0,
                 replan_on_new_flights: bool = True, closures: Iterable[Closure] = (),
                 replan_scope: str = 'all',
                 affected_by_new_flights: bool = False, asynchronous: bool = False,
                 keep_tube_commitments: bool = True, prefetch_lead_s: float = 10.0):
        if not replan_period_s > 0:
            raise ValueError(f'replan_period_s must be > 0, got {replan_period_s!r}')
        if not (math.isfinite(prefetch_lead_s) and prefetch_lead_s >= 0):
            raise ValueError(f'prefetch_lead_s must be a finite number >= 0, got '
                             f'{prefetch_lead_s!r}')
        if replan_scope not in REPLAN_SCOPES:
            raise ValueError(f'replan_scope must be one of {", ".join(REPLAN_SCOPES)}, got '
                             f'{replan_scope!r}')
        if replan_scope == 'incremental' and not getattr(planner, 'supports_background', False):
            raise ValueError(f"replan_scope 'incremental' needs a planner that plans against a "
                             f"background ('fast'), got {getattr(planner, 'name', planner)!r}")
        self.airspace = airspace
        self.planner = planner
        self.replan_period_s = float(replan_period_s)
        self.replan_on_new_flights = bool(replan_on_new_flights)
        self.replan_scope = replan_scope
        self.affected_by_new_flights = bool(affected_by_new_flights)
        self.asynchronous = bool(asynchronous)
        self.keep_tube_commitments = bool(keep_tube_commitments)
        self.prefetch_lead_s = float(prefetch_lead_s)
        self.prefetched_pairs = 0
        self.committed_aircraft = 0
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
        self._last_full_s: float | None = None
        self.replan_reasons: list[str] = []
        self.replanned_aircraft = 0
        self._destinations: dict[int, np.ndarray] = {}
        self._origins: dict[int, np.ndarray] = {}
        self._new_flights = False
        self._requested = False
        self._planned_version: int | None = None
        self._planned_status: tuple | None = None
        self._owned: set = set()       # cells the schedule closed (and may reopen)
        self._seen = _IdFlags()        # ids included in a plan (planned or failed)
        self._known = _IdFlags()       # ids with a flight plan (the keys of _destinations)
        # ids by their destination's layer (the tube commitments ask every step)
        self._destination_layer = [_IdFlags() for _ in range(airspace.n_layers)]
        self._pass_by = _PassByTable()
        self._job: _Job | None = None
        self._worker: Future | None = None     # the worker thread's whole run (asynchronous)
        self._previous: tuple | None = None    # (time, ids, positions) of the latest update
        self._prefetch_round: float | None = None   # the full replan the guesses follow
        self._prefetched = _IdFlags()         # aircraft guessed in this round
        self._release_pins = False
        self._closed = False
        if self.asynchronous and getattr(planner, 'supports_background', False):
            # Load the kernels now: loading them later, in the worker, would hold numba's
            # compiler lock while the step path loads its own.
            planner.warm_up()

    # ------------------------------------------------------------------ flights
    def add_flights(self, ids: npt.ArrayLike, origins: npt.ArrayLike,
                    destinations: npt.ArrayLike) -> None:
        """Flights known to guidance (destination per id; origin kept for reference) [m]."""
        ids = np.atleast_1d(np.asarray(ids)).astype(np.int64)
        o = np.asarray(origins, dtype=float).reshape(-1, 3)
        d = np.asarray(destinations, dtype=float).reshape(-1, 3)
        if o.shape[0] != ids.size or d.shape[0] != ids.size:
            raise ValueError(f'add_flights: {ids.size} ids but {o.shape[0]} origins and '
                             f'{d.shape[0]} destinations')
        for k, fid in enumerate(ids.tolist()):
            self._destinations[fid] = d[k].copy()
            self._origins[fid] = o[k].copy()
        self._known.add(ids)
        layers = self.airspace.layer_of(d[:, 2])
        for layer, flags in enumerate(self._destination_layer):
            flags.discard(ids)
            flags.add(ids[layers == layer])
        if ids.size:
            self._new_flights = True

    def remove_flights(self, ids: npt.ArrayLike) -> None:
        """Arrived or cancelled flights."""
        ids = np.atleast_1d(np.asarray(ids)).astype(np.int64)
        for fid in ids.tolist():
            self._destinations.pop(fid, None)
            self._origins.pop(fid, None)
            self.paths.pop(fid, None)
        self._seen.discard(ids)
        self._known.discard(ids)
        for flags in self._destination_layer:
            flags.discard(ids)
        self._pass_by.clear(ids)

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
    def update(self, time_s: float, active_ids: npt.ArrayLike, positions: npt.ArrayLike
               ) -> PlanResult | None:
        """Apply the schedule and replan if a trigger fired (module docstring).

        Args:
            time_s: current (sim) time [s].
            active_ids: (N,) ids of the aircraft in the air.
            positions: (N, 3) their current positions [m] (the new origins).

        Returns:
            The PlanResult of the replan, or None when no replan happened (asynchronous: of
            the replan that became ready since the last call). Active aircraft without a known
            flight appear in its failures.
        """
        if self._closed:
            raise RuntimeError('update: the GuidanceManager was closed')
        ids = np.atleast_1d(np.asarray(active_ids)).astype(np.int64)
        pos = np.asarray(positions, dtype=float).reshape(-1, 3) if ids.size else np.zeros((0, 3))
        if pos.shape[0] != ids.size:
            raise ValueError(f'update: {ids.size} active ids but {pos.shape[0]} positions')
        self.apply_closures(time_s)
        finished = None
        if self._job is not None and self._job.future is not None and self._job.future.done():
            finished = self._finish(self._job)
        if self._worker is not None and self._worker.done():
            worker, self._worker = self._worker, None
            worker.result()                  # a prefetch's error, raised in the main thread
        previous, self._previous = self._previous, (float(time_s), ids, pos.copy())
        if self._job is not None or self._worker is not None:
            return finished                  # the worker is still busy: triggers wait
        reasons = self._reasons(time_s, ids)
        job = self._start(time_s, reasons, ids, pos) if reasons and ids.size else None
        guesses = self._guesses(time_s, ids, pos, previous)
        if job is None and guesses is None:
            return finished                  # nothing due (or incremental, nobody to plan)
        if not self.asynchronous:
            if job is not None:
                job.result = self._run(job)
                finished = self._finish(job)
            if guesses is not None:
                self._prefetch(guesses)
            return finished
        self._worker = Future()
        planned: Future | None = None
        if job is not None:
            self._job = job
            job.future = planned = Future()

        def work(worker: Future = self._worker) -> None:
            try:
                if job is not None and planned is not None:
                    try:
                        planned.set_result(self._run(job))
                    except BaseException as error:      # handed to the main thread by _finish
                        planned.set_exception(error)
                if guesses is not None:
                    self._prefetch(guesses)
                worker.set_result(None)
            except BaseException as error:
                worker.set_exception(error)

        # A daemon thread: a replan still running when the node is stopped must not hold the
        # process up (its result would be thrown away anyway).
        threading.Thread(target=work, name='replan', daemon=True).start()
        return finished

    def busy(self) -> bool:
        """True while an asynchronous replan (or prefetch) is running, or a replan waits to be
        applied.
        """
        return self._job is not None or (self._worker is not None and not self._worker.done())

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the running asynchronous replan to be ready (applied at the next update)
        and the worker to be idle.

        Returns:
            True when nothing runs any more.
        """
        for future in (self._job.future if self._job is not None else None, self._worker):
            if future is None:
                continue
            try:
                future.result(timeout=timeout_s)
            except FutureTimeout:
                return False
        return True

    def close(self, timeout_s: float | None = 0.0) -> None:
        """Drop the running asynchronous replan (waiting at most ``timeout_s`` for it; the
        thread is a daemon, so a process may exit while it runs).
        """
        if self._job is not None or self._worker is not None:
            self.wait(timeout_s)
        self._job = None
        self._worker = None
        self._closed = True

    def _reasons(self, time_s: float, ids: np.ndarray) -> list[str]:
        reasons = []
        if self._last_full_s is None:
            reasons.append('first plan')
        elif time_s - self._last_full_s >= self.replan_period_s:
            reasons.append('period')
        if self.replan_on_new_flights:
            if self._new_flights:
                reasons.append('new flights')
            elif ids.size and not self._seen.contains(ids).all():
                reasons.append('aircraft without path')
        if self._planned_version is not None \
                and self.airspace.status_version != self._planned_version:
            reasons.append('airspace status')
        if self._requested:
            reasons.append('request')
        return reasons

    def _status(self) -> tuple:
        return (self.airspace.closed_regions.copy(), self.airspace.closed_subcells.copy(),
                self.airspace.critical_accumulation.copy())

    def _changed_regions(self) -> np.ndarray:
        """Regions whose closure or N_cr changed since the latest plan."""
        if self._planned_status is None:
            return np.arange(self.airspace.n_regions)
        closed, subcells, ncr = self._planned_status
        now_closed, now_sub, now_ncr = self._status()
        return np.flatnonzero((closed != now_closed) | (subcells != now_sub).any(axis=1)
                              | (ncr != now_ncr))

    def _start(self, time_s: float, reasons: list, ids: np.ndarray, pos: np.ndarray
               ) -> _Job | None:
        """Choose the aircraft to plan and consume the triggers (None: nobody to plan)."""
        known = self._known.contains(ids)
        unknown = ids[~known]
        plan_rows = np.flatnonzero(known)
        background = None
        background_ids = np.zeros(0, dtype=np.int64)
        full = {'first plan', 'period', 'request'} & set(reasons)
        if self.replan_scope == 'incremental' and not full:
            tracked = self._pass_by.tracked(ids) & known
            chosen = known & ~self._seen.contains(ids)
            if 'airspace status' in reasons:
                changed = self._changed_regions()
                rows = np.flatnonzero(tracked)
                current = self.airspace.region_of(pos[rows])
                ahead, _ = self._pass_by.remaining(ids[rows], current)
                touched = (np.isin(ahead, changed).any(axis=1) | np.isin(current, changed))
                chosen[rows[touched]] = True
            bg_rows = np.flatnonzero(tracked & ~chosen)
            if self.affected_by_new_flights and chosen.any() and bg_rows.size:
                chosen |= self._sharing_cells(ids, pos, chosen, bg_rows)
                bg_rows = np.flatnonzero(tracked & ~chosen)
            plan_rows = np.flatnonzero(chosen)
            if plan_rows.size == 0 and unknown.size == 0:
                self._seen.add(ids)
                self._planned_version = self.airspace.status_version
                self._planned_status = self._status()
                self._new_flights = False
                return None
            current = self.airspace.region_of(pos[bg_rows])
            background = self._pass_by.cell_state(ids[bg_rows], current, self.airspace.n_regions)
            background_ids = ids[bg_rows]
        committed = self._committed(ids, pos, known)
        self.committed_aircraft = int(np.count_nonzero(committed[plan_rows]))
        if self.committed_aircraft:
            plan_rows = plan_rows[~committed[plan_rows]]
            if getattr(self.planner, 'supports_background', False):
                bg_rows = np.union1d(np.flatnonzero(np.isin(ids, background_ids)),
                                     np.flatnonzero(committed))
                current = self.airspace.region_of(pos[bg_rows])
                background = self._pass_by.cell_state(ids[bg_rows], current,
                                                      self.airspace.n_regions)
                background_ids = ids[bg_rows]
        plan_ids = ids[plan_rows]
        dest = np.array([self._destinations[i] for i in plan_ids.tolist()]).reshape(-1, 3)
        job = _Job(time_s=float(time_s), reasons=reasons, ids=plan_ids,
                   positions=pos[plan_rows].copy(), destinations=dest, unknown=unknown,
                   version=self.airspace.status_version, status=self._status(),
                   background=background, background_ids=background_ids)
        # Triggers are consumed when a replan starts (asynchronous: while it runs).
        self._seen.add(ids)
        self.last_replan_s = float(time_s)
        if self.replan_scope != 'incremental' or full:
            self._last_full_s = float(time_s)      # the period counts from replans of all
        self._planned_version = job.version
        self._planned_status = job.status
        self._new_flights = False
        self._requested = False
        return job

    def _committed(self, ids: np.ndarray, pos: np.ndarray, known: np.ndarray) -> np.ndarray:
        """(N,) bool: aircraft out of their destination's layer that keep their paths."""
        out = np.zeros(ids.size, dtype=bool)
        if not self.keep_tube_commitments or self.airspace.n_layers < 2 or ids.size == 0:
            return out
        rows = np.flatnonzero(known & self._pass_by.tracked(ids))
        if rows.size == 0:
            return out
        here = self.airspace.layer_of(pos[rows, 2])
        there = np.full(rows.size, -1, dtype=np.int64)
        for layer, flags in enumerate(self._destination_layer):
            there[flags.contains(ids[rows])] = layer
        out[rows] = (here < 0) | (here != there)
        return out

    def _sharing_cells(self, ids: np.ndarray, pos: np.ndarray, chosen: np.ndarray,
                       bg_rows: np.ndarray) -> np.ndarray:
        """Background aircraft that share an Alg. 3 cell with the chosen ones' planned paths.

        The chosen aircraft's cells are those of a plan of them alone against the background
        (a trial); the ones sharing a (column, region) with it are re-chosen with them.
        """
        rows = np.flatnonzero(chosen)
        current = self.airspace.region_of(pos[bg_rows])
        bg = self._pass_by.remaining(ids[bg_rows], current)
        dest = np.array([self._destinations[i] for i in ids[rows].tolist()]).reshape(-1, 3)
        self._use_airspace()
        trial = self.planner.plan(ids[rows], pos[rows], dest,
                                  background=cell_state(bg[0], bg[1], self.airspace.n_regions))
        out = np.zeros(ids.size, dtype=bool)
        if trial.pass_by_regions is None or trial.pass_by_regions.size == 0:
            return out
        n_regions = self.airspace.n_regions
        cells = trial.pass_by_regions
        cols = np.broadcast_to(np.arange(cells.shape[1]), cells.shape)
        keys = np.unique((cols * n_regions + cells)[cells >= 0])
        bg_cells = bg[0]
        bg_cols = np.broadcast_to(np.arange(bg_cells.shape[1]), bg_cells.shape)
        bg_keys = np.where(bg_cells >= 0, bg_cols * n_regions + bg_cells, -1)
        out[bg_rows[np.isin(bg_keys, keys).any(axis=1)]] = True
        return out

    def _use_airspace(self) -> None:
        """Asynchronous: the planner works on a snapshot (the live status may change meanwhile);
        synchronous: on the live airspace itself.
        """
        self.planner.use_airspace(self.airspace.snapshot() if self.asynchronous
                                  else self.airspace)

    def _guesses(self, time_s: float, ids: np.ndarray, pos: np.ndarray,
                 previous: tuple | None) -> tuple | None:
        """This step's share of the prefetch before the next periodic replan (module
        docstring): (guessed origins, destinations, release earlier pins), or None.
        """
        lead = self.prefetch_lead_s
        if lead <= 0 or not math.isfinite(self.replan_period_s) or self._last_full_s is None \
                or ids.size == 0 or not hasattr(self.planner, 'prefetch'):
            return None
        remaining_s = self._last_full_s + self.replan_period_s - float(time_s)
        if not 0 < remaining_s <= lead:
            return None
        if self._prefetch_round != self._last_full_s:
            self._prefetch_round = self._last_full_s
            self._prefetched = _IdFlags()
            self._release_pins = True
        known = self._known.contains(ids)
        rows = np.flatnonzero(known & ~self._prefetched.contains(ids)
                              & ~self._committed(ids, pos, known))
        if rows.size == 0:
            return None
        velocity = np.zeros((rows.size, 3))
        step_s = remaining_s
        if previous is not None and previous[0] < time_s and previous[1].size:
            step_s = float(time_s) - previous[0]
            prev_ids, prev_pos = previous[1], previous[2]
            order = np.argsort(prev_ids, kind='stable')
            at = np.minimum(np.searchsorted(prev_ids, ids[rows], sorter=order), prev_ids.size - 1)
            match = prev_ids[order[at]] == ids[rows]
            velocity[match] = (pos[rows[match]] - prev_pos[order[at[match]]]) / step_s
        # An even share per remaining step, so that the last step before the replan guesses
        # the rest from the nearest (most accurate) positions.
        steps_left = max(1, math.ceil(remaining_s / step_s - 1e-9))
        take = rows[:math.ceil(rows.size / steps_left)]
        velocity = velocity[:take.size]
        self._prefetched.add(ids[take])
        guess = pos[take] + velocity * remaining_s
        dest = np.array([self._destinations[i] for i in ids[take].tolist()]).reshape(-1, 3)
        release, self._release_pins = self._release_pins, False
        return guess, dest, release

    def _prefetch(self, guesses: tuple) -> None:
        """Compute a share's candidates (in the worker thread when asynchronous)."""
        self._use_airspace()
        origins, destinations, release = guesses
        self.prefetched_pairs += int(self.planner.prefetch(origins, destinations,
                                                           release_earlier=release))

    def _run(self, job: _Job) -> PlanResult:
        """The plan itself (in the worker thread when asynchronous)."""
        self._use_airspace()
        return self.planner.plan(job.ids, job.positions, job.destinations, time_s=job.time_s,
                                 background=job.background)

    def _finish(self, job: _Job) -> PlanResult:
        """Apply a computed replan (main thread)."""
        self._job = None
        result = job.result if job.future is None else job.future.result()
        assert result is not None
        for fid in job.unknown.tolist():
            result.failures[int(fid)] = (f'aircraft {fid}: active but has no flight plan '
                                         '(destination unknown to guidance)')
        if self.asynchronous:
            # Aircraft that arrived (or were removed) while the plan ran keep no path.
            gone = [i for i in result.paths if i not in self._destinations]
            for i in gone:
                del result.paths[i]
        self.paths.update(result.paths)
        if result.planned_ids is not None and result.pass_by_regions is not None \
                and result.pass_by_dist_m is not None:
            keep = self._known.contains(result.planned_ids)
            self._pass_by.set(result.planned_ids[keep], result.pass_by_regions[keep],
                              result.pass_by_dist_m[keep])
        if result.paths:
            self.revision += 1
        result.status_version = int(job.version)
        self.last_result = result
        self.replan_reasons = job.reasons
        self.replanned_aircraft = int(job.ids.size)
        result.stats['replanned_aircraft'] = int(job.ids.size)
        result.stats['replan_scope'] = ('incremental' if job.background is not None else 'all')
        result.stats['background_aircraft'] = int(job.background_ids.size)
        result.stats['committed_aircraft'] = self.committed_aircraft
        return result
