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

Aircraft ids are 0..F-1 in order of departure time (ties: streams in file order, then explicit
flights in listed order). Everything draws from ``numpy.random.default_rng(seed)`` children, so
the same seed gives the same schedule bit for bit.
"""

from dataclasses import dataclass
import math

import numpy as np

from uam_common.airspace import Airspace
from uam_sim.scenario import Endpoint, Scenario

_TRIES = 100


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


def cumulative_rate(profile, times_s: np.ndarray) -> np.ndarray:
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


def poisson_departures(profile, rng: np.random.Generator) -> np.ndarray:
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
    angle, altitude, per try), so that a seed gives the same schedule whatever the fleet size;
    the per-point work is scalar (``Airspace.contains_point``) so that 10 000 flights take a
    fraction of a second.
    """

    def __init__(self, endpoint: Endpoint, airspace: Airspace, dim: int):
        self.endpoint = endpoint
        self.airspace = airspace
        self.fixed = endpoint.point_m is not None
        if self.fixed:
            self.base = np.asarray(endpoint.point_m, dtype=float)
            self.fixed_band = airspace.band_of(self.base.reshape(1, 3))[0]
        else:
            self.regions = endpoint.regions
            self.n_regions = len(endpoint.regions)
        self.spread_m = endpoint.spread_m
        self.z_m = endpoint.z_m
        self.draw_z = dim == 3 and not self.fixed

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        airspace = self.airspace
        base: np.ndarray = self.base if self.fixed else np.zeros(3)   # drawn in every try
        for _ in range(_TRIES):
            if self.fixed:
                band = self.fixed_band
            else:
                region = self.regions[int(rng.integers(self.n_regions))]
                base = airspace.centres[region].astype(float)
                layer = int(airspace.region_layer[region])
                band = (airspace.layer_z_min_m[layer], airspace.layer_z_max_m[layer])
            point = base.copy()
            if self.spread_m > 0:
                radius = self.spread_m * np.sqrt(rng.random())
                angle = 2.0 * np.pi * rng.random()
                point[0] += radius * np.cos(angle)
                point[1] += radius * np.sin(angle)
            if self.z_m is not None:
                point[2] = self.z_m
            elif self.draw_z and band[1] > band[0]:
                point[2] = rng.uniform(band[0], band[1])
            if airspace.contains_point(float(point[0]), float(point[1]), float(point[2])):
                return point
        return base


class _RecentOrigins:
    """Origins of the flights departing within a time window, hashed on a grid of cells of
    the separation, so that "is any recent origin closer than s" looks at 9 cells, not at
    every recent flight (all flights at t = 0: every earlier one).
    """

    def __init__(self, separation_m: float):
        self.cell_m = max(float(separation_m), 1e-9)
        self.separation_m = float(separation_m)
        self.cells: dict[tuple[int, int], list[int]] = {}

    def _key(self, point) -> tuple[int, int]:
        return (math.floor(point[0] / self.cell_m), math.floor(point[1] / self.cell_m))

    def add(self, row: int, point) -> None:
        self.cells.setdefault(self._key(point), []).append(row)

    def remove(self, row: int, point) -> None:
        key = self._key(point)
        bucket = self.cells[key]
        bucket.remove(row)
        if not bucket:
            del self.cells[key]

    def clear_of(self, point, origins: np.ndarray) -> bool:
        """No hashed origin lies closer than the separation (3D distance) [m]."""
        kx, ky = self._key(point)
        rows = [row for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                for row in self.cells.get((kx + dx, ky + dy), ())]
        if not rows:
            return True
        # the norm exactly as np.linalg.norm(recent - origin, axis=1) computes it
        return bool(np.min(np.linalg.norm(origins[rows] - point, axis=1)) >= self.separation_m)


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
    origins = np.zeros((n, 3))
    destinations = np.zeros((n, 3))
    departures = np.array([row[0] for row in rows], dtype=float)
    streams = np.array([row[1] if row[3] is None else -1 for row in rows], dtype=np.int64)
    rng = np.random.default_rng(place_seed)
    separation = demand.min_spawn_separation_m
    window_s = 2.0 * separation / scenario.aircraft.orca.max_speed_mps
    samplers = [(_EndpointSampler(stream.origin, airspace, scenario.dim),
                 _EndpointSampler(stream.destination, airspace, scenario.dim))
                for stream in demand.inflow]
    # Rows first..i-1 departing at or after t_i - window are the "recent" origins of row i.
    recent = _RecentOrigins(separation)
    first = 0
    for i, (t, index, _, flight) in enumerate(rows):
        while first < i and departures[first] < t - window_s:
            recent.remove(first, origins[first])
            first += 1
        if flight is not None:
            origins[i] = flight.origin_m
            destinations[i] = flight.destination_m
            recent.add(i, origins[i])
            continue
        stream = demand.inflow[index]
        origin_sampler, destination_sampler = samplers[index]
        for _ in range(_TRIES):
            origin = origin_sampler.sample(rng)
            if separation <= 0 or first == i or recent.clear_of(origin, origins):
                break
        for _ in range(_TRIES):
            destination = destination_sampler.sample(rng)
            if np.linalg.norm(destination - origin) >= max(stream.min_trip_m, 1e-6):
                break
        origins[i] = origin
        destinations[i] = destination
        recent.add(i, origin)
    return FlightTable(ids=np.arange(n, dtype=np.int64), origins=origins,
                       destinations=destinations, departure_s=departures, stream=streams,
                       stream_names=tuple(s.name for s in demand.inflow))
