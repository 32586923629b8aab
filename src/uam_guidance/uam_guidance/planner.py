"""Route guidance planners behind one interface, chosen by name (``make_planner``).

Methods:
    'direct'      baseline without guidance: origin -> destination, no waypoint.
    'fast'        the paper's framework: candidate paths (Alg. 1), fast cost (Alg. 3),
                  prioritised search by ascending OD distance (Alg. 4).
    'exhaustive'  exact minimum of the Alg. 3 cost over the joint decision (branch and bound,
                  small fleets); reports whether the search completed.
    'predictive'  Alg. 4 with the cost of Alg. 2 (4D prediction) instead of Alg. 3; O(N^2 K)
                  predictions, so for small fleets.
    'exhaustive_predictive'  exact minimum of eq. 1 with the Alg. 2 travel times (the paper's
                  exhaustive search, sec. 3.2.4): branch and bound with a free-flow bound, one
                  prediction per leaf; small fleets.

Waypoint altitudes: an intermediate waypoint gets the altitude interpolated between the
origin's and the destination's z by the fraction of horizontal path length flown up to it,
clipped to the band of the waypoint's layer (so a 2D layer gives its z_m, a 3D band keeps the
aircraft's altitude instead of flattening all traffic onto z_m, and tube ends sit at the band
edge nearest the other layer).

Bad input never fails the fleet: an aircraft whose origin or destination is not finite, outside
the airspace, in a closed region or closed sub-cell, or without an open path between them is
left out of ``paths`` and reported in ``failures`` with its id and the point.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
import time
from typing import Any, cast, Protocol

import numpy as np
import numpy.typing as npt

from uam_common.airspace import Airspace
from uam_guidance.candidate_paths import CandidateCache, CandidatePath, MAX_CANDIDATES
from uam_guidance.cost import joint_cost, pass_by_matrix
from uam_guidance.prediction import predict_trajectories
from uam_guidance.search import (
    branch_and_bound,
    greedy_search,
    greedy_search_from,
    improve_choice,
    priority_order,
)
from uam_guidance.speed_rule import inverse_sigmoid_speed


@dataclass
class PlannedPath:
    """One aircraft's path.

    Attributes:
        waypoints: (m + 2, 3) origin (or current position), region waypoints, destination [m].
        region_ids: (m,) region of each intermediate waypoint (a region crossed through its open
            sub-cells, or a tube end, may appear on consecutive waypoints).
    """

    waypoints: np.ndarray
    region_ids: np.ndarray


@dataclass
class PlanResult:
    """Result of one plan call.

    Attributes:
        paths: aircraft id -> path, for every aircraft that could be planned.
        failures: aircraft id -> reason naming the aircraft and the point.
        cost_s: estimated total cost J of the chosen joint path (Alg. 3) [s].
        plan_ms: wall time of the call [ms].
        stats: method-specific figures (e.g. 'complete' and 'nodes' of the exhaustive search,
            'predicted_cost_s' of the predictive planner, candidate cache hits and misses).
        planned_ids: (n,) the aircraft of ``paths`` in table order (None for 'direct').
        pass_by_regions: (n, M) their chosen pass-by regions, -1 padded (Alg. 3's rows).
        pass_by_dist_m: (n, M) the in-region distances of those cells [m].
        status_version: the airspace status_version the plan saw (set by the GuidanceManager;
            an asynchronous plan sees the status of its start).
    """

    paths: dict
    failures: dict
    cost_s: float
    plan_ms: float
    stats: dict = field(default_factory=dict)
    planned_ids: np.ndarray | None = None
    pass_by_regions: np.ndarray | None = None
    pass_by_dist_m: np.ndarray | None = None
    status_version: int = 0


class Planner(Protocol):
    """What every planner offers."""

    name: str

    supports_background: bool

    def plan(self, aircraft_ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
             time_s: float = 0.0, background: tuple[np.ndarray, np.ndarray] | None = None
             ) -> PlanResult:
        """Plan every aircraft; see the module docstring."""

    def use_airspace(self, airspace: Airspace) -> None:
        """Plan on another Airspace of the same geometry (e.g. a snapshot)."""

    def warm_up(self) -> None:
        """Load the kernels before the first real plan."""

    def prefetch(self, origins: np.ndarray, destinations: np.ndarray,
                 release_earlier: bool = False) -> int:
        """Compute ahead the candidates a later plan from these points would need."""


def _fmt(point: npt.ArrayLike) -> str:
    return '(' + ', '.join(f'{v:.1f}' for v in np.asarray(point, dtype=float)) + ')'


def _check_arrays(aircraft_ids: npt.ArrayLike, origins: npt.ArrayLike,
                  destinations: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ids = np.asarray(aircraft_ids).reshape(-1)
    if ids.size and ids.dtype.kind not in 'iu':
        raise ValueError(f'aircraft_ids must be integers, got dtype {ids.dtype}')
    ids = ids.astype(np.int64)
    o = np.asarray(origins, dtype=float)
    d = np.asarray(destinations, dtype=float)
    for name, arr in (('origins', o), ('destinations', d)):
        if arr.shape != (ids.size, 3):
            raise ValueError(f'{name} must have shape ({ids.size}, 3) to match aircraft_ids, '
                             f'got {arr.shape}')
    return ids, o, d


class _BasePlanner:
    """Validation, point location and output shared by every method."""

    name = 'base'

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_closed_origin: bool = False, tube_foot_waypoints: bool = False):
        if not isinstance(airspace, Airspace):
            raise ValueError(f'planner needs an Airspace, got {type(airspace).__name__}')
        self.airspace = airspace
        self.cache = CandidateCache(airspace, max_candidates, allow_closed_origin,
                                    tube_foot_waypoints=tube_foot_waypoints)
        self.allow_closed_origin = bool(allow_closed_origin)

    # -------------------------------------------------------------- validation
    def _locate(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                failures: dict[int, str], check_closures: bool = True
                ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Rows that can be planned, with their regions and routing nodes."""
        airspace = self.airspace
        n = ids.size
        ok = np.ones(n, dtype=bool)
        _, first = np.unique(ids, return_index=True)
        dup = np.ones(n, dtype=bool)
        dup[first] = False
        for row in np.flatnonzero(dup):
            failures[int(ids[row])] = (f'aircraft {ids[row]}: listed more than once in this '
                                       f'plan request (row {row}); only its first row is planned')
        ok &= ~dup
        regions, subcells = {}, {}
        for label, pts in (('origin', origins), ('destination', destinations)):
            finite = np.isfinite(pts).all(axis=1)
            reg = airspace.region_of(pts)
            sub = airspace.subcell_of(pts, reg)
            if label == 'origin':
                tube_end = self._tube_origin(pts, destinations, reg)
                in_tube = np.flatnonzero(tube_end >= 0)
                if in_tube.size:
                    reg[in_tube] = tube_end[in_tube]
                    level = pts[in_tube].copy()
                    level[:, 2] = airspace.centres[tube_end[in_tube], 2]
                    sub[in_tube] = airspace.subcell_of(level, tube_end[in_tube])
                regions['tube_origin'] = tube_end
            layer = airspace.layer_of(np.where(finite, pts[:, 2], np.nan))
            for row in np.flatnonzero(ok & ~finite):
                failures[int(ids[row])] = (f'aircraft {ids[row]}: {label} {_fmt(pts[row])} is '
                                           'not a finite point')
            ok &= finite
            for row in np.flatnonzero(ok & (reg < 0)):
                where = ('in no layer band' if layer[row] < 0 else
                         f'outside every hexagon of layer {layer[row]}')
                failures[int(ids[row])] = (f'aircraft {ids[row]}: {label} {_fmt(pts[row])} m is '
                                           f'outside the airspace ({where})')
            ok &= reg >= 0
            if check_closures:
                closed_r = np.zeros(n, dtype=bool)
                closed_s = np.zeros(n, dtype=bool)
                rows = np.flatnonzero(ok)
                closed_r[rows] = airspace.region_blocked()[reg[rows]]
                closed_s[rows] = airspace.closed_subcells[reg[rows], sub[rows]] & ~closed_r[rows]
                exempt = label == 'origin' and self.allow_closed_origin
                if not exempt:
                    for row in np.flatnonzero(ok & closed_r):
                        failures[int(ids[row])] = (
                            f'aircraft {ids[row]}: {label} {_fmt(pts[row])} m lies in closed '
                            f'region R{reg[row]}')
                    for row in np.flatnonzero(ok & closed_s):
                        failures[int(ids[row])] = (
                            f'aircraft {ids[row]}: {label} {_fmt(pts[row])} m lies in closed '
                            f'sub-cell {sub[row]} of region R{reg[row]}')
                    ok &= ~closed_r & ~closed_s
            regions[label], subcells[label] = reg, sub
        return ok, regions, subcells

    def _tube_origin(self, origins: np.ndarray, destinations: np.ndarray, regions: np.ndarray
                     ) -> np.ndarray:
        """Tube end assigned to origins that lie inside a vertical tube between two bands.

        An aircraft caught by a replan while climbing or descending in a tube (outside every
        band, inside the tube's hexagon footprint) is planned from the tube end whose layer is
        nearer the destination's layer (ties: nearer in z); its path first completes the
        vertical move to that end's band. Returns (N,) region ids, -1 for the other rows.
        """
        airspace = self.airspace
        out = np.full(origins.shape[0], -1, dtype=np.int64)
        if airspace.tube_pairs.shape[0] == 0:
            return out
        z = origins[:, 2]
        dest_layer = airspace.layer_of(destinations[:, 2])
        for a, b in airspace.tube_pairs:
            la, lb = int(airspace.region_layer[a]), int(airspace.region_layer[b])
            lo, hi = min(la, lb), max(la, lb)
            with np.errstate(invalid='ignore'):
                between = (z > airspace.layer_z_max_m[lo]) & (z < airspace.layer_z_min_m[hi])
            rel = origins[:, :2] - airspace.centres[a, :2]
            with np.errstate(invalid='ignore'):
                footprint = (np.abs(rel @ airspace.direction_unit[:3].T).max(axis=1)
                             <= airspace.apothem_m)
            hit = between & footprint & (regions < 0) & (out < 0)
            if not hit.any():
                continue
            da = np.abs(la - dest_layer)
            db = np.abs(lb - dest_layer)
            za = np.abs(z - airspace.layer_z_m[la])
            zb = np.abs(z - airspace.layer_z_m[lb])
            pick_a = np.where((dest_layer >= 0) & (da != db), da < db, za <= zb)
            out[hit] = np.where(pick_a, a, b)[hit]
        return out

    # -------------------------------------------------------------- candidates
    def _candidate_table(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                         failures: dict[int, str]) -> dict[str, Any]:
        """Locate, fetch candidates per OD node pair and build the search table.

        Returns a dict: 'rows' (aircraft rows planned), 'cand_index' (n, K) candidate ids in
        the cache's store (-1 padded), 'cand_regions' / 'cand_dist' (n, K, M) pass-by regions
        and in-region distances [m] (search.py), 'n_cand' (n,), 'tube_origin', 'regions'.
        """
        ok, regions, subcells = self._locate(ids, origins, destinations, failures)
        rows = np.flatnonzero(ok)
        graph = self.cache.graph
        o_node = graph.node_of(regions['origin'][rows], subcells['origin'][rows])
        d_node = graph.node_of(regions['destination'][rows], subcells['destination'][rows])
        pair_rows = self.cache.lookup(o_node, d_node)
        store = self.cache.store
        n_cand = store.pair_count[pair_rows]
        for k in np.flatnonzero(n_cand == 0):
            row = rows[k]
            failures[int(ids[row])] = (
                f'aircraft {ids[row]}: no open path from origin {_fmt(origins[row])} m '
                f'(region R{regions["origin"][row]}) to destination {_fmt(destinations[row])} m '
                f'(region R{regions["destination"][row]})')
        keep = n_cand > 0
        rows, pair_rows, n_cand = rows[keep], pair_rows[keep], n_cand[keep]
        n = rows.size
        k_max = max(int(n_cand.max()) if n else 1, 1)
        slot = np.arange(k_max)
        valid = slot[None, :] < n_cand[:, None]
        cand_index = np.where(valid, store.pair_first[pair_rows][:, None] + slot[None, :], -1)
        safe = np.where(valid, cand_index, 0)
        cost_len = np.where(valid, store.cost_len[safe], 0)
        m_max = max(int(cost_len.max()) if n else 0, 1)
        col = np.arange(m_max)
        in_cost = col[None, None, :] < cost_len[:, :, None]
        flat = np.where(in_cost, store.cost_start[safe][:, :, None] + col[None, None, :], 0)
        cand_regions = np.where(in_cost, store.cost_regions[flat], -1)
        cand_dist = np.where(in_cost, store.cost_dist_m[flat], 0.0)
        if n:
            has_cost = valid & (cost_len > 0)
            wp_first = store.wp_nodes[np.where(has_cost, store.wp_start[safe], 0)]
            wp_last = store.wp_nodes[np.where(
                has_cost, store.wp_start[safe] + store.wp_len[safe] - 1, 0)]
            t_first = np.where(has_cost[:, :, None], graph.node_position[wp_first], 0.0)
            t_last = np.where(has_cost[:, :, None], graph.node_position[wp_last], 0.0)
            first_flag = has_cost & store.first_to_cost[safe]
            last_flag = has_cost & store.last_to_cost[safe]
            o = origins[rows][:, None, :]
            d = destinations[rows][:, None, :]
            first_half = 0.5 * np.linalg.norm(t_first - o, axis=2)
            last_half = 0.5 * np.linalg.norm(d - t_last, axis=2)
            cand_dist[:, :, 0] += np.where(first_flag, first_half, 0.0)
            li = np.where(has_cost, cost_len - 1, 0)
            a_idx, k_idx = np.meshgrid(np.arange(n), slot, indexing='ij')
            cand_dist[a_idx, k_idx, li] += np.where(last_flag, last_half, 0.0)
        return {'rows': rows, 'cand_index': cand_index, 'tube_origin': regions['tube_origin'],
                'cand_regions': cand_regions, 'cand_dist': cand_dist, 'n_cand': n_cand,
                'regions': regions}

    def _candidates_of(self, table: dict[str, Any], i: int) -> list[CandidatePath]:
        """The CandidatePath objects of table row i (for methods that need whole paths)."""
        graph = self.cache.graph
        return [self.cache.store.candidate(graph, int(c)) for c in table['cand_index'][i]
                if c >= 0]

    # -------------------------------------------------------------- output
    def _waypoints(self, origins: np.ndarray, destinations: np.ndarray, xyz: np.ndarray,
                   wp_regions: np.ndarray) -> np.ndarray:
        """(n, w + 2, 3) waypoints of n aircraft sharing the intermediate waypoints ``xyz``."""
        airspace = self.airspace
        n, w = origins.shape[0], xyz.shape[0]
        out = np.empty((n, w + 2, 3))
        out[:, 0] = origins
        out[:, -1] = destinations
        if w:
            out[:, 1:-1] = xyz[None]
            first = np.linalg.norm(xyz[None, 0, :2] - origins[:, :2], axis=1)
            inner = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xyz[:, :2], axis=0),
                                                                   axis=1))])
            last = np.linalg.norm(destinations[:, :2] - xyz[None, -1, :2], axis=1)
            total = first + inner[-1] + last
            frac = np.divide(first[:, None] + inner[None, :], total[:, None],
                             out=np.zeros((n, w)), where=total[:, None] > 0)
            z = origins[:, 2:3] + frac * (destinations[:, 2:3] - origins[:, 2:3])
            layer = airspace.region_layer[wp_regions]
            out[:, 1:-1, 2] = np.clip(z, airspace.layer_z_min_m[layer][None, :],
                                      airspace.layer_z_max_m[layer][None, :])
        return out

    def _build_paths(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                     table: dict[str, Any], choice: np.ndarray,
                     paths: dict[int, PlannedPath]) -> None:
        """Fill ``paths`` for the chosen candidates (all aircraft at once).

        The waypoints are what ``_waypoints`` gives each aircraft for its candidate, computed
        with the same arithmetic over flat arrays (one row per waypoint of every aircraft).
        """
        rows = table['rows']
        if rows.size == 0:
            return
        store = self.cache.store
        graph = self.cache.graph
        airspace = self.airspace
        cand = table['cand_index'][np.arange(rows.size), choice]
        o, d = origins[rows], destinations[rows]
        count = store.wp_len[cand].copy()
        start = store.wp_start[cand]
        fallback = np.zeros(rows.size, dtype=bool)
        direct = np.flatnonzero(store.check_direct[cand])
        if direct.size:
            # Straight leg would cut a closed cell: go through the destination node.
            fallback[direct] = airspace.segment_cuts_closed(o[direct], d[direct])
            count[fallback] = 1
        offsets = np.concatenate([[0], np.cumsum(count)])
        total_w = int(offsets[-1])
        owner = np.repeat(np.arange(rows.size), count)
        j = np.arange(total_w) - offsets[owner]
        flat = start[owner] + j
        nodes = np.where(fallback[owner], store.dest_node[cand][owner],
                         store.wp_nodes[np.where(fallback[owner], 0, flat)])
        cum = np.where(fallback[owner], 0.0, store.wp_cum_m[np.where(fallback[owner], 0, flat)])
        xyz = graph.node_position[nodes]
        wp_regions = graph.node_region[nodes].astype(np.int64)
        has = count > 0
        first_xyz = xyz[np.where(has, offsets[:-1], 0)] if total_w else np.zeros((rows.size, 3))
        last_xyz = xyz[np.where(has, offsets[1:] - 1, 0)] if total_w else np.zeros((rows.size, 3))
        first = np.linalg.norm(first_xyz[:, :2] - o[:, :2], axis=1)
        last = np.linalg.norm(d[:, :2] - last_xyz[:, :2], axis=1)
        inner_end = cum[np.where(has, offsets[1:] - 1, 0)] if total_w else np.zeros(rows.size)
        total = first + inner_end + last
        frac = np.divide(first[owner] + cum, total[owner], out=np.zeros(total_w),
                         where=total[owner] > 0)
        z = o[owner, 2] + frac * (d[owner, 2] - o[owner, 2])
        layer = airspace.region_layer[wp_regions]
        xyz[:, 2] = np.clip(z, airspace.layer_z_min_m[layer], airspace.layer_z_max_m[layer])
        # Per aircraft: origin, its waypoints, destination.
        out = np.empty((total_w + 2 * rows.size, 3))
        base = offsets[:-1] + 2 * np.arange(rows.size)
        out[base] = o
        out[base + count + 1] = d
        out[np.repeat(base + 1, count) + j] = xyz
        bounds = (base.tolist(), (base + count + 2).tolist())
        region_bounds = offsets.tolist()
        for k, row in enumerate(rows.tolist()):
            paths[int(ids[row])] = PlannedPath(
                out[bounds[0][k]:bounds[1][k]],
                wp_regions[region_bounds[k]:region_bounds[k + 1]])
        self._complete_tube_moves(ids, origins, table['tube_origin'], paths)

    def _complete_tube_moves(self, ids: np.ndarray, origins: np.ndarray, tube_origin: np.ndarray,
                             paths: dict[int, PlannedPath]) -> None:
        """Aircraft planned from inside a tube first finish the vertical move (see above)."""
        for row in np.flatnonzero(tube_origin >= 0):
            path = paths.get(int(ids[row]))
            if path is None:
                continue
            end = int(tube_origin[row])
            layer = self.airspace.region_layer[end]
            point = origins[row].copy()
            point[2] = np.clip(point[2], self.airspace.layer_z_min_m[layer],
                               self.airspace.layer_z_max_m[layer])
            paths[int(ids[row])] = PlannedPath(
                np.insert(path.waypoints, 1, point, axis=0),
                np.insert(path.region_ids, 0, end))

    def _cost(self, table: dict[str, Any], choice: np.ndarray) -> float:
        n = table['rows'].size
        if n == 0:
            return 0.0
        regions = table['cand_regions'][np.arange(n), choice]
        dist = table['cand_dist'][np.arange(n), choice]
        return joint_cost(self.airspace, regions, dist)

    def _choose(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                table: dict[str, Any], stats: dict[str, Any]) -> np.ndarray:
        raise NotImplementedError

    supports_background = False

    def warm_up(self) -> None:
        """Plan one tiny case, so that the numba kernels are loaded (from numba's disk cache)
        before the first real plan; the candidate cache is left as it was.
        """
        centres = self.airspace.centres
        saved = self.cache.store, self.cache.hits, self.cache.misses
        self.plan(np.array([0]), centres[:1], centres[-1:])
        if self.supports_background:
            self.plan(np.array([0]), centres[:1], centres[-1:],
                      background=(np.zeros((1, self.airspace.n_regions), dtype=np.int64),
                                  np.zeros((1, self.airspace.n_regions))))
        self.cache.store, self.cache.hits, self.cache.misses = saved

    def prefetch(self, origins: npt.ArrayLike, destinations: npt.ArrayLike,
                 release_earlier: bool = False) -> int:
        """Compute now the candidate paths that a later plan from ``origins`` would look up
        (the periodic replan's pairs, from guessed positions), so that it finds them cached.
        The plans' results do not depend on it: a pair's candidates are the same whenever they
        are computed.

        Args:
            origins, destinations: (P, 3) guessed origins and their destinations [m]; points
                that could not be planned (outside the airspace, closed) are skipped.
            release_earlier: a new round of guesses: the earlier ones may be pruned from the
                cache (``CandidateCache.prefetch``).

        Returns:
            How many OD pairs were computed.
        """
        o = np.asarray(origins, dtype=float).reshape(-1, 3)
        d = np.asarray(destinations, dtype=float).reshape(-1, 3)
        if o.shape != d.shape:
            raise ValueError(f'prefetch: origins {o.shape} and destinations {d.shape} differ')
        ok, regions, subcells = self._locate(np.arange(o.shape[0]), o, d, {})
        rows = np.flatnonzero(ok)
        graph = self.cache.graph
        origin_nodes = graph.node_of(regions['origin'][rows], subcells['origin'][rows])
        destination_nodes = graph.node_of(regions['destination'][rows],
                                          subcells['destination'][rows])
        return self.cache.prefetch(origin_nodes, destination_nodes,
                                   release_earlier=release_earlier)

    def use_airspace(self, airspace: Airspace) -> None:
        """Plan on another Airspace of the same geometry from now on (e.g. a ``snapshot()`` of
        the live one, so that a plan running in a worker thread sees one consistent status).
        """
        if airspace.n_regions != self.airspace.n_regions:
            raise ValueError('use_airspace: the airspace must have the same regions')
        self.airspace = airspace
        self.cache.airspace = airspace

    def plan(self, aircraft_ids: npt.ArrayLike, origins: npt.ArrayLike,
             destinations: npt.ArrayLike, time_s: float = 0.0,
             background: tuple[np.ndarray, np.ndarray] | None = None) -> PlanResult:
        """Plan every aircraft from its origin (current position) to its destination.

        Args:
            aircraft_ids: (N,) integer ids.
            origins: (N, 3) origins or current positions [m].
            destinations: (N, 3) destinations [m].
            time_s: plan time [s] (informational; the airspace status is the current one).
            background: None, or (counts (M, R), sums (M, R) [m]): Alg. 3's cell state of the
                aircraft that keep their paths (``cost.cell_state``; 'fast' only); the N
                aircraft are then added to them in Alg. 4's order (incremental replanning), and
                cost_s is the J of both together.

        Returns:
            PlanResult. Raises ValueError only for malformed arrays (shapes, dtypes).
        """
        started = time.perf_counter()
        started_cpu = time.process_time()
        ids, o, d = _check_arrays(aircraft_ids, origins, destinations)
        if background is not None and not self.supports_background:
            raise ValueError(f'planner {self.name!r} does not plan against a background')
        failures: dict[int, str] = {}
        paths: dict[int, PlannedPath] = {}
        hits0, misses0 = self.cache.hits, self.cache.misses
        table = self._candidate_table(ids, o, d, failures)
        stats = {'method': self.name, 'time_s': float(time_s)}
        if background is None:
            choice = self._choose(ids, o, d, table, stats)
        else:
            choice = self._choose_against(ids, o, d, table, stats, background)
        self._build_paths(ids, o, d, table, choice, paths)
        stats['cache_hits'] = self.cache.hits - hits0
        stats['cache_misses'] = self.cache.misses - misses0
        # CPU of the whole process (the candidate threads included) while planning [ms]
        stats['plan_cpu_ms'] = (time.process_time() - started_cpu) * 1e3
        joint = stats.pop('joint_cost_s', None)
        cost = self._cost(table, choice) if joint is None else float(joint)  # type: ignore[arg-type]
        n = table['rows'].size
        return PlanResult(paths=paths, failures=failures, cost_s=float(cost),
                          plan_ms=(time.perf_counter() - started) * 1e3, stats=stats,
                          planned_ids=ids[table['rows']],
                          pass_by_regions=table['cand_regions'][np.arange(n), choice],
                          pass_by_dist_m=table['cand_dist'][np.arange(n), choice])

    def _choose_against(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                        table: dict[str, Any], stats: dict[str, Any],
                        background: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        raise NotImplementedError


class FastPlanner(_BasePlanner):
    """'fast': Alg. 1 + Alg. 3 + Alg. 4 (the paper's fast approximation methods).

    Args:
        improvement_passes: best-response sweeps after Alg. 4 (search.improve_choice); 0, the
            default, is the paper's method.
    """

    name = 'fast'

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_closed_origin: bool = False, improvement_passes: int = 0,
                 tube_foot_waypoints: bool = False):
        super().__init__(airspace, max_candidates, allow_closed_origin, tube_foot_waypoints)
        if int(improvement_passes) < 0:
            raise ValueError(f'improvement_passes must be >= 0, got {improvement_passes!r}')
        self.improvement_passes = int(improvement_passes)

    supports_background = True

    def _order(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
               table: dict[str, Any]) -> np.ndarray:
        rows = table['rows']
        return priority_order(origins[rows], destinations[rows], ids[rows])

    def _choose_against(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                        table: dict[str, Any], stats: dict[str, Any],
                        background: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Alg. 4 for the new aircraft, the background's cells fixed (incremental)."""
        airspace = self.airspace
        n_regions = airspace.n_regions
        bg_counts = np.asarray(background[0], dtype=np.int64)
        bg_sums = np.asarray(background[1], dtype=float)
        if bg_counts.ndim != 2 or bg_counts.shape != bg_sums.shape \
                or bg_counts.shape[1] != n_regions:
            raise ValueError(f'background: counts and sums must be matching (M, {n_regions}) '
                             f'arrays, got {bg_counts.shape} and {bg_sums.shape}')
        m = max(bg_counts.shape[0], table['cand_regions'].shape[2], 1)
        counts = np.zeros((m, n_regions), dtype=np.int64)
        sums = np.zeros((m, n_regions))
        counts[:bg_counts.shape[0]] = bg_counts
        sums[:bg_sums.shape[0]] = bg_sums
        ncr = airspace.critical_accumulation.copy()
        vmax = airspace.max_speed_mps
        if table['rows'].size == 0:
            choice = np.zeros(0, dtype=np.int64)
        else:
            order = self._order(ids, origins, destinations, table)
            # counts and sums become those of the background and the added aircraft
            choice, _ = greedy_search_from(order, table['cand_regions'], table['cand_dist'],
                                           table['n_cand'], ncr, vmax, counts, sums)
        used = counts > 0
        region = np.broadcast_to(np.arange(n_regions), counts.shape)[used]
        stats['joint_cost_s'] = float(np.sum(
            sums[used] * inverse_sigmoid_speed(counts[used], ncr[region], vmax[region])))
        return choice

    def _choose(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                table: dict[str, Any], stats: dict[str, Any]) -> np.ndarray:
        if table['rows'].size == 0:
            return np.zeros(0, dtype=np.int64)
        order = self._order(ids, origins, destinations, table)
        ncr = self.airspace.critical_accumulation.copy()
        choice, _ = greedy_search(order, table['cand_regions'], table['cand_dist'],
                                  table['n_cand'], ncr, self.airspace.max_speed_mps)
        if self.improvement_passes:
            choice, _, changed = improve_choice(order, choice, table['cand_regions'],
                                                table['cand_dist'], table['n_cand'], ncr,
                                                self.airspace.max_speed_mps,
                                                self.improvement_passes)
            stats['improved_assignments'] = int(changed)
        return choice


class ExhaustivePlanner(FastPlanner):
    """'exhaustive': exact minimum of the Alg. 3 cost (branch and bound from Alg. 4's result).

    Args:
        max_nodes: branch budget; when it runs out the best solution found is returned and
            stats['complete'] is False.
        prune: False enumerates the whole joint space (for measuring the plain exhaustive
            search; exponential).
    """

    name = 'exhaustive'
    supports_background = False

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_closed_origin: bool = False, max_nodes: int = 200_000_000,
                 prune: bool = True, tube_foot_waypoints: bool = False):
        super().__init__(airspace, max_candidates, allow_closed_origin,
                         tube_foot_waypoints=tube_foot_waypoints)
        self.max_nodes = int(max_nodes)
        self.prune = bool(prune)

    def _choose(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                table: dict[str, Any], stats: dict[str, Any]) -> np.ndarray:
        if table['rows'].size == 0:
            stats.update(complete=True, nodes=0)
            return np.zeros(0, dtype=np.int64)
        order = self._order(ids, origins, destinations, table)
        ncr = self.airspace.critical_accumulation.copy()
        vmax = self.airspace.max_speed_mps
        greedy, greedy_cost = greedy_search(order, table['cand_regions'], table['cand_dist'],
                                            table['n_cand'], ncr, vmax)
        choice, _, nodes, complete = branch_and_bound(
            order, table['cand_regions'], table['cand_dist'], table['n_cand'], ncr, vmax,
            greedy, greedy_cost, self.max_nodes, self.prune)
        stats.update(complete=bool(complete), nodes=int(nodes),
                     joint_space=float(np.prod(table['n_cand'].astype(float))))
        return choice


class PredictivePlanner(FastPlanner):
    """'predictive': Alg. 4's prioritised search with the Alg. 2 prediction as the cost.

    Args:
        time_step_s, horizon_s: of the prediction (Alg. 2).
    """

    name = 'predictive'
    supports_background = False

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_closed_origin: bool = False, time_step_s: float = 1.0,
                 horizon_s: float = 3600.0, tube_foot_waypoints: bool = False):
        super().__init__(airspace, max_candidates, allow_closed_origin,
                         tube_foot_waypoints=tube_foot_waypoints)
        self.time_step_s = float(time_step_s)
        self.horizon_s = float(horizon_s)

    def _choose(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                table: dict[str, Any], stats: dict[str, Any]) -> np.ndarray:
        rows = table['rows']
        choice = np.zeros(rows.size, dtype=np.int64)
        if rows.size == 0:
            return choice
        order = self._order(ids, origins, destinations, table)
        chosen: dict[int, np.ndarray] = {}
        best_cost = 0.0
        for i in order:
            cands = self._candidates_of(table, i)
            row = rows[i]
            best_k, best_cost = 0, np.inf
            for k, cand in enumerate(cands):
                wps = self._waypoints(origins[row][None], destinations[row][None],
                                      cand.waypoints, cand.waypoint_regions)[0]
                trial = list(chosen.values()) + [wps]
                cost = predict_trajectories(self.airspace, trial, self.time_step_s,
                                            self.horizon_s).total_cost_s
                if cost < best_cost:
                    best_k, best_cost = k, cost
            choice[i] = best_k
            chosen[i] = self._waypoints(origins[row][None], destinations[row][None],
                                        cands[best_k].waypoints,
                                        cands[best_k].waypoint_regions)[0]
        stats['predicted_cost_s'] = float(best_cost)
        return choice


class PredictiveExhaustivePlanner(FastPlanner):
    """'exhaustive_predictive': the exact minimum of eq. 1 with the travel times of the 4D
    prediction (Alg. 2), the objective the paper's exhaustive search optimises (sec. 3.2.4).

    Branch and bound over the joint decision, aircraft in Alg. 4's order, each aircraft's
    candidates shortest first. Every leaf is one prediction (Alg. 2) of the whole joint path.
    The bound is free flow: in Alg. 2 an aircraft never flies faster than V_max / (1 +
    exp(-N_cr)) (eq. 3 with N >= 0), so its travel time is at least its path length over that
    speed, whatever the others do; a subtree is cut when the assigned aircraft's bounds plus
    the others' smallest bounds already reach the best cost found. The search starts from the
    better of Alg. 4's choice and the exact Alg. 3 choice (both scored by Alg. 2), so it only
    improves on them. The result is exact when ``stats['complete']``; a budget of
    ``max_evaluations`` predictions ends it early otherwise (the best found is returned).

    Args:
        time_step_s, horizon_s: of the prediction (Alg. 2).
        max_evaluations: prediction budget.
    """

    name = 'exhaustive_predictive'
    supports_background = False

    def __init__(self, airspace: Airspace, max_candidates: int = MAX_CANDIDATES,
                 allow_closed_origin: bool = False, time_step_s: float = 1.0,
                 horizon_s: float = 3600.0, max_evaluations: int = 5_000,
                 tube_foot_waypoints: bool = False):
        super().__init__(airspace, max_candidates, allow_closed_origin,
                         tube_foot_waypoints=tube_foot_waypoints)
        self.time_step_s = float(time_step_s)
        self.horizon_s = float(horizon_s)
        self.max_evaluations = int(max_evaluations)

    def _predicted_cost(self, waypoint_lists: Sequence[np.ndarray]) -> float:
        return predict_trajectories(self.airspace, waypoint_lists, self.time_step_s,
                                    self.horizon_s).total_cost_s

    def _choose(self, ids: np.ndarray, origins: np.ndarray, destinations: np.ndarray,
                table: dict[str, Any], stats: dict[str, Any]) -> np.ndarray:
        rows = table['rows']
        n = rows.size
        if n == 0:
            stats.update(complete=True, evaluations=0, predicted_cost_s=0.0)
            return np.zeros(0, dtype=np.int64)
        order = self._order(ids, origins, destinations, table)
        airspace = self.airspace
        v_bound = float(np.max(airspace.max_speed_mps
                               / (1.0 + np.exp(-airspace.critical_accumulation))))
        # Every candidate's waypoints and free-flow bound.
        wps, bound = [], []
        for i in range(n):
            row = rows[i]
            lists = [self._waypoints(origins[row][None], destinations[row][None],
                                     cand.waypoints, cand.waypoint_regions)[0]
                     for cand in self._candidates_of(table, i)]
            wps.append(lists)
            bound.append(np.array([np.linalg.norm(np.diff(w, axis=0), axis=1).sum()
                                   for w in lists]) / v_bound)
        # Incumbents: Alg. 4 and the exact Alg. 3 choice, scored by Alg. 2.
        ncr = airspace.critical_accumulation.copy()
        vmax = airspace.max_speed_mps
        greedy, greedy_cost = greedy_search(order, table['cand_regions'], table['cand_dist'],
                                            table['n_cand'], ncr, vmax)
        alg3, _, _, _ = branch_and_bound(order, table['cand_regions'], table['cand_dist'],
                                         table['n_cand'], ncr, vmax, greedy, greedy_cost,
                                         200_000_000, True)
        best_choice, best = None, np.inf
        evaluations = 0
        for start in (greedy, alg3):
            cost = self._predicted_cost([wps[i][start[i]] for i in range(n)])
            evaluations += 1
            if cost < best:
                best_choice, best = start.copy(), cost
        ranked = [np.argsort(bound[i], kind='stable') for i in order]
        rest = np.concatenate([np.cumsum([bound[i].min() for i in order][::-1])[::-1], [0.0]])
        choice = np.zeros(n, dtype=np.int64)
        complete = True

        def search(depth: int, partial: float) -> None:
            nonlocal best, best_choice, evaluations, complete
            if depth == n:                  # a leaf: one prediction of the joint path
                if evaluations >= self.max_evaluations:
                    complete = False
                    return
                cost = self._predicted_cost([wps[i][choice[i]] for i in range(n)])
                evaluations += 1
                if cost < best - 1e-9:
                    best_choice, best = choice.copy(), cost
                return
            aircraft = order[depth]
            for k in ranked[depth]:
                below = partial + bound[aircraft][k]
                if below + rest[depth + 1] >= best - 1e-9 or not complete:
                    break                   # shortest first: the later candidates are cut too
                choice[aircraft] = k
                search(depth + 1, below)

        search(0, 0.0)
        stats.update(complete=bool(complete), evaluations=int(evaluations),
                     predicted_cost_s=float(best),
                     joint_space=float(np.prod(table['n_cand'].astype(float))))
        # not None: the first incumbent scores a finite predicted cost (< inf) and is taken
        return cast(np.ndarray, best_choice)


class DirectPlanner(_BasePlanner):
    """'direct': the baseline without guidance, origin -> destination with no waypoint.

    Closures are ignored (no guidance), but points outside the airspace are still failures.
    cost_s is the Alg. 3 cost of the regions the straight lines cross (sampled every R / 8),
    comparable with the guided planners' cost.
    """

    name = 'direct'

    def prefetch(self, origins: npt.ArrayLike, destinations: npt.ArrayLike,
                 release_earlier: bool = False) -> int:
        """Nothing to compute ahead: 'direct' uses no candidate paths."""
        return 0

    def plan(self, aircraft_ids: npt.ArrayLike, origins: npt.ArrayLike,
             destinations: npt.ArrayLike, time_s: float = 0.0,
             background: tuple[np.ndarray, np.ndarray] | None = None) -> PlanResult:
        started = time.perf_counter()
        if background is not None:
            raise ValueError("planner 'direct' does not plan against a background")
        ids, o, d = _check_arrays(aircraft_ids, origins, destinations)
        failures: dict[int, str] = {}
        paths: dict[int, PlannedPath] = {}
        ok, regions, _ = self._locate(ids, o, d, failures, check_closures=False)
        rows = np.flatnonzero(ok)
        for row in rows:
            paths[int(ids[row])] = PlannedPath(np.stack([o[row], d[row]]),
                                               np.zeros(0, dtype=np.int64))
        cost = self._straight_cost(o[rows], d[rows], regions['origin'][rows],
                                   regions['destination'][rows])
        return PlanResult(paths=paths, failures=failures, cost_s=cost,
                          plan_ms=(time.perf_counter() - started) * 1e3,
                          stats={'method': self.name, 'time_s': float(time_s)})

    def _straight_cost(self, o: np.ndarray, d: np.ndarray, r_o: np.ndarray, r_d: np.ndarray
                       ) -> float:
        if o.shape[0] == 0:
            return 0.0
        step = self.airspace.region_radius_m / 8.0
        length = np.linalg.norm(d - o, axis=1)
        n_samples = int(np.ceil(length.max() / step)) + 1
        t = (np.arange(n_samples) + 0.5) / n_samples
        pts = o[:, None, :] + t[None, :, None] * (d - o)[:, None, :]
        reg = self.airspace.region_of(pts.reshape(-1, 3)).reshape(o.shape[0], n_samples)
        rows_r, rows_d = [], []
        for i in range(o.shape[0]):
            seq: list[int] = []
            cnt: list[int] = []
            for r in reg[i]:
                if seq and seq[-1] == r:
                    cnt[-1] += 1
                else:
                    seq.append(int(r))
                    cnt.append(1)
            dist = [c * length[i] / n_samples for c in cnt]
            if seq and seq[0] == r_o[i]:
                seq, dist = seq[1:], dist[1:]
            if seq and seq[-1] == r_d[i]:
                seq, dist = seq[:-1], dist[:-1]
            keep = [k for k, r in enumerate(seq) if r >= 0]
            rows_r.append([seq[k] for k in keep])
            rows_d.append([dist[k] for k in keep])
        region_matrix, dist_matrix = pass_by_matrix(rows_r, rows_d)
        return joint_cost(self.airspace, region_matrix, dist_matrix)


_METHODS = {'direct': DirectPlanner, 'fast': FastPlanner, 'exhaustive': ExhaustivePlanner,
            'predictive': PredictivePlanner,
            'exhaustive_predictive': PredictiveExhaustivePlanner}
PLANNER_METHODS = tuple(_METHODS)       # the names make_planner knows


def make_planner(method: str, airspace: Airspace, **params: Any) -> Planner:
    """Planner by name.

    Args:
        method: 'direct', 'fast', 'exhaustive', 'predictive' or 'exhaustive_predictive'.
        airspace: the airspace (its status is read at every plan call).
        **params: max_candidates (6), allow_closed_origin (False: an origin in a closed cell is
            a failure; True: the aircraft is routed out of it), tube_foot_waypoints (False:
            eq. 2's waypoints; True: a tube at the origin or destination region also gets the
            foot's centroid, candidate_paths.py); 'exhaustive': max_nodes, prune;
            'predictive': time_step_s, horizon_s; 'exhaustive_predictive': time_step_s,
            horizon_s, max_evaluations. 'direct' takes none.

    Raises:
        ValueError naming the known methods, or the unknown parameter.
    """
    if method not in _METHODS:
        raise ValueError(f'unknown planner method {method!r}; known: {", ".join(_METHODS)}')
    cls = _METHODS[method]
    try:
        if cls is DirectPlanner:
            if params:
                raise TypeError(f'unexpected parameter(s) {sorted(params)}')
            return cls(airspace)
        return cls(airspace, **params)
    except TypeError as error:
        raise ValueError(f'planner {method!r}: {error}') from None
