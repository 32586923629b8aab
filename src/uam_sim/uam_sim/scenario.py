"""Scenario files: the one schema (YAML), validated on load, as a frozen dataclass tree.

The batch runner and the ROS simulator node load the same files through ``load_scenario``.
Every problem is reported before anything runs, as a ScenarioError naming the file, the key as
a dotted path (``demand.inflow[1].rate_per_s``) and what was expected. Unknown keys are errors
too, so a typo never silently falls back to a default.

Schema (units in the key names; defaults in brackets):

    name: str                       # [file stem]
    description: str                # ['']
    seed: int                       # required; same seed -> same run, bit for bit
    dt_s: float                     # [1.0] simulation step
    duration_s: float               # required
    dim: 2 | 3                      # 2: horizontal avoidance, v_z = 0; 3: full 3D + altitude bands
    strategy: baseline | guidance | exhaustive     # ['guidance']
    stop_when_all_arrived: bool     # [true] end early once every flight has arrived
    record_trajectories: bool       # [true] keep per-step positions in the time series
    energy_model: safadi | safadi_pv_throughout | zeng2019   # ['safadi'] (energy.py)
    energy_charges_waiting: bool    # [true] aircraft waiting to depart pay the hover power
                                    # every step (Safadi's queue term; false = not charged)
    airspace:                       # AirspaceConfig (uam_common.airspace); or preset: two_layer
      rings, region_radius_m, layers: [{z_m, z_min_m, z_max_m}], tubes: [[a, b]],
      critical_accumulation, max_speed_mps
    aircraft:                       # per-aircraft parameters
      safety_radius_m, detection_radius_m, max_speed_mps, time_horizon_s, max_neighbors,
      keep_right_mps                # -> OrcaParams (time_step_s is always dt_s)
      control_gain_per_s: [5.0]  arrival_radius_m: [50.0]  waypoint_capture_radius_m: [100.0]
    demand:
      min_spawn_separation_m: [2 r_s]   # simultaneous spawns are sampled this far apart
      departure_clearance_m: [2 r_s]    # a due flight waits while an aircraft is this close
                                        # to its origin (0 = depart regardless)
      keep_airborne:                # [none] closed-loop demand: whenever fewer than
        aircraft: N                 # N aircraft are airborne or waiting to depart, new flights
        streams: [names]            # depart at once, drawn from these streams' endpoints
                                    # [all], weighted by their expected flights (demand.py)
      inflow:                       # streams of flights (demand.py)
        - name: str
          origin / destination: {region: id | regions: [ids] | regions: all | point_m: [x,y,z],
                                 spread_m: [0], z_m: [band-uniform in 3D, layer z in 2D],
                                 layer: [0] (with regions: all)}
          one of  rate_per_s: r  (constant over [start_s, end_s])
                  profile: [[t_s, rate_per_s], ...]   (piecewise linear; Poisson arrivals)
                  count: n  with departure_s: t | [t0, t1]  (uniform in the window)
          start_s, end_s: [0, duration_s]   min_trip_m: [0]
      flights:                      # explicit flights (ids follow the generated ones)
        - {origin_m: [x,y,z], destination_m: [x,y,z], departure_s: t}
    guidance:
      planner: [fast]  replan_period_s: [60]  replan_on_new_flights: [true]
      replan_scope: [all] | incremental   affected_by_new_flights: [false]   (manager.py)
      keep_tube_commitments: [true] # aircraft out of their destination's layer keep their paths
      prefetch_lead_s: [10]         # compute the periodic replan's candidates this early; 0 = off
      planner_params: {}            # passed to make_planner(method, airspace, **params)
    closures: [{regions: [ids], start_s, end_s, subcells: [0..5] | null}]
    measurement: {centre_m: [x, y] (default [0, 0]), radius_m: [400]}
    metrics: {window_s: [60],       # Edie window for the MFD samples
              completion_window_s: [t0, t1] | null}   # [null] trips completed in this window
                                    # of the demand plateau / (t1 - t0), besides trips / run
    limits:                         # what a run may cost before it is refused up front
      max_aircraft_steps: [2e7]     # estimated aircraft-steps (see RunCost)
      max_steps: [1e6]              # steps (duration_s / dt_s)
      max_flights: [2e5]            # expected flights of the demand

Beyond types, every value is checked for plausibility: numbers finite, and within bounds that
no real scenario reaches (``PLAUSIBLE``, chosen by the unit the key names: lengths ``_m`` within
1000 km, speeds ``_mps`` below the speed of sound, times ``_s`` within 10^7 s, rates ``_per_s``
at most 1000 per second; ``dt_s`` in [1 ms, 60 s]; at most ``MAX_RINGS`` rings and
``MAX_REGIONS`` regions). A duplicate key in the YAML is an error (YAML would keep the last one
silently). A scenario whose estimated cost exceeds its ``limits`` is refused with the estimate;
raise the limit in the scenario (or ``uam run --max-aircraft-steps``) to run it anyway.
"""

import copy
from dataclasses import dataclass, field
import inspect
import math
import os
import pathlib
import re
from typing import Any, NoReturn

import numpy as np
import yaml

from uam_avoidance.orca import OrcaParams
from uam_common.airspace import Airspace, AirspaceConfig, LayerConfig
from uam_guidance.manager import Closure, REPLAN_SCOPES
from uam_sim import energy

STRATEGIES = ('baseline', 'guidance', 'exhaustive')
ENERGY_MODELS = energy.MODELS

# Plausibility bounds of a float by the unit its key names (suffix, first match wins): a value
# beyond them is a typo or a unit mix-up, never a scenario.
PLAUSIBLE = (('_per_s', 1.0e3),         # rates and gains [1/s]
             ('_mps', 343.0),           # speeds [m/s]: below the speed of sound
             ('_m', 1.0e6),             # lengths and coordinates [m]: 1000 km
             ('_s', 1.0e7))             # times [s]: about 115 days
MIN_DT_S = 1.0e-3
MAX_DT_S = 60.0
MAX_RINGS = 60
MAX_LAYERS = 10
MAX_REGIONS = 20000
MAX_NEIGHBORS = 1000
MAX_CRITICAL_ACCUMULATION = 1.0e6
MAX_SEED = 2 ** 63 - 1
# demand.py samples a rate profile every 10 ms from its first knot to its last.
MAX_PROFILE_SPAN_S = 1.0e5
# Planner parameters accepted by scenario files, per key: (kind, minimum, maximum). Which keys a
# method takes comes from its constructor (uam_guidance.planner).
PLANNER_PARAMS = {'max_candidates': ('int', 1, 100), 'allow_closed_origin': ('bool', None, None),
                  'improvement_passes': ('int', 0, 1000), 'max_nodes': ('int', 1, 10 ** 12),
                  'prune': ('bool', None, None), 'time_step_s': ('float', MIN_DT_S, MAX_DT_S),
                  'horizon_s': ('float', 1.0, 1.0e5), 'tube_foot_waypoints': ('bool', None, None),
                  'max_evaluations': ('int', 1, 10 ** 9)}


class ScenarioError(ValueError):
    """A scenario file or dictionary that cannot be run; the message names file and key."""


@dataclass(frozen=True)
class AircraftParams:
    """Parameters shared by every aircraft of a scenario."""

    orca: OrcaParams
    control_gain_per_s: float = 5.0          # l of the velocity tracking [1/s]
    arrival_radius_m: float = 50.0           # arrived within this distance of the destination
    waypoint_capture_radius_m: float = 100.0  # advance the target waypoint within this distance


@dataclass(frozen=True)
class Endpoint:
    """Where a stream's flights start or end: region(s) plus a spread, or a fixed point."""

    regions: tuple[int, ...] = ()            # region ids to pick from (uniformly)
    point_m: tuple[float, ...] | None = None      # (x, y, z) [m]
    spread_m: float = 0.0                    # uniform in a disc of this radius around the point
    z_m: float | None = None                 # fixed altitude; None = uniform in the band


@dataclass(frozen=True)
class InflowSpec:
    """One stream of flights (see demand.py for how departures are drawn)."""

    name: str
    origin: Endpoint
    destination: Endpoint
    profile: tuple[tuple[float, float], ...] = ()   # (t_s, rate_per_s) knots, piecewise linear
    count: int | None = None                 # fixed number of flights instead of a rate
    departure_window_s: tuple[float, ...] = (0.0, 0.0)   # (t0, t1) [s]
    min_trip_m: float = 0.0


@dataclass(frozen=True)
class FlightSpec:
    """One explicit flight."""

    origin_m: tuple[float, ...]        # (x, y, z) [m]
    destination_m: tuple[float, ...]   # (x, y, z) [m]
    departure_s: float


@dataclass(frozen=True)
class DemandSpec:
    inflow: tuple[InflowSpec, ...] = ()
    flights: tuple[FlightSpec, ...] = ()
    min_spawn_separation_m: float = 100.0
    departure_clearance_m: float = 100.0
    keep_airborne: 'KeepAirborne | None' = None


@dataclass(frozen=True)
class KeepAirborne:
    """Closed-loop demand: refill flights keep ``aircraft`` airborne (or waiting to depart)."""

    aircraft: int
    streams: tuple[int, ...]          # indices into DemandSpec.inflow to draw endpoints from


@dataclass(frozen=True)
class GuidanceParams:
    planner: str = 'fast'
    replan_period_s: float = 60.0
    replan_on_new_flights: bool = True
    planner_params: tuple[tuple[str, Any], ...] = ()   # frozen items of a dict
    replan_scope: str = 'all'                # 'all' (the paper's) or 'incremental'
    affected_by_new_flights: bool = False
    keep_tube_commitments: bool = True       # aircraft out of their destination's layer keep
                                             # their paths (manager.py)
    prefetch_lead_s: float = 10.0            # periodic replan's candidates computed this early
                                             # [s]; 0 = off (manager.py)

    def planner_kwargs(self) -> dict:
        return dict(self.planner_params)


@dataclass(frozen=True)
class MeasurementCircle:
    centre_m: tuple[float, ...] = (0.0, 0.0)     # (x, y) [m]
    radius_m: float = 400.0

    @property
    def area_m2(self) -> float:
        return math.pi * self.radius_m ** 2


@dataclass(frozen=True)
class Limits:
    """What a run may cost; beyond it the scenario is refused up front (with the estimate)."""

    max_aircraft_steps: float = 2.0e7
    max_steps: float = 1.0e6
    max_flights: float = 2.0e5


@dataclass(frozen=True)
class RunCost:
    """Up-front estimate of what a scenario costs to run.

    Attributes:
        steps: simulation steps (duration_s / dt_s).
        flights: expected flights of the demand (the mean of the Poisson streams).
        trip_steps: estimated steps of one mean trip (twice the straight line at max speed,
            for detours and slow-downs), at most ``steps``.
        aircraft_steps: flights x trip_steps: the number of agent computations, which sets
            the run time (the batch runner does roughly 10^4 to 10^5 per wall second on one
            core; docs/reliability.md).
    """

    steps: int
    flights: float
    trip_steps: float
    aircraft_steps: float


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str                 # file path or '<name>' it came from, for messages
    seed: int
    dt_s: float
    duration_s: float
    dim: int
    strategy: str
    airspace: AirspaceConfig
    aircraft: AircraftParams
    demand: DemandSpec
    guidance: GuidanceParams
    closures: tuple[Closure, ...] = ()
    energy_model: str = 'safadi'
    measurement: MeasurementCircle = MeasurementCircle()
    metrics_window_s: float = 60.0
    energy_charges_waiting: bool = True
    completion_window_s: tuple[float, float] | None = None   # (t0, t1) [s]
    stop_when_all_arrived: bool = True
    record_trajectories: bool = True
    description: str = ''
    limits: Limits = Limits()
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_steps(self) -> int:
        """Number of steps covering duration_s."""
        return int(math.ceil(self.duration_s / self.dt_s - 1e-9))

    @property
    def uses_guidance(self) -> bool:
        return self.strategy != 'baseline'

    @property
    def planner_method(self) -> str:
        """Planner method for the strategy ('exhaustive' forces the exhaustive search)."""
        return 'exhaustive' if self.strategy == 'exhaustive' else self.guidance.planner

    @property
    def replan_scope(self) -> str:
        """guidance.replan_scope for the planner method ('incremental' needs 'fast')."""
        return self.guidance.replan_scope if self.planner_method == 'fast' else 'all'

    def to_dict(self) -> dict:
        """The (possibly overridden) source dictionary; ``scenario_from_dict`` rebuilds it."""
        return copy.deepcopy(self.raw)


# ---------------------------------------------------------------------------------------------
# Reading with paths

def plausible_bound(key: str) -> float | None:
    """The plausibility bound of a float by the unit its key names (PLAUSIBLE), or None."""
    for suffix, bound in PLAUSIBLE:
        if key.endswith(suffix):
            return bound
    return None


def _finite_number(value: Any, bound: float = math.inf) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        number = float(value)
    except OverflowError:
        return False
    return math.isfinite(number) and abs(number) <= bound


class _Node:
    """A dict being read, with its dotted path, so errors can name the key."""

    def __init__(self, value: Any, path: str, source: str):
        self.value = value
        self.path = path
        self.source = source
        self.used: set[str] = set()

    def fail(self, key: str | int | None, expected: str, got: Any = None,
             show_got: bool = True) -> NoReturn:
        where = self.child_path(key) if key is not None else (self.path or '<top level>')
        message = f'{self.source}: {where}: expected {expected}'
        if show_got:
            text = repr(got)
            message += f', got {text if len(text) <= 120 else text[:100] + " ... (shortened)"}'
        raise ScenarioError(message)

    def child_path(self, key: str | int) -> str:
        if isinstance(key, int):
            return f'{self.path}[{key}]'
        return f'{self.path}.{key}' if self.path else str(key)

    def has(self, key: str) -> bool:
        return key in self.value

    def get(self, key: str, kind: str, default: Any = ..., **limits: Any) -> Any:
        self.used.add(key)
        if key not in self.value or (self.value[key] is None and default is not ...
                                     and kind != 'null'):
            if default is ...:
                self.fail(key, f'{kind} (missing required key)', show_got=False)
            return default
        return self.check(key, self.value[key], kind, **limits)

    def check(self, key: str | int, value: Any, kind: str, minimum: float | None = None,
              exclusive_minimum: float | None = None, choices: Any = None,
              maximum: float | None = None) -> Any:
        if kind == 'float':
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(key, 'a finite number', value)
            try:
                value = float(value)
            except OverflowError:
                self.fail(key, 'a finite number', value)
            if not math.isfinite(value):
                self.fail(key, 'a finite number', value)
            if maximum is None:
                maximum = plausible_bound(str(key))
                if maximum is not None and not -maximum <= value:
                    self.fail(key, f'a value >= {-maximum:g} (plausibility bound of the unit)',
                              value)
            if maximum is not None and not value <= maximum:
                self.fail(key, f'a value <= {maximum:g} (plausibility bound of the unit)',
                          value)
        elif kind == 'int':
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, 'an integer', value)
            if maximum is not None and value > maximum:
                self.fail(key, f'an integer <= {maximum}', value)
        elif kind == 'bool':
            if not isinstance(value, bool):
                self.fail(key, 'true or false', value)
        elif kind == 'str':
            if not isinstance(value, str):
                self.fail(key, 'a string', value)
        elif kind == 'list':
            if not isinstance(value, list):
                self.fail(key, 'a list', value)
        elif kind == 'dict':
            if not isinstance(value, dict):
                self.fail(key, 'a mapping', value)
        if choices is not None and value not in choices:
            self.fail(key, 'one of ' + ', '.join(repr(c) for c in choices), value)
        if minimum is not None and value < minimum:
            self.fail(key, f'a value >= {minimum}', value)
        if exclusive_minimum is not None and not value > exclusive_minimum:
            self.fail(key, f'a value > {exclusive_minimum}', value)
        return value

    def child(self, key: str | int, value: Any = None) -> '_Node':
        if value is None:
            value = self.value[key]
        return _Node(value, self.child_path(key), self.source)

    def sub(self, key: str, required: bool = False) -> '_Node':
        """The mapping under key (an empty one when absent and not required)."""
        value = self.get(key, 'dict', ... if required else {})
        return self.child(key, value)

    def items(self, key: str, required: bool = False) -> list['_Node']:
        """The list under key, as child nodes named key[i] (mappings)."""
        values = self.get(key, 'list', ... if required else [])
        node = self.child(key, values)
        out = []
        for index, item in enumerate(values):
            if not isinstance(item, dict):
                node.fail(index, 'a mapping', item)
            out.append(node.child(index, item))
        return out

    def vector(self, key: str, length: int, default: Any = ...) -> tuple[float, ...]:
        value = self.get(key, 'list', default)
        if value is default and default is not ...:
            return default
        bound = plausible_bound(key) or math.inf
        if len(value) != length or not all(_finite_number(v, bound) for v in value):
            self.fail(key, f'a list of {length} finite numbers'
                      + (f' within +-{bound:g}' if math.isfinite(bound) else ''), value)
        return tuple(float(v) for v in value)

    def finish(self) -> None:
        """Reject keys nobody read: most likely a typo."""
        unknown = sorted(set(self.value) - self.used, key=str)
        if unknown:
            known = ', '.join(sorted(self.used)) or '(none)'
            self.fail(str(unknown[0]), f'a known key (one of: {known})', show_got=False)


# ---------------------------------------------------------------------------------------------
# Building the tree

_NAME = re.compile(r'[A-Za-z0-9_][A-Za-z0-9_.\-]{0,99}')

def _airspace(node: _Node) -> AirspaceConfig:
    preset = node.get('preset', 'str', None, choices=('two_layer', 'single_layer'))
    base = AirspaceConfig.two_layer() if preset == 'two_layer' else AirspaceConfig()
    kwargs = {}
    for key in ('rings',):
        if node.has(key):
            kwargs[key] = node.get(key, 'int', minimum=0, maximum=MAX_RINGS)
    for key in ('region_radius_m', 'max_speed_mps'):
        if node.has(key):
            kwargs[key] = node.get(key, 'float', exclusive_minimum=0.0)
    if node.has('critical_accumulation'):
        value = node.value['critical_accumulation']
        node.used.add('critical_accumulation')
        kwargs['critical_accumulation'] = (None if value is None else node.check(
            'critical_accumulation', value, 'float', exclusive_minimum=0.0,
            maximum=MAX_CRITICAL_ACCUMULATION))
    if node.has('layers'):
        layers = []
        for layer in node.items('layers'):
            z_m = layer.get('z_m', 'float')
            z_min = layer.get('z_min_m', 'float', z_m)
            z_max = layer.get('z_max_m', 'float', z_m)
            if not z_min <= z_m <= z_max:
                layer.fail('z_m', f'z_min_m <= z_m <= z_max_m ({z_min} <= {z_m} <= {z_max})',
                           show_got=False)
            layer.finish()
            layers.append(LayerConfig(z_m, z_min, z_max))
        if not layers:
            node.fail('layers', 'at least one layer', [])
        if len(layers) > MAX_LAYERS:
            node.fail('layers', f'at most {MAX_LAYERS} layers', f'{len(layers)} layers')
        kwargs['layers'] = tuple(layers)
    if node.has('tubes'):
        tubes_node = node.child('tubes', node.get('tubes', 'list'))
        tubes = []
        for index, tube in enumerate(tubes_node.value):
            if (not isinstance(tube, list) or len(tube) != 2
                    or not all(isinstance(t, int) and not isinstance(t, bool) for t in tube)):
                tubes_node.fail(index, 'a pair of region ids [a, b]', tube)
            tubes.append((tube[0], tube[1]))
        kwargs['tubes'] = tuple(tubes)
    node.finish()
    fields = {k: getattr(base, k) for k in base.__dataclass_fields__}
    fields.update(kwargs)
    rings, n_layers = int(fields['rings']), len(fields['layers'])
    n_regions = (1 + 3 * rings * (rings + 1)) * n_layers
    if n_regions > MAX_REGIONS:
        node.fail(None, f'at most {MAX_REGIONS} regions (rings {rings} x {n_layers} layers '
                  f'make {n_regions})', show_got=False)
    try:
        return AirspaceConfig(**fields)
    except (ValueError, TypeError) as error:
        node.fail(None, f'a valid airspace ({error})', show_got=False)


def _aircraft(node: _Node, dt_s: float) -> AircraftParams:
    orca_kwargs: dict[str, Any] = {'time_step_s': dt_s}
    defaults = OrcaParams()
    for key in ('safety_radius_m', 'detection_radius_m', 'max_speed_mps', 'time_horizon_s'):
        orca_kwargs[key] = node.get(key, 'float', getattr(defaults, key), exclusive_minimum=0.0)
    orca_kwargs['max_neighbors'] = node.get('max_neighbors', 'int', defaults.max_neighbors,
                                            minimum=1, maximum=MAX_NEIGHBORS)
    if hasattr(defaults, 'keep_right_mps'):
        orca_kwargs['keep_right_mps'] = node.get('keep_right_mps', 'float',
                                                 defaults.keep_right_mps, minimum=0.0)
    gain = node.get('control_gain_per_s', 'float', 5.0, exclusive_minimum=0.0)
    arrival = node.get('arrival_radius_m', 'float', 50.0, exclusive_minimum=0.0)
    capture = node.get('waypoint_capture_radius_m', 'float', 100.0, exclusive_minimum=0.0)
    node.finish()
    try:
        orca = OrcaParams(**orca_kwargs)
    except (ValueError, TypeError) as error:
        node.fail(None, f'valid ORCA parameters ({error})', show_got=False)
    return AircraftParams(orca=orca, control_gain_per_s=gain, arrival_radius_m=arrival,
                          waypoint_capture_radius_m=capture)


def _check_point(node: _Node, key: str, point: Any, airspace: Airspace, dim: int) -> None:
    p = np.asarray(point, dtype=float).reshape(1, 3)
    if not bool(airspace.is_inside(p)[0]):
        node.fail(key, 'a point inside the airspace (horizontally inside a region and within '
                  'a layer band)', list(point))
    if dim == 2 and not np.isclose(p[0, 2], airspace.layer_z_min_m[0]):
        node.fail(key, f'z = {airspace.layer_z_min_m[0]} m (the layer of a 2D scenario)',
                  list(point))


def _endpoint(node: _Node, airspace: Airspace, dim: int) -> Endpoint:
    kinds = [k for k in ('region', 'regions', 'point_m') if node.has(k)]
    if len(kinds) != 1:
        node.fail(None, 'exactly one of region, regions, point_m', sorted(node.value))
    spread = node.get('spread_m', 'float', 0.0, minimum=0.0)
    z_m = node.get('z_m', 'float', None)
    if kinds[0] == 'point_m':
        point = node.vector('point_m', 3)
        _check_point(node, 'point_m', point, airspace, dim)
        node.finish()
        return Endpoint(point_m=point, spread_m=spread, z_m=z_m)
    n_regions = airspace.n_regions
    if kinds[0] == 'region':
        regions: tuple[int, ...] = (node.get('region', 'int'),)
    else:
        value = node.get('regions', 'list' if isinstance(node.value['regions'], list) else 'str')
        if value == 'all':
            layer = node.get('layer', 'int', 0, minimum=0)
            if layer >= airspace.n_layers:
                node.fail('layer', f'a layer index below {airspace.n_layers}', layer)
            regions = tuple(int(r) for r in np.flatnonzero(airspace.region_layer == layer))
        elif isinstance(value, str):
            node.fail('regions', "a list of region ids or 'all'", value)
        else:
            regions = tuple(value)
    if not regions:
        node.fail(kinds[0], 'at least one region id', list(regions))
    for region in regions:
        if isinstance(region, bool) or not isinstance(region, int) \
                or not 0 <= region < n_regions:
            node.fail(kinds[0], f'region ids in 0..{n_regions - 1} (inside the airspace)',
                      list(regions))
    if z_m is not None:
        for region in regions:
            layer = int(airspace.region_layer[region])
            if not airspace.layer_z_min_m[layer] <= z_m <= airspace.layer_z_max_m[layer]:
                node.fail('z_m', f'an altitude in the band of region {region} '
                          f'[{airspace.layer_z_min_m[layer]}, {airspace.layer_z_max_m[layer]}] m',
                          z_m)
    node.finish()
    return Endpoint(regions=tuple(int(r) for r in regions), spread_m=spread, z_m=z_m)


def _endpoint_points(endpoint: Endpoint, airspace: Airspace) -> np.ndarray:
    """Centres an endpoint draws around (K, 3) [m]."""
    if endpoint.point_m is not None:
        return np.asarray(endpoint.point_m, dtype=float).reshape(1, 3)
    return airspace.centres[list(endpoint.regions)].astype(float)


def _trip_extent_m(origin: Endpoint, destination: Endpoint, airspace: Airspace
                   ) -> tuple[float, float] | None:
    """(mean, longest) origin-destination distance a stream can draw [m], or None when the
    endpoint sets are too large to compare pair by pair (their trips are then long anyway).
    """
    a = _endpoint_points(origin, airspace)
    b = _endpoint_points(destination, airspace)
    if len(a) * len(b) > 250_000:
        return None
    horizontal = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2)
    vertical = float(np.max(airspace.layer_z_max_m) - np.min(airspace.layer_z_min_m))
    longest = float(horizontal.max()) + origin.spread_m + destination.spread_m + vertical
    return float(horizontal.mean()), longest


def _inflow(node: _Node, index: int, airspace: Airspace, dim: int, duration_s: float,
            arrival_m: float) -> InflowSpec:
    name = node.get('name', 'str', f'inflow{index}')
    origin = _endpoint(node.sub('origin', required=True), airspace, dim)
    destination = _endpoint(node.sub('destination', required=True), airspace, dim)
    min_trip = node.get('min_trip_m', 'float', 0.0, minimum=0.0)
    modes = [k for k in ('rate_per_s', 'profile', 'count') if node.has(k)]
    if len(modes) != 1:
        node.fail(None, 'exactly one of rate_per_s, profile, count', sorted(node.value))
    profile: tuple[tuple[float, float], ...] = ()
    count = None
    window: tuple[float, ...] = (0.0, 0.0)
    if modes[0] == 'rate_per_s':
        rate = node.get('rate_per_s', 'float', minimum=0.0)
        start = node.get('start_s', 'float', 0.0, minimum=0.0)
        end = node.get('end_s', 'float', duration_s)
        if not end > start:
            node.fail('end_s', f'a time after start_s = {start}', end)
        profile = ((start, rate), (end, rate))
    elif modes[0] == 'profile':
        knots_node = node.child('profile', node.get('profile', 'list'))
        knots: list[tuple[float, float]] = []
        for k, knot in enumerate(knots_node.value):
            if (not isinstance(knot, list) or len(knot) != 2
                    or not _finite_number(knot[0], plausible_bound('_s') or math.inf)
                    or not _finite_number(knot[1], plausible_bound('_per_s') or math.inf)):
                knots_node.fail(k, 'a pair [t_s, rate_per_s] of finite numbers (t_s <= '
                                f'{plausible_bound("_s"):g} s, rate_per_s <= '
                                f'{plausible_bound("_per_s"):g} /s)', knot)
            if knot[0] < 0 or knot[1] < 0:
                knots_node.fail(k, 'a time >= 0 and a rate_per_s >= 0', knot)
            if knots and not knot[0] > knots[-1][0]:
                knots_node.fail(k, f'a time after the previous knot ({knots[-1][0]} s)', knot)
            knots.append((float(knot[0]), float(knot[1])))
        if len(knots) < 2:
            node.fail('profile', 'at least two [t_s, rate_per_s] knots', knots_node.value)
        profile = tuple(knots)
    else:
        count = node.get('count', 'int', minimum=0, maximum=10 ** 12)
        departure = node.get('departure_s', 'list' if isinstance(
            node.value.get('departure_s'), list) else 'float', 0.0)
        if isinstance(departure, list):
            window = node.vector('departure_s', 2)
            if window[1] < window[0] or window[0] < 0:
                node.fail('departure_s', 'a window [t0, t1] with 0 <= t0 <= t1', departure)
        else:
            if departure < 0:
                node.fail('departure_s', 'a time >= 0', departure)
            window = (departure, departure)
    if profile and profile[-1][0] - profile[0][0] > MAX_PROFILE_SPAN_S:
        node.fail(modes[0] if modes[0] == 'profile' else 'end_s',
                  f'a demand profile spanning at most {MAX_PROFILE_SPAN_S:g} s (it is sampled '
                  f'every 10 ms); it spans {profile[-1][0] - profile[0][0]:g} s', show_got=False)
    node.finish()
    if origin.regions == destination.regions and origin.regions and len(origin.regions) == 1 \
            and origin.spread_m == 0 and destination.spread_m == 0:
        node.fail('destination', 'a destination different from the origin', show_got=False)
    extent = _trip_extent_m(origin, destination, airspace)
    if extent is not None:
        longest = extent[1]
        if longest <= arrival_m:
            node.fail('destination', f'a destination farther than arrival_radius_m = '
                      f'{arrival_m:g} m from the origin (every trip here is at most '
                      f'{longest:.1f} m: each flight would arrive where it departs)',
                      show_got=False)
        if min_trip > longest:
            node.fail('min_trip_m', f'at most the longest trip the endpoints allow '
                      f'({longest:.1f} m)', min_trip)
    return InflowSpec(name=name, origin=origin, destination=destination, profile=profile,
                      count=count, departure_window_s=window, min_trip_m=min_trip)


def _demand(node: _Node, airspace: Airspace, dim: int, duration_s: float, r_s: float,
            arrival_m: float) -> DemandSpec:
    inflow = tuple(_inflow(item, i, airspace, dim, duration_s, arrival_m)
                   for i, item in enumerate(node.items('inflow')))
    flights = []
    for item in node.items('flights'):
        origin = item.vector('origin_m', 3)
        destination = item.vector('destination_m', 3)
        _check_point(item, 'origin_m', origin, airspace, dim)
        _check_point(item, 'destination_m', destination, airspace, dim)
        departure = item.get('departure_s', 'float', 0.0, minimum=0.0)
        trip_m = float(np.linalg.norm(np.subtract(destination, origin)))
        if trip_m <= arrival_m:
            item.fail('destination_m', f'a destination farther than arrival_radius_m = '
                      f'{arrival_m:g} m from origin_m (it is {trip_m:.1f} m away)',
                      list(destination))
        item.finish()
        flights.append(FlightSpec(origin, destination, departure))
    separation = node.get('min_spawn_separation_m', 'float', 2.0 * r_s, minimum=0.0)
    clearance = node.get('departure_clearance_m', 'float', 2.0 * r_s, minimum=0.0)
    keep_node = node.sub('keep_airborne')
    keep = (_keep_airborne(keep_node, inflow) if node.value.get('keep_airborne') is not None
            else None)
    node.finish()
    if not inflow and not flights:
        node.fail('inflow', 'at least one inflow stream or explicit flight', show_got=False)
    return DemandSpec(inflow=inflow, flights=tuple(flights), min_spawn_separation_m=separation,
                      departure_clearance_m=clearance, keep_airborne=keep)


def _keep_airborne(node: '_Node', inflow: tuple[InflowSpec, ...]) -> KeepAirborne:
    aircraft = node.get('aircraft', 'int', minimum=1, maximum=10 ** 6)
    names = [stream.name for stream in inflow]
    if not names:
        node.fail('streams', 'inflow streams to draw the refill flights from (demand.inflow '
                  'is empty)', show_got=False)
    chosen = node.get('streams', 'list', list(names))
    if not chosen:
        node.fail('streams', 'at least one stream name', chosen)
    indices = []
    for name in chosen:
        if name not in names:
            node.fail('streams', f'names of demand.inflow streams ({", ".join(names)})',
                      name)
        indices.append(names.index(name))
    node.finish()
    return KeepAirborne(aircraft=aircraft, streams=tuple(indices))


def planner_parameter_names(method: str) -> tuple[str, ...]:
    """The keyword parameters ``make_planner(method, airspace, **params)`` accepts."""
    from uam_guidance import planner as planners
    classes: dict[str, type] = {'fast': planners.FastPlanner,
                                'exhaustive': planners.ExhaustivePlanner}
    if method not in classes:
        return ()               # 'direct' takes none
    parameters = inspect.signature(classes[method]).parameters
    return tuple(name for name in parameters if name != 'airspace')


def _guidance(node: _Node, strategy: str) -> GuidanceParams:
    planner = node.get('planner', 'str', 'fast', choices=('direct', 'fast', 'exhaustive'))
    period = node.get('replan_period_s', 'float', 60.0, exclusive_minimum=0.0)
    on_new = node.get('replan_on_new_flights', 'bool', True)
    params_node = node.sub('planner_params')
    # The exhaustive strategy runs the exhaustive planner whatever planner says.
    method = 'exhaustive' if strategy == 'exhaustive' else planner
    accepted = planner_parameter_names(method)
    params = {}
    for key in list(params_node.value):
        if not isinstance(key, str) or key not in accepted or key not in PLANNER_PARAMS:
            params_node.fail(str(key), f'a parameter of the {method!r} planner (one of: '
                             f'{", ".join(accepted) or "none"})', show_got=False)
        kind, low, high = PLANNER_PARAMS[key]
        params[key] = params_node.get(key, kind, minimum=low, maximum=high)
    params_node.finish()
    scope = node.get('replan_scope', 'str', 'all', choices=REPLAN_SCOPES)
    affected = node.get('affected_by_new_flights', 'bool', False)
    commitments = node.get('keep_tube_commitments', 'bool', True)
    prefetch_lead = node.get('prefetch_lead_s', 'float', 10.0, minimum=0.0, maximum=3600.0)
    if scope == 'incremental' and planner != 'fast':
        node.fail('replan_scope', "'all' with a planner other than 'fast'", scope)
    node.finish()
    return GuidanceParams(planner=planner, replan_period_s=period, replan_on_new_flights=on_new,
                          planner_params=tuple(sorted(params.items())), replan_scope=scope,
                          affected_by_new_flights=affected, keep_tube_commitments=commitments,
                          prefetch_lead_s=prefetch_lead)


def _closures(nodes: list[_Node], airspace: Airspace) -> tuple[Closure, ...]:
    out = []
    for node in nodes:
        regions = node.get('regions', 'list')
        if not regions:
            node.fail('regions', 'at least one region id to close', regions)
        for region in regions:
            if isinstance(region, bool) or not isinstance(region, int) \
                    or not 0 <= region < airspace.n_regions:
                node.fail('regions', f'region ids in 0..{airspace.n_regions - 1}', regions)
        start = node.get('start_s', 'float', 0.0, minimum=0.0)
        end = node.get('end_s', 'float', math.inf)
        if not end > start:
            node.fail('end_s', f'a time after start_s = {start}', end)
        subcells = node.get('subcells', 'list', None)
        if subcells is not None and any(isinstance(c, bool) or not isinstance(c, int)
                                        or not 0 <= c <= 5 for c in subcells):
            node.fail('subcells', 'sub-cell indices 0..5 (or null for whole hexagons)', subcells)
        node.finish()
        out.append(Closure(region_ids=tuple(regions), start_s=start, end_s=end,
                           subcells=None if subcells is None else tuple(subcells)))
    return tuple(out)


def scenario_from_dict(data: Any, source: str = '<dict>') -> Scenario:
    """Validate a scenario dictionary (the YAML's content) and build the Scenario.

    Args:
        data: the parsed mapping.
        source: a name for error messages (the file path).

    Raises:
        ScenarioError naming ``source``, the dotted key and what was expected.
    """
    if not isinstance(data, dict):
        raise ScenarioError(f'{source}: <top level>: expected a mapping, '
                            f'got {type(data).__name__}')
    raw = copy.deepcopy(data)
    top = _Node(data, '', source)
    default_name = pathlib.Path(source.strip('<>')).stem or 'scenario'
    name = top.get('name', 'str', default_name)
    if not _NAME.fullmatch(name):
        top.fail('name', 'a name of letters, digits, _ . - (at most 100, not starting with . '
                 'or -): it names the run directory', name)
    description = top.get('description', 'str', '')
    seed = top.get('seed', 'int', minimum=0, maximum=MAX_SEED)
    dt_s = top.get('dt_s', 'float', 1.0, minimum=MIN_DT_S, maximum=MAX_DT_S)
    duration_s = top.get('duration_s', 'float', exclusive_minimum=0.0)
    dim = top.get('dim', 'int', choices=(2, 3))
    strategy = top.get('strategy', 'str', 'guidance', choices=STRATEGIES)
    stop = top.get('stop_when_all_arrived', 'bool', True)
    record = top.get('record_trajectories', 'bool', True)
    energy_model = top.get('energy_model', 'str', 'safadi', choices=ENERGY_MODELS)
    charges_waiting = top.get('energy_charges_waiting', 'bool', True)
    airspace_config = _airspace(top.sub('airspace'))
    airspace = Airspace(airspace_config)
    if dim == 2 and (airspace.n_layers != 1
                     or airspace.layer_z_min_m[0] != airspace.layer_z_max_m[0]):
        top.fail('dim', '3 for an airspace with several layers or a band of altitudes '
                 '(dim 2 flies one flat layer)', dim)
    aircraft = _aircraft(top.sub('aircraft'), dt_s)
    if airspace_config.region_radius_m < aircraft.orca.safety_radius_m:
        top.fail('airspace.region_radius_m', f'a region radius >= the safety radius '
                 f'aircraft.safety_radius_m = {aircraft.orca.safety_radius_m:g} m (a region '
                 'smaller than one aircraft)', airspace_config.region_radius_m)
    demand = _demand(top.sub('demand', required=True), airspace, dim, duration_s,
                     aircraft.orca.safety_radius_m, aircraft.arrival_radius_m)
    guidance = _guidance(top.sub('guidance'), strategy)
    closures = _closures(top.items('closures'), airspace)
    measure = top.sub('measurement')
    centre = measure.vector('centre_m', 2, (0.0, 0.0))
    radius = measure.get('radius_m', 'float', 400.0, exclusive_minimum=0.0)
    measure.finish()
    metrics = top.sub('metrics')
    window = metrics.get('window_s', 'float', 60.0, exclusive_minimum=0.0)
    completion: tuple[float, float] | None = None
    window_pair = metrics.vector('completion_window_s', 2, None)
    if window_pair is not None:
        if not 0.0 <= window_pair[0] < window_pair[1] <= duration_s:
            metrics.fail('completion_window_s', f'[t0, t1] with 0 <= t0 < t1 <= duration_s '
                         f'({duration_s:g})', list(window_pair))
        completion = (window_pair[0], window_pair[1])
    metrics.finish()
    limits_node = top.sub('limits')
    defaults = Limits()
    limits = Limits(**{key: limits_node.get(key, 'float', getattr(defaults, key),
                                            exclusive_minimum=0.0, maximum=1e15)
                       for key in defaults.__dataclass_fields__})
    limits_node.finish()
    top.finish()
    scenario = Scenario(name=name, source=source, seed=seed, dt_s=dt_s, duration_s=duration_s,
                        dim=dim, strategy=strategy, airspace=airspace_config, aircraft=aircraft,
                        demand=demand, guidance=guidance, closures=closures,
                        energy_model=energy_model, measurement=MeasurementCircle(centre, radius),
                        metrics_window_s=window, energy_charges_waiting=charges_waiting,
                        completion_window_s=completion, stop_when_all_arrived=stop,
                        record_trajectories=record, description=description, limits=limits,
                        raw=raw)
    check_run_cost(scenario, airspace)
    return scenario


def expected_departures(spec: InflowSpec, duration_s: float) -> float:
    """Mean number of flights a stream departs within [0, duration_s]."""
    if spec.count is not None:
        t0, t1 = spec.departure_window_s
        if t1 <= t0:
            return float(spec.count) if t0 <= duration_s else 0.0
        return float(spec.count) * min(1.0, max(0.0, (duration_s - t0) / (t1 - t0)))
    times = np.array([k[0] for k in spec.profile], dtype=float)
    rates = np.array([k[1] for k in spec.profile], dtype=float)
    if duration_s <= times[0]:
        return 0.0
    if duration_s < times[-1]:
        keep = times < duration_s
        rates = np.append(rates[keep], np.interp(duration_s, times, rates))
        times = np.append(times[keep], duration_s)
    return float(np.sum(np.diff(times) * 0.5 * (rates[1:] + rates[:-1])))


def estimate_run_cost(scenario: Scenario, airspace: Airspace | None = None) -> RunCost:
    """What running the scenario costs, estimated from its parameters alone (no demand drawn).

    A mean trip is taken as twice the mean straight origin-destination distance at the
    maximum speed (for detours and slow-downs); for endpoint sets too large to compare pair by
    pair, the diameter of the airspace.
    """
    airspace = airspace if airspace is not None else Airspace(scenario.airspace)
    steps = scenario.n_steps
    speed = scenario.aircraft.orca.max_speed_mps
    diameter = float(np.ptp(airspace.centres[:, 0]) + 2 * airspace.region_radius_m)
    flights = 0.0
    aircraft_steps = 0.0
    for spec in scenario.demand.inflow:
        extent = _trip_extent_m(spec.origin, spec.destination, airspace)
        distance = max(spec.min_trip_m, diameter if extent is None else extent[0])
        trip_steps = min(float(steps), 2.0 * distance / speed / scenario.dt_s + 1.0)
        expected = expected_departures(spec, scenario.duration_s)
        flights += expected
        aircraft_steps += expected * trip_steps
    for flight in scenario.demand.flights:
        if flight.departure_s <= scenario.duration_s:
            distance = float(np.linalg.norm(np.subtract(flight.destination_m, flight.origin_m)))
            flights += 1.0
            aircraft_steps += min(float(steps), 2.0 * distance / speed / scenario.dt_s + 1.0)
    keep = scenario.demand.keep_airborne
    if keep is not None:
        # The refills hold the fleet at its size for the whole run: about one flight per
        # mean trip per aircraft kept airborne.
        trip_steps = 2.0 * diameter / 3.0 / speed / scenario.dt_s + 1.0
        aircraft_steps = max(aircraft_steps, keep.aircraft * float(steps))
        flights = max(flights, keep.aircraft * (1.0 + float(steps) / trip_steps))
    trip = aircraft_steps / flights if flights else 0.0
    return RunCost(steps=steps, flights=flights, trip_steps=trip, aircraft_steps=aircraft_steps)


def check_run_cost(scenario: Scenario, airspace: Airspace | None = None) -> RunCost:
    """The run's cost estimate; ScenarioError when it exceeds the scenario's ``limits``."""
    cost = estimate_run_cost(scenario, airspace)
    limits = scenario.limits
    advice = ('; raise limits.{key} in the scenario (or pass uam run --max-aircraft-steps) to '
              'run it anyway')
    if cost.steps > limits.max_steps:
        raise ScenarioError(
            f'{scenario.source}: duration_s / dt_s: {cost.steps:.3g} steps '
            f'({scenario.duration_s:g} s / {scenario.dt_s:g} s) exceed limits.max_steps = '
            f'{limits.max_steps:.3g}' + advice.format(key='max_steps'))
    if cost.flights > limits.max_flights:
        raise ScenarioError(
            f'{scenario.source}: demand: about {cost.flights:.3g} flights exceed '
            f'limits.max_flights = {limits.max_flights:.3g}' + advice.format(key='max_flights'))
    if cost.aircraft_steps > limits.max_aircraft_steps:
        raise ScenarioError(
            f'{scenario.source}: demand: about {cost.aircraft_steps:.3g} aircraft-steps '
            f'({cost.flights:.3g} flights x {cost.trip_steps:.3g} steps each) exceed '
            f'limits.max_aircraft_steps = {limits.max_aircraft_steps:.3g} (hours of computing)'
            + advice.format(key='max_aircraft_steps'))
    return cost


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario YAML file.

    Raises:
        ScenarioError naming the file, the key and what was expected (also for a missing file
        or invalid YAML).
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        raise ScenarioError(f'{path}: cannot read the scenario file ({error.strerror})') from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)       # noqa: S506 (a SafeLoader)
    except _DuplicateKey as duplicate:
        raise ScenarioError(f'{path}: line {duplicate.line}: duplicate key {duplicate.key!r} '
                            '(YAML would keep only the last value)') from None
    except yaml.YAMLError as error:
        message = ' '.join(str(error).split())
        raise ScenarioError(f'{path}: not valid YAML: {message}') from None
    except RecursionError:
        raise ScenarioError(f'{path}: not valid YAML: nested too deeply') from None
    return scenario_from_dict(data, source=str(path))


class _DuplicateKey(Exception):
    def __init__(self, key: Any, line: int):
        super().__init__(key, line)
        self.key = key
        self.line = line


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a mapping with the same key twice."""

    def construct_mapping(self, node: Any, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _value in node.value:
            if key_node.tag == 'tag:yaml.org,2002:merge':
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                continue            # an unhashable key: construct_mapping reports it
            if duplicate:
                raise _DuplicateKey(key, key_node.start_mark.line + 1)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _set_dotted(data: dict, dotted: str, value: Any, source: str) -> None:
    keys = dotted.split('.')
    node = data
    for depth, key in enumerate(keys[:-1]):
        if isinstance(node, list):
            try:
                node = node[int(key)]
                continue
            except (ValueError, IndexError):
                raise ScenarioError(f'{source}: override {dotted!r}: no item {key!r} in '
                                    f'{".".join(keys[:depth]) or "<top level>"}') from None
        node = node.setdefault(key, {})
        if not isinstance(node, (dict, list)):
            raise ScenarioError(f'{source}: override {dotted!r}: {key!r} is not a mapping')
    node[keys[-1]] = value


def with_overrides(scenario: Scenario, overrides: dict[str, Any]) -> Scenario:
    """A copy of the scenario with keys replaced, re-validated.

    Args:
        scenario: the base scenario.
        overrides: {dotted key: value}, e.g. {'strategy': 'baseline', 'seed': 3,
            'guidance.replan_period_s': 30.0}. A value of None leaves the key unchanged.

    Raises:
        ScenarioError as ``scenario_from_dict``.
    """
    data = scenario.to_dict()
    for dotted, value in overrides.items():
        if value is not None:
            _set_dotted(data, dotted, value, scenario.source)
    return scenario_from_dict(data, source=scenario.source)
