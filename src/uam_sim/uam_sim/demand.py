"""Flight schedules from a scenario's demand: departure times, origins and destinations.

Departures of a stream:
- ``rate_per_s`` / ``profile``: a non-homogeneous Poisson process whose rate is the piecewise
  linear profile through the knots (t_s, rate_per_s) (zero outside the first and last knot),
  drawn by inverting the cumulative rate Lambda(t) at unit-exponential increments.
- ``count`` with ``departure_s``: that many departures uniform in the window (all at t0 when the
  window is one instant).

Places: an endpoint names region(s) or a point; a flight picks one region uniformly, then a point
uniform in a disc of ``spread_m`` around its centroid (resampled while outside the airspace); its
altitude is ``z_m`` if given, else uniform in the region's layer band (dim 3), else the layer's z.
Origins of flights departing within 2 * min_spawn_separation_m / v_max of each other are
resampled (up to 100 times) until they are at least min_spawn_separation_m apart, so that
simultaneous departures do not start inside each other's safety discs; destinations are
resampled until at least ``min_trip_m`` from the origin.

Closed loop (``demand.keep_airborne``): ``Refills`` draws the flights the simulator adds, at
the step they depart, whenever fewer than the given number of aircraft are airborne or waiting
to depart: a stream is picked with probability proportional to its expected flights (equal
weights when none expects any), then origin and destination as above; refills departing
together are min_spawn_separation_m apart.

Aircraft ids are 0..F-1 in order of departure time (ties: streams in file order, then explicit
flights in listed order). Everything draws from ``numpy.random.default_rng(seed)`` children, so
the same seed gives the same schedule bit for bit.
"""

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from uam_common.airspace import Airspace, BOUNDARY_TOL_M
from uam_sim.scenario import Endpoint, expected_departures, Scenario

_TRIES = 100

Point = tuple[float, float, float]      # (x, y, z) [m]


def _point(values: Sequence[float] | np.ndarray) -> Point:
    return (float(values[0]), float(values[1]), float(values[2]))


@dataclass(frozen=True)
class FlightTable:
    """All scheduled flights of a run, row = aircraft id."""

    ids: np.ndarray            # (F,) int64, 0..F-1
    origins: np.ndarray        # (F, 3) [m]
    destinations: np.ndarray   # (F, 3) [m]
    departure_s: np.ndarray    # (F,) [s], non-decreasing
    stream: np.ndarray         # (F,) index into stream_names; -1 = explicit flight
    stream_names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.ids)


def cumulative_rate(profile: Sequence[Sequence[float]], times_s: np.ndarray) -> np.ndarray:
    """Lambda(t) = integral of the piecewise-linear rate up to each time [expected flights]."""
    knots_t = np.array([k[0] for k in profile], dtype=float)
    knots_r = np.array([k[1] for k in profile], dtype=float)
    segment = np.diff(knots_t) * 0.5 * (knots_r[1:] + knots_r[:-1])
    at_knots = np.concatenate([[0.0], np.cumsum(segment)])
    t = np.clip(np.asarray(times_s, dtype=float), knots_t[0], knots_t[-1])
    index = np.clip(np.searchsorted(knots_t, t, side='right') - 1, 0, len(knots_t) - 2)
    dt = t - knots_t[index]
    slope = (knots_r[index + 1] - knots_r[index]) / (knots_t[index + 1] - knots_t[index])
    return at_knots[index] + knots_r[index] * dt + 0.5 * slope * dt * dt


def poisson_departures(profile: Sequence[Sequence[float]], rng: np.random.Generator) -> np.ndarray:
    """Departure times [s] of a Poisson process with the piecewise-linear rate profile."""
    t0, t1 = profile[0][0], profile[-1][0]
    grid = np.linspace(t0, t1, max(2, int(np.ceil((t1 - t0) / 0.01)) + 1))
    big_lambda = cumulative_rate(profile, grid)
    total = big_lambda[-1]
    if total <= 0:
        return np.zeros(0)
    targets = []
    level = rng.exponential()
    while level < total:
        targets.append(level)
        level += rng.exponential()
    if not targets:
        return np.zeros(0)
    # Lambda is non-decreasing; interp on the grid inverts it (flat spans carry no arrivals).
    return np.interp(np.asarray(targets), big_lambda, grid)


class _EndpointSampler:
    """Draws points of one endpoint (module docstring), one at a time.

    The random numbers are drawn one by one, in the same order as ever (region index, radius,
    angle, altitude, per try), so that a seed gives the same schedule whatever the fleet size.
    The rest is scalar float arithmetic on per-region lists, the same operations as numpy's on
    one point, so that 10 000 flights take a fraction of a second: a point whose offset from
    its region's centre is within ``Airspace.deep_inside_m`` and whose altitude is in the
    layer's band is in the airspace without asking ``Airspace.contains_point``.
    """

    def __init__(self, endpoint: Endpoint, airspace: Airspace, dim: int):
        self.airspace = airspace
        self.fixed = endpoint.point_m is not None
        if self.fixed:
            base = np.asarray(endpoint.point_m, dtype=float)
            self.base = _point(base)
            self.fixed_band = tuple(float(v) for v in airspace.band_of(base.reshape(1, 3))[0])
        else:
            regions = np.asarray(endpoint.regions, dtype=np.int64)
            self.n_regions = len(regions)
            self.centres = [_point(row) for row in airspace.centres[regions].tolist()]
            layers = airspace.region_layer[regions]
            self.bands = list(zip(airspace.layer_z_min_m[layers].tolist(),
                                  airspace.layer_z_max_m[layers].tolist()))
        self.spread_m = float(endpoint.spread_m)
        self.z_m = None if endpoint.z_m is None else float(endpoint.z_m)
        self.draw_z = dim == 3 and not self.fixed
        # Around a region's own centre only; a fixed point may lie anywhere.
        self.deep_inside_m = -1.0 if self.fixed else airspace.deep_inside_m

    def sample(self, rng: np.random.Generator) -> Point:
        """One point (x, y, z) [m] in the airspace; after _TRIES misses the last base point."""
        contains_point = self.airspace.contains_point
        tol = BOUNDARY_TOL_M
        deep_inside_m = self.deep_inside_m
        spread_m, z_m, draw_z = self.spread_m, self.z_m, self.draw_z
        base = self.base if self.fixed else (0.0, 0.0, 0.0)   # drawn in every try
        band = self.fixed_band if self.fixed else (0.0, 0.0)
        for _ in range(_TRIES):
            if not self.fixed:
                region = int(rng.integers(self.n_regions))
                base = self.centres[region]
                band = self.bands[region]
            x, y, z = base
            radius = 0.0
            if spread_m > 0:
                radius = spread_m * math.sqrt(rng.random())
                angle = 2.0 * math.pi * rng.random()
                x += radius * math.cos(angle)
                y += radius * math.sin(angle)
            if z_m is not None:
                z = z_m
            elif draw_z and band[1] > band[0]:
                z = rng.uniform(band[0], band[1])
            if radius <= deep_inside_m and band[0] - tol <= z <= band[1] + tol:
                return x, y, z
            if contains_point(x, y, z):
                return x, y, z
        return base


class _RecentOrigins:
    """Origins of the flights departing within a time window, hashed on a grid of cells of
    the separation, so that "is any recent origin closer than s" looks at 9 cells, not at
    every recent flight (all flights at t = 0: every earlier one).
    """

    def __init__(self, separation_m: float):
        self.cell_m = max(float(separation_m), 1e-9)
        self.separation_m = float(separation_m)
        self.cells: dict[tuple[int, int], list[tuple[int, float, float, float]]] = {}

    def _key(self, x: float, y: float) -> tuple[int, int]:
        return (math.floor(x / self.cell_m), math.floor(y / self.cell_m))

    def add(self, row: int, point: Point) -> None:
        x, y, z = point
        self.cells.setdefault(self._key(x, y), []).append((row, x, y, z))

    def remove(self, row: int, point: Point) -> None:
        key = self._key(point[0], point[1])
        bucket = [entry for entry in self.cells[key] if entry[0] != row]
        if bucket:
            self.cells[key] = bucket
        else:
            del self.cells[key]

    def clear_of(self, point: Point) -> bool:
        """No hashed origin lies closer than the separation (3D distance) [m]."""
        x, y, z = point
        kx, ky = self._key(x, y)
        separation = self.separation_m
        cells = self.cells
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for _, ox, oy, oz in cells.get((kx + dx, ky + dy), ()):
                    ex, ey, ez = ox - x, oy - y, oz - z
                    # the arithmetic of np.linalg.norm(recent - origin, axis=1)
                    if math.sqrt((ex * ex + ey * ey) + ez * ez) < separation:
                        return False
        return True


def _draw_trip(samplers: Sequence, rng: np.random.Generator, recent: '_RecentOrigins',
               separate: bool, min_trip_m: float
               ) -> tuple[Point, Point]:
    """One flight's (origin, destination) [m]: the origin resampled (up to _TRIES times)
    while closer than the separation to a recent origin (``separate``), the destination while
    closer than min_trip_m to the origin.
    """
    origin_sampler, destination_sampler = samplers
    for _ in range(_TRIES):
        origin = origin_sampler.sample(rng)
        if not separate or recent.clear_of(origin):
            break
    min_trip_m = max(min_trip_m, 1e-6)
    ox, oy, oz = origin
    for _ in range(_TRIES):
        destination = destination_sampler.sample(rng)
        ex, ey, ez = destination[0] - ox, destination[1] - oy, destination[2] - oz
        # the arithmetic of np.linalg.norm(destination - origin)
        if math.sqrt((ex * ex + ey * ey) + ez * ez) >= min_trip_m:
            break
    return origin, destination


def generate_flights(scenario: Scenario, seed: int | None = None,
                     airspace: Airspace | None = None) -> FlightTable:
    """Draw the flight schedule of a scenario.

    Args:
        scenario: the validated scenario.
        seed: overrides scenario.seed.
        airspace: the scenario's Airspace (built from scenario.airspace when None).

    Returns:
        FlightTable sorted by departure time.
    """
    seed = scenario.seed if seed is None else int(seed)
    airspace = airspace if airspace is not None else Airspace(scenario.airspace)
    demand = scenario.demand
    root = np.random.SeedSequence(seed)
    time_seed, place_seed = root.spawn(2)
    stream_rngs = [np.random.default_rng(s) for s in time_seed.spawn(max(1, len(demand.inflow)))]
    rows: list[tuple] = []      # (departure_s, order, stream, flight spec or None)
    for index, stream in enumerate(demand.inflow):
        rng = stream_rngs[index]
        if stream.count is not None:
            t0, t1 = stream.departure_window_s
            times = np.sort(rng.uniform(t0, t1, stream.count)) if t1 > t0 \
                else np.full(stream.count, t0)
        else:
            times = poisson_departures(stream.profile, rng)
        times = times[times <= scenario.duration_s]
        rows.extend((float(t), index, k, None) for k, t in enumerate(times))
    n_streams = len(demand.inflow)
    for k, flight in enumerate(demand.flights):
        rows.append((flight.departure_s, n_streams, k, flight))
    rows.sort(key=lambda row: (row[0], row[1], row[2]))

    n = len(rows)
    departures = np.array([row[0] for row in rows], dtype=float)
    departure_list = departures.tolist()
    streams = np.array([row[1] if row[3] is None else -1 for row in rows], dtype=np.int64)
    rng = np.random.default_rng(place_seed)
    separation = demand.min_spawn_separation_m
    window_s = 2.0 * separation / scenario.aircraft.orca.max_speed_mps
    samplers = [(_EndpointSampler(stream.origin, airspace, scenario.dim),
                 _EndpointSampler(stream.destination, airspace, scenario.dim))
                for stream in demand.inflow]
    origin_list: list[Point] = []
    destination_list: list[Point] = []
    # Rows first..i-1 departing at or after t_i - window are the "recent" origins of row i.
    recent = _RecentOrigins(separation)
    first = 0
    for i, (t, index, _, flight) in enumerate(rows):
        while first < i and departure_list[first] < t - window_s:
            recent.remove(first, origin_list[first])
            first += 1
        if flight is not None:
            origin = _point(flight.origin_m)
            destination = _point(flight.destination_m)
        else:
            origin, destination = _draw_trip(samplers[index], rng, recent,
                                             separation > 0 and first < i,
                                             demand.inflow[index].min_trip_m)
        origin_list.append(origin)
        destination_list.append(destination)
        recent.add(i, origin)
    origins = np.array(origin_list, dtype=float).reshape(n, 3)
    destinations = np.array(destination_list, dtype=float).reshape(n, 3)
    return FlightTable(ids=np.arange(n, dtype=np.int64), origins=origins,
                       destinations=destinations, departure_s=departures, stream=streams,
                       stream_names=tuple(s.name for s in demand.inflow))


class Refills:
    """The closed-loop demand's flights (``scenario.demand.keep_airborne``), drawn on request.

    Args:
        scenario: the validated scenario (its demand has ``keep_airborne``).
        airspace: its Airspace.
        seed: overrides scenario.seed. Refills draw from their own child of the seed, so the
            scheduled flights are the same with and without them.
    """

    def __init__(self, scenario: Scenario, airspace: Airspace, seed: int | None = None):
        keep = scenario.demand.keep_airborne
        if keep is None:
            raise ValueError('Refills: the scenario has no demand.keep_airborne')
        self.aircraft = keep.aircraft
        self.streams = np.array(keep.streams, dtype=np.int64)
        specs = [scenario.demand.inflow[i] for i in keep.streams]
        weights = np.array([expected_departures(spec, scenario.duration_s) for spec in specs])
        self.weights = (weights / weights.sum() if weights.sum() > 0
                        else np.full(len(specs), 1.0 / len(specs)))
        self.min_trip_m = [spec.min_trip_m for spec in specs]
        self.samplers = [(_EndpointSampler(spec.origin, airspace, scenario.dim),
                          _EndpointSampler(spec.destination, airspace, scenario.dim))
                         for spec in specs]
        self.separation_m = scenario.demand.min_spawn_separation_m
        seed = scenario.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])

    def deficit(self, airborne_or_waiting: int) -> int:
        """How many refills bring the fleet back to its size."""
        return max(0, self.aircraft - int(airborne_or_waiting))

    def draw(self, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origins (k, 3) [m], destinations (k, 3) [m], stream indices (k,)) of k refills."""
        origins = np.zeros((count, 3))
        destinations = np.zeros((count, 3))
        picks = self.rng.choice(len(self.samplers), size=count, p=self.weights)
        recent = _RecentOrigins(self.separation_m)
        for i, pick in enumerate(picks):
            origin, destination = _draw_trip(self.samplers[pick], self.rng, recent,
                                             self.separation_m > 0, self.min_trip_m[pick])
            origins[i] = origin
            destinations[i] = destination
            recent.add(i, origin)
        return origins, destinations, self.streams[picks]
