"""ORCA collision avoidance in 2D and 3D (van den Berg et al. 2011), for one agent or a fleet.

Optimal Reciprocal Collision Avoidance: every neighbour within the detection radius adds one
half-plane (half-space in 3D) of velocities that keep the pair apart for the time horizon,
each aircraft taking half of the needed change; the command is the velocity closest to the
preferred one inside all of them and the speed circle (sphere). When no velocity satisfies them
all, the command minimises the largest penetration. In 3D an altitude band adds hard bounds on
v_z; a geofence (closed airspace) adds hard horizontal half-planes n . v_xy <= offset. The
numerics live in the numba kernels of ``orca_kernels`` / ``orca_lp``; both call shapes
here run the same kernel, so they agree exactly. Algorithm, choices and measurements:
docs/orca.md. No rclpy here: numpy in, numpy out, SI units, ENU frame ``airspace``.
"""

from dataclasses import dataclass
import math
import os
from typing import Any, cast, TYPE_CHECKING

import numba
import numpy as np

from uam_avoidance import orca_kernels

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from collections.abc import Callable, Sequence

    import numpy.typing as npt

__all__ = ['OrcaParams', 'OrcaBatchResult', 'orca_velocity', 'orca_batch', 'integrate_rvo2']


@dataclass(frozen=True)
class OrcaParams:
    """ORCA parameters of an agent (SI units). Validates itself: ValueError naming the field.

    Attributes:
        safety_radius_m: r_s [m]; a loss of separation is a centre distance below 2 r_s.
        detection_radius_m: r_d [m]; neighbours further away (centre distance) are not seen.
        max_speed_mps: speed bound v_max [m/s] (circle in 2D, sphere in 3D).
        time_horizon_s: tau [s] of the truncated velocity obstacle. 5 s, chosen by the sweep
            (1, 2, 3, 5, 10 s) in docs/orca.md: fewer losses of separation than 1-3 s at
            N = 1000 with the same steps to completion; 10 s cuts them further but completes
            the circle more slowly.
        max_neighbors: at most this many nearest neighbours are used (ties by id).
        time_step_s: control period [s]; resolves pairs that already overlap within one step,
            and scales the altitude band into v_z bounds.

    Extensions beyond the reference (RVO2 / RVO2-3D), each switched by its own field;
    ``OrcaParams.rvo2_reference()`` switches them all off:

        symmetry_breaking_rad: when the agent has neighbours, its preferred velocity is
            rotated about the vertical by a fixed angle in [-this, this) drawn from its id
            (golden-ratio sequence; deterministic, order-independent). Exactly symmetric
            scenes (rings) are equilibria of plain ORCA that deadlock for ever; this breaks
            them (docs/orca.md). 0 = plain ORCA, where mirrored scenes give exactly mirrored
            commands; otherwise commands move by at most about angle * |v_pref|.
        goal_tie_break: when the program is infeasible, the reference's fallback (minimal
            maximal penetration) ignores the preferred velocity. With this on, the fallback's
            ties are broken towards it: among the velocities whose maximal penetration does
            not exceed the fallback's (+1e-10 m/s), the closest to the preferred one. Off by
            default: in docs/orca.md it is worse on most figures of the circle and crossing
            benchmarks (on all in 3D), and in the reference's dynamics it more than doubled
            the path flown in dense crossing flows.
        altitude_band: 3D: enforce the ``z_band(s)`` given to the calls as hard bounds on
            v_z (False: ignore them, as the reference has no band).
        geofence: enforce the ``fences`` given to the calls as hard half-planes (False:
            ignore them).
    """

    safety_radius_m: float = 50.0
    detection_radius_m: float = 200.0
    max_speed_mps: float = 20.0
    time_horizon_s: float = 5.0
    max_neighbors: int = 32
    time_step_s: float = 1.0
    symmetry_breaking_rad: float = 0.05
    goal_tie_break: bool = False
    altitude_band: bool = True
    geofence: bool = True

    @classmethod
    def rvo2_reference(cls, **overrides: Any) -> 'OrcaParams':
        """The reference's algorithm (RVO2 v2.0.3 / RVO2-3D v1.1.0): every extension off.

        Pair with :func:`integrate_rvo2` (p <- p + v dt with v = the command) to compare
        with the reference like for like (docs/orca.md). ``overrides`` set other fields.
        """
        fields: dict[str, Any] = {'symmetry_breaking_rad': 0.0, 'goal_tie_break': False,
                                  'altitude_band': False, 'geofence': False}
        fields.update(overrides)
        return cls(**fields)

    def __post_init__(self) -> None:
        def need(name: str, ok: 'Callable[[Any], bool | np.bool_]', what: str) -> None:
            value = getattr(self, name)
            if not ok(value):
                raise ValueError(f'OrcaParams.{name}: expected {what}, got {value!r}')

        def finite(x: object) -> bool:
            return isinstance(x, (int, float, np.floating, np.integer)) and math.isfinite(x)

        need('safety_radius_m', lambda x: finite(x) and x >= 0, 'a finite radius >= 0 [m]')
        need('detection_radius_m', lambda x: finite(x) and x > 0, 'a finite radius > 0 [m]')
        need('max_speed_mps', lambda x: finite(x) and x > 0, 'a finite speed > 0 [m/s]')
        need('time_horizon_s', lambda x: finite(x) and x > 0, 'a finite time > 0 [s]')
        need('time_step_s', lambda x: finite(x) and x > 0, 'a finite time > 0 [s]')
        need('max_neighbors',
             lambda x: isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= 0,
             'an integer >= 0')
        need('symmetry_breaking_rad', lambda x: finite(x) and 0 <= x <= math.pi / 4,
             'a finite angle in [0, pi/4] [rad]')
        for name in ('goal_tie_break', 'altitude_band', 'geofence'):
            need(name, lambda x: isinstance(x, (bool, np.bool_)), 'True or False')


@dataclass
class OrcaBatchResult:
    """Result of :func:`orca_batch`.

    Attributes:
        velocities: (M, 3) velocity commands for the agents asked for [m/s]; zero rows for
            excluded agents.
        feasible: (M,) bool, False where the linear program was infeasible and the fallback
            (minimal maximal penetration) was used; False for excluded agents too.
        excluded: aircraft id -> reason, for agents that got no command.
        n_neighbours: (M,) number of neighbours each agent used.
        fence_dropped: (M,) bool, True where the agent's geofence half-planes together with
            the speed bound (and band) left no velocity, so they were dropped for this call
            (the band is kept); the caller should report these.
    """

    velocities: np.ndarray
    feasible: np.ndarray
    excluded: dict
    n_neighbours: np.ndarray | None = None
    fence_dropped: np.ndarray | None = None


# Fewer agents than this per thread run on fewer threads: a parallel launch costs tens of us.
MIN_AGENTS_PER_THREAD = 64
# A geofence normal may deviate this much from unit length (it is then renormalised).
FENCE_NORMAL_TOL = 1e-6
_NO_FENCE = np.zeros((1, 0, 3))


def _fence_rows_ok(rows: np.ndarray) -> np.ndarray:
    """(..., K, 3) fence rows -> (...,) bool: every row unused (all NaN) or a finite unit
    normal with a finite offset.
    """
    unused = np.isnan(rows).all(axis=-1)
    finite = np.isfinite(rows).all(axis=-1)
    norm = np.sqrt(rows[..., 0] ** 2 + rows[..., 1] ** 2)
    unit = np.abs(norm - 1.0) <= FENCE_NORMAL_TOL
    return (unused | (finite & unit)).all(axis=-1)


def _normalised_fences(rows: np.ndarray) -> np.ndarray:
    """Copy with the normals scaled to exactly unit length and unused rows all NaN."""
    out = np.array(rows, dtype=np.float64)
    norm = np.sqrt(out[..., 0] ** 2 + out[..., 1] ** 2)
    unused = ~np.isfinite(out).all(axis=-1)
    with np.errstate(invalid='ignore', divide='ignore'):
        out[..., 0] /= norm
        out[..., 1] /= norm
    out[unused] = np.nan
    return np.ascontiguousarray(out)


def _vector(value: 'npt.ArrayLike', name: str, who: str, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (2,) and dim == 2:
        arr = np.array([arr[0], arr[1], 0.0])
    if arr.shape != (3,):
        raise ValueError(f'{who}: {name} must have 3 components (x, y, z), got shape '
                         f'{arr.shape}')
    if not np.isfinite(arr).all():
        raise ValueError(f'{who}: {name} is not finite: {arr.tolist()}')
    return arr


def _check_dim(dim: int) -> None:
    if dim not in (2, 3):
        raise ValueError(f'dim: expected 2 or 3, got {dim!r}')


def _band(z_band: 'Sequence[float] | np.ndarray', who: str) -> tuple[float, float]:
    lo, hi = (float(z) for z in z_band)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f'{who}: z_band must be finite (z_min, z_max) with z_min <= z_max [m], '
                         f'got {tuple(z_band)!r}')
    return lo, hi


def orca_velocity(aircraft_id: int, position: 'npt.ArrayLike', velocity: 'npt.ArrayLike',
                  preferred_velocity: 'npt.ArrayLike', neighbour_ids: 'npt.ArrayLike',
                  neighbour_positions: 'npt.ArrayLike', neighbour_velocities: 'npt.ArrayLike',
                  params: OrcaParams, dim: int = 2,
                  z_band: 'Sequence[float] | np.ndarray | None' = None,
                  fences: 'npt.ArrayLike | None' = None) -> np.ndarray:
    """Velocity command of one aircraft from its own state and the neighbour states it received.

    Args:
        aircraft_id: the aircraft's id (int).
        position: (3,) position [m] (ENU); (2,) accepted when dim == 2.
        velocity: (3,) current velocity [m/s].
        preferred_velocity: (3,) velocity it would fly without traffic [m/s].
        neighbour_ids: (K,) ids of the aircraft whose states it received.
        neighbour_positions: (K, 3) their positions [m].
        neighbour_velocities: (K, 3) their velocities [m/s].
        params: OrcaParams.
        dim: 2 (the x, y plane; distances horizontal; commands v_z = 0) or 3.
        z_band: (z_min, z_max) [m], 3D only: the aircraft's altitude band, enforced as hard
            bounds (z_min - z)/dt <= v_z <= (z_max - z)/dt. Ignored in 2D.
        fences: (K, 3) geofence rows (n_x, n_y, offset) or None: each row is the HARD
            half-plane n_x v_x + n_y v_y <= offset [m/s] (n a horizontal unit normal, within
            1e-6, renormalised); a row of NaN is unused. Hard like the band: placed first,
            never relaxed by the fallback. If they leave no velocity within the speed bound
            (and band), they are dropped for this call (see _orca_velocity). None, K = 0 or
            all rows NaN give exactly the result without fences.

    Returns:
        (3,) velocity command [m/s]. Only neighbours within detection_radius_m are used, the
        nearest max_neighbors first (ties by id).

    Raises:
        ValueError naming the aircraft: non-finite state, a neighbour with the aircraft's own
        id, duplicate or non-finite neighbours, mismatched shapes, a bad fence row.
    """
    return _orca_velocity(aircraft_id, position, velocity, preferred_velocity, neighbour_ids,
                          neighbour_positions, neighbour_velocities, params, dim, z_band,
                          fences)[0]


def _orca_velocity(aircraft_id: int, position: 'npt.ArrayLike', velocity: 'npt.ArrayLike',
                   preferred_velocity: 'npt.ArrayLike', neighbour_ids: 'npt.ArrayLike',
                   neighbour_positions: 'npt.ArrayLike', neighbour_velocities: 'npt.ArrayLike',
                   params: OrcaParams, dim: int = 2,
                   z_band: 'Sequence[float] | np.ndarray | None' = None,
                   fences: 'npt.ArrayLike | None' = None) -> tuple[np.ndarray, bool, bool]:
    """As orca_velocity, returning (command (3,), feasible, fence_dropped)."""
    _check_dim(dim)
    if not isinstance(params, OrcaParams):
        raise TypeError(f'params: expected OrcaParams, got {type(params).__name__}')
    who = f'aircraft {aircraft_id}'
    p = _vector(position, 'position', who, dim)
    v = _vector(velocity, 'velocity', who, dim)
    pref = _vector(preferred_velocity, 'preferred_velocity', who, dim)
    nb_ids = np.asarray(neighbour_ids, dtype=np.int64).reshape(-1)
    k = nb_ids.shape[0]
    nb_pos = np.asarray(neighbour_positions, dtype=np.float64).reshape(-1, 3) if k else \
        np.zeros((0, 3))
    nb_vel = np.asarray(neighbour_velocities, dtype=np.float64).reshape(-1, 3) if k else \
        np.zeros((0, 3))
    if nb_pos.shape != (k, 3) or nb_vel.shape != (k, 3):
        raise ValueError(f'{who}: {k} neighbour ids but neighbour positions/velocities of shape '
                         f'{np.shape(neighbour_positions)} / {np.shape(neighbour_velocities)}; '
                         f'expected ({k}, 3)')
    if np.any(nb_ids == aircraft_id):
        raise ValueError(f'{who}: its own id is among its neighbour ids')
    if k and np.unique(nb_ids).shape[0] != k:
        ids, counts = np.unique(nb_ids, return_counts=True)
        raise ValueError(f'{who}: duplicate neighbour ids {ids[counts > 1].tolist()}')
    bad = ~(np.isfinite(nb_pos).all(axis=1) & np.isfinite(nb_vel).all(axis=1))
    if bad.any():
        raise ValueError(f'{who}: non-finite state of neighbour(s) {nb_ids[bad].tolist()}')
    has_band = dim == 3 and z_band is not None and params.altitude_band
    # has_band implies z_band is not None
    z_lo, z_hi = _band(cast('Sequence[float] | np.ndarray', z_band), who) if has_band else \
        (0.0, 0.0)
    fence = _NO_FENCE[0]
    if fences is not None and params.geofence:
        rows = np.asarray(fences, dtype=np.float64)
        if rows.size == 0:
            rows = rows.reshape(0, 3)
        if rows.ndim != 2 or rows.shape[1] != 3:
            raise ValueError(f'{who}: fences must have shape (K, 3) rows (n_x, n_y, offset), '
                             f'got {rows.shape}')
        if not _fence_rows_ok(rows[None])[0]:
            raise ValueError(f'{who}: fences rows must be all NaN (unused) or a finite unit '
                             f'normal (n_x, n_y) and a finite offset [m/s], got '
                             f'{rows.tolist()}')
        fence = _normalised_fences(rows)
    out, feasible, dropped = orca_kernels.solve_one(
        dim, int(aircraft_id), p, v, pref, nb_ids, np.ascontiguousarray(nb_pos),
        np.ascontiguousarray(nb_vel), float(params.safety_radius_m),
        float(params.detection_radius_m), float(params.max_speed_mps),
        float(params.time_horizon_s), float(params.time_step_s), int(params.max_neighbors),
        float(params.symmetry_breaking_rad), bool(params.goal_tie_break), has_band, z_lo, z_hi,
        fence)
    return out, bool(feasible), bool(dropped)


def orca_batch(ids: 'npt.ArrayLike', positions: 'npt.ArrayLike', velocities: 'npt.ArrayLike',
               preferred_velocities: 'npt.ArrayLike', params: OrcaParams, dim: int = 2,
               z_bands: 'npt.ArrayLike | None' = None,
               agent_index: 'npt.ArrayLike | None' = None,
               fences: 'npt.ArrayLike | None' = None, threads: int = 1) -> OrcaBatchResult:
    """Velocity commands for many agents at once; neighbours searched among all rows.

    Args:
        ids: (N,) aircraft ids.
        positions: (N, 3) [m]. velocities: (N, 3) [m/s]. preferred_velocities: (N, 3) [m/s].
        params: OrcaParams (shared by all agents).
        dim: 2 or 3 (see orca_velocity).
        z_bands: (N, 2) altitude bands (z_min, z_max) [m] or None; 3D only.
        agent_index: (M,) row indices to compute commands for (default: all rows).
        fences: (N, K, 3) geofence rows per agent or None: fences[i, k] = (n_x, n_y, offset)
            is the hard half-plane n . v_xy <= offset [m/s] of agent i (see orca_velocity);
            rows of NaN are unused (agents with fewer than K fences pad with NaN). Only the
            rows of the agents computed are read. None, K = 0 or all NaN give exactly the
            result without fences.
        threads: numba threads to spread the agents over (capped at numba's thread count and
            at one per MIN_AGENTS_PER_THREAD agents); 1 runs the single-threaded kernel. The
            result is the same for any value, bit for bit (each agent's command depends on
            its inputs only). Sets OMP_WAIT_POLICY=PASSIVE unless set (see docs/orca.md).

    Returns:
        OrcaBatchResult. Row r equals orca_velocity for agent agent_index[r] with the other valid
        rows as its neighbours. Rows with non-finite position/velocity are excluded and not
        seen by others; rows with a non-finite preferred velocity, bad band or bad fence row,
        and every row whose id appears more than once, are excluded but still seen as traffic.
    """
    _check_dim(dim)
    if not isinstance(params, OrcaParams):
        raise TypeError(f'params: expected OrcaParams, got {type(params).__name__}')
    if not isinstance(threads, (int, np.integer)) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f'threads: expected an integer >= 1, got {threads!r}')
    ids = np.ascontiguousarray(ids, dtype=np.int64).reshape(-1)
    n = ids.shape[0]
    pos = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    vel = np.ascontiguousarray(velocities, dtype=np.float64).reshape(-1, 3)
    pref = np.ascontiguousarray(preferred_velocities, dtype=np.float64).reshape(-1, 3)
    for name, arr in (('positions', pos), ('velocities', vel), ('preferred_velocities', pref)):
        if arr.shape != (n, 3):
            raise ValueError(f'{name}: expected shape ({n}, 3) for {n} ids, got {arr.shape}')
    if agent_index is None:
        rows = np.arange(n, dtype=np.int64)
    else:
        rows = np.asarray(agent_index, dtype=np.int64).reshape(-1)
        if rows.size and (rows.min() < -n or rows.max() >= n):
            raise ValueError(f'agent_index: row indices must lie in [0, {n}), got '
                             f'{rows[(rows < -n) | (rows >= n)][:5].tolist()}')
        rows = np.where(rows < 0, rows + n, rows)
    has_band = dim == 3 and z_bands is not None and params.altitude_band
    if has_band:
        bands = np.ascontiguousarray(z_bands, dtype=np.float64).reshape(-1, 2)
        if bands.shape != (n, 2):
            raise ValueError(f'z_bands: expected shape ({n}, 2), got {bands.shape}')
    else:
        bands = np.zeros((0, 2))
    has_fences = fences is not None and np.size(fences) > 0 and params.geofence
    if has_fences:
        fence_rows = np.asarray(fences, dtype=np.float64)
        if fence_rows.ndim != 3 or fence_rows.shape[0] != n or fence_rows.shape[2] != 3:
            raise ValueError(f'fences: expected shape ({n}, K, 3) rows (n_x, n_y, offset), got '
                             f'{fence_rows.shape}')
        fence_ok = _fence_rows_ok(fence_rows)
        fence_rows = _normalised_fences(fence_rows)
    else:
        fence_rows = _NO_FENCE
    state_ok, row_ok_all = orca_kernels.check_rows(pos, vel, pref, has_band, bands)
    sorted_ids = np.sort(ids)
    repeated = sorted_ids[1:][sorted_ids[1:] == sorted_ids[:-1]]
    if repeated.size:
        row_ok_all &= ~np.isin(ids, repeated)
    if has_fences:
        row_ok_all &= fence_ok
    row_ok = row_ok_all[rows]
    excluded: dict[int, str] = {}
    if not row_ok.all():
        excluded = {int(ids[r]): _exclusion_reason(
            r, ids, pos, vel, pref, bands if has_band else None,
            fence_rows if has_fences else None, fence_ok if has_fences else None)
            for r in rows[~row_ok]}
    run_rows = np.ascontiguousarray(rows[row_ok])
    m = rows.shape[0]
    k = run_rows.shape[0]
    out = np.zeros((k, 3))
    feas = np.zeros(k, dtype=np.bool_)
    used = np.zeros(k, dtype=np.int64)
    dropped = np.zeros(k, dtype=np.bool_)
    if k:
        args = (dim, ids, pos, vel, pref, state_ok, run_rows, float(params.safety_radius_m),
                float(params.detection_radius_m), float(params.max_speed_mps),
                float(params.time_horizon_s), float(params.time_step_s),
                int(params.max_neighbors), float(params.symmetry_breaking_rad),
                bool(params.goal_tie_break), has_band, bands, has_fences, fence_rows, out, feas,
                used, dropped)
        # numba.config sets its NUMBA_* settings at run time (through globals()), so the
        # package's type information has no such attribute: ignored for that reason only
        n_threads = min(int(threads),
                        numba.config.NUMBA_NUM_THREADS,  # type: ignore[attr-defined]
                        k // MIN_AGENTS_PER_THREAD)
        if n_threads > 1:
            # OpenMP threads spinning between calls lose their core on a shared machine
            # (measured 4x slower than one thread under load); sleep instead unless told
            os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')
            before = numba.get_num_threads()
            if before != n_threads:
                numba.set_num_threads(n_threads)
            try:
                # a few chunks per thread even out agents of different cost
                orca_kernels.solve_batch_parallel(min(k, 4 * n_threads), *args)
            finally:
                if before != n_threads:
                    numba.set_num_threads(before)
        else:
            orca_kernels.solve_batch(*args)
    if k == m:
        return OrcaBatchResult(velocities=out, feasible=feas, excluded=excluded,
                               n_neighbours=used, fence_dropped=dropped)
    velocities = np.zeros((m, 3))
    feasible = np.zeros(m, dtype=bool)
    n_neighbours = np.zeros(m, dtype=np.int64)
    fence_dropped = np.zeros(m, dtype=bool)
    velocities[row_ok] = out
    feasible[row_ok] = feas
    n_neighbours[row_ok] = used
    fence_dropped[row_ok] = dropped
    return OrcaBatchResult(velocities=velocities, feasible=feasible, excluded=excluded,
                           n_neighbours=n_neighbours, fence_dropped=fence_dropped)


def _exclusion_reason(i: int, ids: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                      pref: np.ndarray, bands: np.ndarray | None, fence_rows: np.ndarray | None,
                      fence_ok: np.ndarray | None) -> str:
    """Why row i of orca_batch gets no command (the first problem found)."""
    if not (np.isfinite(pos[i]).all() and np.isfinite(vel[i]).all()):
        what = 'position' if not np.isfinite(pos[i]).all() else 'velocity'
        return f'aircraft {ids[i]}: non-finite {what}'
    if not np.isfinite(pref[i]).all():
        return f'aircraft {ids[i]}: non-finite preferred velocity'
    if bands is not None and not (np.isfinite(bands[i]).all() and bands[i, 0] <= bands[i, 1]):
        return (f'aircraft {ids[i]}: bad z_band {bands[i].tolist()} (expected finite '
                f'z_min <= z_max [m])')
    if fence_ok is not None and not fence_ok[i]:     # given only with fence_rows
        return (f'aircraft {ids[i]}: bad fence rows (expected all NaN or a finite unit normal '
                f'and offset) {cast(np.ndarray, fence_rows)[i].tolist()}')
    count = int((ids == ids[i]).sum())
    return (f'aircraft {ids[i]}: id appears {count} times in the batch (a neighbour with its '
            f'own id)')


def integrate_rvo2(positions: 'npt.ArrayLike', velocity_commands: 'npt.ArrayLike',
                   time_step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference's integration: the velocity becomes the command, p <- p + v dt.

    Args:
        positions: (N, 3) [m]. velocity_commands: (N, 3) [m/s]. time_step_s: dt [s].

    Returns:
        (positions after the step (N, 3) [m], velocities (N, 3) [m/s]), new arrays.
    """
    v = np.array(velocity_commands, dtype=np.float64)
    return np.asarray(positions, dtype=np.float64) + v * float(time_step_s), v
