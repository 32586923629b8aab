"""Multi-layer hexagonal regional airspace network (paper section 2.1).

Geometry (frame ``airspace``: ENU, x east, y north, z up, metres):

* Hexagons are *pointy-top*: neighbouring centres lie at bearings 0, 60, ..., 300 degrees
  (counter-clockwise from east), ``sqrt(3) * R`` apart, where R is the circumradius.
  Vertex k of a hexagon lies at angle ``60 k - 30`` degrees, at distance R from the centre.
* Region numbering (the paper's): per layer, region 0 is the centre hexagon, then ring 1
  (ids 1..6), ring 2 (7..18), ...; each ring starts with the hexagon due east of the centre
  (+x) and goes counter-clockwise. Layer j's ids are offset by ``j * regions_per_layer``.
* Sub-cells: each hexagon is split into 6 triangles between its centre and one edge.
  Sub-cell s is the triangle (centre, vertex s, vertex s+1), i.e. between the angles
  ``60 s - 30`` and ``60 s + 30`` degrees; it faces the neighbour in direction ``60 s``
  (sub-cell s of a region borders sub-cell ``(s + 3) % 6`` of that neighbour).

Locating an aircraft (``region_of``): the layer whose altitude band contains z, then the nearest
region centre of that layer, provided the point lies inside that hexagon. The nearest centre is
found in O(1) per point (axial cube rounding on the lattice, then the hexagon found and its 6
neighbours compared by distance, so the tie rules below hold exactly as for a search over every
centre). Hexagons and bands are
closed sets, compared with a tolerance of ``BOUNDARY_TOL_M``; ties are resolved as follows:

* a point equidistant (within the tolerance) from several centres of its layer belongs to the
  lowest region id among them (edges and vertices shared by regions);
* a point on the outer boundary of the network belongs to the region it bounds (inside);
* a z on the shared edge of two touching bands belongs to the lower layer (lowest index);
* a point further than the tolerance outside every hexagon or every band is -1.

Sub-cell ties (``subcell_of``): a point on the ray between sub-cells s-1 and s belongs to s (the
counter-clockwise one, i.e. angle intervals are half-open ``[60 s - 30, 60 s + 30)``); the
centre point itself belongs to sub-cell 0.
"""

import copy
from dataclasses import dataclass
import math

import networkx as nx
import numpy as np
import numpy.typing as npt

BOUNDARY_TOL_M = 1e-6
"""Distance tolerance of the point-location tests [m] (ties at edges, vertices and band edges)."""

SQRT3 = math.sqrt(3.0)

# Axial lattice steps of the 6 neighbour directions (0, 60, ..., 300 degrees).
_AXIAL_DIRS = ((1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1))

# Paper Table 2: critical density K_cr [aircraft/km^2] by layer band height [m]
# (z = 500 m: 2D; z in [450, 550] m; z in [400, 600] m).
TABLE2_BAND_HEIGHT_M = np.array([0.0, 100.0, 200.0])
TABLE2_CRITICAL_DENSITY_PER_KM2 = np.array([13.67, 27.66, 40.75])


def critical_density_per_km2(band_height_m: float) -> float:
    """Critical density K_cr of a layer from the paper's Table 2.

    Linear interpolation in the band height between the table's rows (0, 100, 200 m), and linear
    extrapolation with the last segment's slope above 200 m (the paper reads a taller band as a
    stack of thinner ones).

    Args:
        band_height_m: z_max - z_min of the layer [m], >= 0.

    Returns:
        K_cr [aircraft/km^2].
    """
    h = float(band_height_m)
    if h <= TABLE2_BAND_HEIGHT_M[-1]:
        return float(np.interp(h, TABLE2_BAND_HEIGHT_M, TABLE2_CRITICAL_DENSITY_PER_KM2))
    slope = ((TABLE2_CRITICAL_DENSITY_PER_KM2[-1] - TABLE2_CRITICAL_DENSITY_PER_KM2[-2])
             / (TABLE2_BAND_HEIGHT_M[-1] - TABLE2_BAND_HEIGHT_M[-2]))
    return float(TABLE2_CRITICAL_DENSITY_PER_KM2[-1] + slope * (h - TABLE2_BAND_HEIGHT_M[-1]))


def hexagon_area_m2(region_radius_m: float) -> float:
    """Area of a regular hexagon of circumradius R: 3 sqrt(3) / 2 R^2 [m^2]."""
    return 1.5 * SQRT3 * region_radius_m ** 2


def ring_axial_coordinates(rings: int) -> list[tuple[int, int]]:
    """Axial lattice coordinates of one layer's regions in the paper's numbering.

    Args:
        rings: number of rings around the centre hexagon.

    Returns:
        List of (q, r) with index = region id within the layer; the Cartesian centre is
        ``sqrt(3) R (q e0 + r e60)`` with e0 = (1, 0), e60 = (1/2, sqrt(3)/2).
    """
    cells = [(0, 0)]
    for k in range(1, rings + 1):
        q, r = k * _AXIAL_DIRS[0][0], k * _AXIAL_DIRS[0][1]
        for d in (2, 3, 4, 5, 0, 1):
            for _ in range(k):
                cells.append((q, r))
                q, r = q + _AXIAL_DIRS[d][0], r + _AXIAL_DIRS[d][1]
    return cells


@dataclass(frozen=True)
class LayerConfig:
    """One airspace layer.

    Attributes:
        z_m: reference altitude of the layer; region centroids lie here [m].
        z_min_m: lower edge of the layer's band [m] (== z_m for a 2D layer).
        z_max_m: upper edge of the layer's band [m].
    """

    z_m: float
    z_min_m: float
    z_max_m: float

    def __post_init__(self) -> None:
        for name in ('z_m', 'z_min_m', 'z_max_m'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f'LayerConfig.{name} must be finite, got {getattr(self, name)!r}')
        if not self.z_min_m <= self.z_m <= self.z_max_m:
            raise ValueError(f'LayerConfig needs z_min_m <= z_m <= z_max_m, got '
                             f'{self.z_min_m} <= {self.z_m} <= {self.z_max_m}')


@dataclass(frozen=True)
class AirspaceConfig:
    """Configuration of the multi-layer hexagonal network; validates itself.

    Attributes:
        rings: rings around the centre hexagon; 1 + 3 rings (rings + 1) regions per layer.
        region_radius_m: hexagon circumradius R [m]; neighbouring centres sqrt(3) R apart.
        layers: the layers, in ascending altitude, bands not overlapping (they may touch).
        tubes: vertical tubes as pairs of region ids in two different layers.
        critical_accumulation: N_cr of every region [aircraft]; None derives it per layer from
            the paper's Table 2 (critical density of the layer's band height x hexagon area).
        max_speed_mps: V_max of the speed rule (eq. 3) [m/s].
    """

    rings: int = 2
    region_radius_m: float = 250.0
    layers: tuple[LayerConfig, ...] = (LayerConfig(500.0, 500.0, 500.0),)
    tubes: tuple[tuple[int, int], ...] = ()
    critical_accumulation: float | None = None
    max_speed_mps: float = 20.0

    def __post_init__(self) -> None:
        if isinstance(self.rings, bool) or not isinstance(self.rings, (int, np.integer)) \
                or self.rings < 0:
            raise ValueError(f'AirspaceConfig.rings must be an integer >= 0, got {self.rings!r}')
        if not (math.isfinite(self.region_radius_m) and self.region_radius_m > 0):
            raise ValueError('AirspaceConfig.region_radius_m must be finite and > 0, got '
                             f'{self.region_radius_m!r}')
        if not (math.isfinite(self.max_speed_mps) and self.max_speed_mps > 0):
            raise ValueError('AirspaceConfig.max_speed_mps must be finite and > 0, got '
                             f'{self.max_speed_mps!r}')
        if self.critical_accumulation is not None and not (
                math.isfinite(self.critical_accumulation) and self.critical_accumulation >= 0):
            raise ValueError('AirspaceConfig.critical_accumulation must be None or finite and '
                             f'>= 0, got {self.critical_accumulation!r}')
        layers = tuple(self.layers)
        if not layers:
            raise ValueError('AirspaceConfig.layers must hold at least one LayerConfig')
        for j, layer in enumerate(layers):
            if not isinstance(layer, LayerConfig):
                raise ValueError(f'AirspaceConfig.layers[{j}] must be a LayerConfig, got '
                                 f'{type(layer).__name__}')
        for j in range(1, len(layers)):
            if layers[j].z_min_m < layers[j - 1].z_max_m:
                raise ValueError(
                    f'AirspaceConfig.layers must be in ascending altitude with bands not '
                    f'overlapping: layer {j} starts at {layers[j].z_min_m} m below the top '
                    f'{layers[j - 1].z_max_m} m of layer {j - 1}')
        per_layer = 1 + 3 * self.rings * (self.rings + 1)
        n_total = per_layer * len(layers)
        seen = set()
        for t, tube in enumerate(self.tubes):
            if len(tube) != 2:
                raise ValueError(f'AirspaceConfig.tubes[{t}] must be a pair of region ids, '
                                 f'got {tube!r}')
            a, b = int(tube[0]), int(tube[1])
            for rid in (a, b):
                if not 0 <= rid < n_total:
                    raise ValueError(f'AirspaceConfig.tubes[{t}] = {tube!r}: region id {rid} '
                                     f'outside 0..{n_total - 1}')
            if a // per_layer == b // per_layer:
                raise ValueError(f'AirspaceConfig.tubes[{t}] = {tube!r} joins two regions of '
                                 f'the same layer; a tube joins two layers')
            key = (min(a, b), max(a, b))
            if key in seen:
                raise ValueError(f'AirspaceConfig.tubes[{t}] = {tube!r} is given twice')
            seen.add(key)

    @property
    def regions_per_layer(self) -> int:
        """1 + 3 rings (rings + 1)."""
        return 1 + 3 * self.rings * (self.rings + 1)

    @staticmethod
    def two_layer(band_half_height_m: float = 0.0) -> 'AirspaceConfig':
        """The paper's two-layer network: layers at z = 400 and 600 m, tubes R10-R29, R16-R35.

        Args:
            band_half_height_m: half height of each layer's band [m]; 0 = 2D layers.
        """
        h = float(band_half_height_m)
        return AirspaceConfig(layers=(LayerConfig(400.0, 400.0 - h, 400.0 + h),
                                      LayerConfig(600.0, 600.0 - h, 600.0 + h)),
                              tubes=((10, 29), (16, 35)))

    @staticmethod
    def from_dict(data: dict) -> 'AirspaceConfig':
        """Build from a plain mapping (e.g. YAML): keys are the field names; layers as mappings
        with z_m and optional z_min_m / z_max_m (default z_m); tubes as pairs.

        Raises:
            ValueError naming an unknown key or a malformed entry.
        """
        known = {'rings', 'region_radius_m', 'layers', 'tubes', 'critical_accumulation',
                 'max_speed_mps'}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f'airspace config: unknown key(s) {sorted(unknown)}; known: '
                             f'{sorted(known)}')
        kwargs = {k: v for k, v in data.items() if k not in ('layers', 'tubes')}
        if 'layers' in data:
            layers = []
            for j, entry in enumerate(data['layers']):
                if not isinstance(entry, dict) or 'z_m' not in entry:
                    raise ValueError(f'airspace config: layers[{j}] must be a mapping with z_m')
                extra = set(entry) - {'z_m', 'z_min_m', 'z_max_m'}
                if extra:
                    raise ValueError(f'airspace config: layers[{j}] unknown key(s) '
                                     f'{sorted(extra)}')
                z = float(entry['z_m'])
                layers.append(LayerConfig(z, float(entry.get('z_min_m', z)),
                                          float(entry.get('z_max_m', z))))
            kwargs['layers'] = tuple(layers)
        if 'tubes' in data:
            kwargs['tubes'] = tuple((int(a), int(b)) for a, b in data['tubes'])
        for key in ('region_radius_m', 'max_speed_mps'):
            if key in kwargs:
                kwargs[key] = float(kwargs[key])
        if kwargs.get('critical_accumulation') is not None:
            kwargs['critical_accumulation'] = float(kwargs['critical_accumulation'])
        return AirspaceConfig(**kwargs)


@dataclass
class _Status:
    closed_regions: np.ndarray
    closed_subcells: np.ndarray
    critical_accumulation: np.ndarray
    version: int = 0


class Airspace:
    """The hexagonal regional network: geometry, graph, point location and dynamic status.

    Attributes:
        config: the configuration.
        n_regions: total number of regions R (all layers).
        n_layers: number of layers L.
        regions_per_layer: regions in one layer.
        region_radius_m: hexagon circumradius R [m].
        apothem_m: centre-to-edge distance sqrt(3)/2 R [m].
        deep_inside_m: apothem_m less 1 mm [m]: a point closer than this to a centre along all
            three edge normals (any point within this distance of it) is in that region and no
            other is within BOUNDARY_TOL_M of being nearer, so it needs no tie rule.
        neighbour_distance_m: distance of adjacent centres sqrt(3) R [m].
        region_area_m2: hexagon area [m^2].
        centres: (R, 3) region centroids [m]; region id = row index.
        region_layer: (R,) layer index of each region.
        region_ring: (R,) ring index of each region within its layer (0 = centre).
        layer_z_m, layer_z_min_m, layer_z_max_m: (L,) reference altitude and band edges [m].
        neighbour_table: (R, 6) id of the neighbour in direction 60 s in the same layer, -1 none.
        tube_pairs: (T, 2) region ids joined by vertical tubes.
        graph: networkx.Graph of the static topology (adjacency within layers and tubes); edge
            attribute 'weight' = centroid distance [m], 'tube' = bool; node attributes 'layer'
            and 'centre'. Closures are not applied to it: they live in the status arrays.
        max_speed_mps: (R,) V_max of every region [m/s].
        subcell_centroids: (R, 6, 3) centroids of the sub-cells [m] (at the layer's z_m).
        critical_accumulation: (R,) current N_cr per region [aircraft].
        closed_regions: (R,) bool, closed_subcells: (R, 6) bool (current no-fly status).
        status_version: bumped at every change of the status.
    """

    def __init__(self, config: AirspaceConfig):
        if not isinstance(config, AirspaceConfig):
            raise ValueError(f'Airspace needs an AirspaceConfig, got {type(config).__name__}')
        self.config = config
        self.region_radius_m = float(config.region_radius_m)
        self.apothem_m = 0.5 * SQRT3 * self.region_radius_m
        self.deep_inside_m = self.apothem_m - 1e-3
        self.neighbour_distance_m = SQRT3 * self.region_radius_m
        self.region_area_m2 = hexagon_area_m2(self.region_radius_m)
        self.n_layers = len(config.layers)
        self.regions_per_layer = config.regions_per_layer
        self.n_regions = self.regions_per_layer * self.n_layers
        self.layer_z_m = np.array([lay.z_m for lay in config.layers], dtype=float)
        self.layer_z_min_m = np.array([lay.z_min_m for lay in config.layers], dtype=float)
        self.layer_z_max_m = np.array([lay.z_max_m for lay in config.layers], dtype=float)

        axial = ring_axial_coordinates(config.rings)
        index_of = {qr: i for i, qr in enumerate(axial)}
        d = self.neighbour_distance_m
        xy = np.array([[d * (q + 0.5 * r), d * (0.5 * SQRT3 * r)] for q, r in axial])
        ring = np.array([max(abs(q), abs(r), abs(q + r)) for q, r in axial], dtype=np.int64)
        per = self.regions_per_layer
        self.centres = np.zeros((self.n_regions, 3))
        self.region_layer = np.repeat(np.arange(self.n_layers, dtype=np.int64), per)
        self.region_ring = np.tile(ring, self.n_layers)
        for j in range(self.n_layers):
            self.centres[j * per:(j + 1) * per, :2] = xy
            self.centres[j * per:(j + 1) * per, 2] = self.layer_z_m[j]

        self.neighbour_table = np.full((self.n_regions, 6), -1, dtype=np.int64)
        for i, (q, r) in enumerate(axial):
            for s, (dq, dr) in enumerate(_AXIAL_DIRS):
                k = index_of.get((q + dq, r + dr))
                if k is not None:
                    for j in range(self.n_layers):
                        self.neighbour_table[j * per + i, s] = j * per + k
        # Axial lookup table (layer-0 ids), padded by 2 rings so that the 6 neighbours of a
        # lattice hexagon just outside the network still index it (as -1).
        self._axial_margin = config.rings + 2
        width = 2 * self._axial_margin + 1
        self._axial_index = np.full((width, width), -1, dtype=np.int64)
        for i, (q, r) in enumerate(axial):
            self._axial_index[q + self._axial_margin, r + self._axial_margin] = i
        self._cand_dq = np.array([0] + [dq for dq, _ in _AXIAL_DIRS], dtype=np.int64)
        self._cand_dr = np.array([0] + [dr for _, dr in _AXIAL_DIRS], dtype=np.int64)
        self.tube_pairs = np.array([(int(a), int(b)) for a, b in config.tubes],
                                   dtype=np.int64).reshape(-1, 2)

        self.graph = nx.Graph()
        self.graph.add_nodes_from(
            (rid, {'layer': layer, 'centre': tuple(centre)})
            for rid, (layer, centre) in enumerate(zip(self.region_layer.tolist(), self.centres)))
        # Each adjacency once (lower id first), in the order of the rows and directions.
        rows, sides = np.nonzero(self.neighbour_table > np.arange(self.n_regions)[:, None])
        self.graph.add_edges_from(zip(rows.tolist(), self.neighbour_table[rows, sides].tolist()),
                                  weight=d, tube=False)
        for a, b in self.tube_pairs:
            w = float(np.linalg.norm(self.centres[a] - self.centres[b]))
            self.graph.add_edge(int(a), int(b), weight=w, tube=True)

        angles = np.deg2rad(60.0 * np.arange(6))
        self.direction_unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (6, 2)
        vertex_angles = np.deg2rad(60.0 * np.arange(6) - 30.0)
        self._vertex_offsets = self.region_radius_m * np.stack(
            [np.cos(vertex_angles), np.sin(vertex_angles)], axis=1)              # (6, 2)
        self.subcell_centroids = np.repeat(self.centres[:, None, :], 6, axis=1).copy()
        self.subcell_centroids[:, :, :2] += (self.region_radius_m / SQRT3) * self.direction_unit

        # Plain-Python copies for the scalar point test (contains_point).
        self._layer_z_min_list = self.layer_z_min_m.tolist()
        self._layer_z_max_list = self.layer_z_max_m.tolist()
        self._centre_xy_list = [tuple(c) for c in self.centres[:per, :2].tolist()]
        self._cand_dq_list = self._cand_dq.tolist()
        self._cand_dr_list = self._cand_dr.tolist()
        self._edge_normals_list = [tuple(u) for u in self.direction_unit[:3].tolist()]
        self._axial_dict = index_of
        self.max_speed_mps = np.full(self.n_regions, float(config.max_speed_mps))
        self.default_critical_accumulation = self._derived_critical_accumulation()
        self._status = _Status(closed_regions=np.zeros(self.n_regions, dtype=bool),
                               closed_subcells=np.zeros((self.n_regions, 6), dtype=bool),
                               critical_accumulation=self.default_critical_accumulation.copy())

    # ------------------------------------------------------------------ derived constants
    def _derived_critical_accumulation(self) -> np.ndarray:
        if self.config.critical_accumulation is not None:
            return np.full(self.n_regions, float(self.config.critical_accumulation))
        area_km2 = self.region_area_m2 / 1e6
        per_layer = np.array([critical_density_per_km2(hi - lo) * area_km2
                              for lo, hi in zip(self.layer_z_min_m, self.layer_z_max_m)])
        return per_layer[self.region_layer]

    # ------------------------------------------------------------------ status
    @property
    def closed_regions(self) -> np.ndarray:
        """(R,) bool: regions closed as a whole (read-only view)."""
        view = self._status.closed_regions.view()
        view.flags.writeable = False
        return view

    @property
    def closed_subcells(self) -> np.ndarray:
        """(R, 6) bool: closed triangular sub-cells (read-only view)."""
        view = self._status.closed_subcells.view()
        view.flags.writeable = False
        return view

    @property
    def critical_accumulation(self) -> np.ndarray:
        """(R,) current N_cr per region [aircraft] (read-only view)."""
        view = self._status.critical_accumulation.view()
        view.flags.writeable = False
        return view

    @property
    def status_version(self) -> int:
        """Bumped at every change of closures or capacities."""
        return self._status.version

    def snapshot(self) -> 'Airspace':
        """A copy whose status (closures, capacities, version) is frozen at this moment.

        The geometry and the graph are shared (never modified); the status arrays are copied,
        so a planner working on the snapshot in another thread sees one consistent status while
        the live airspace changes.
        """
        view = copy.copy(self)
        view._status = _Status(closed_regions=self._status.closed_regions.copy(),
                               closed_subcells=self._status.closed_subcells.copy(),
                               critical_accumulation=self._status.critical_accumulation.copy(),
                               version=self._status.version)
        return view

    def _region_ids(self, region_ids: npt.ArrayLike, what: str) -> np.ndarray:
        ids = np.atleast_1d(np.asarray(region_ids))
        if ids.size and (ids.dtype.kind not in 'iu' or ids.min() < 0
                         or ids.max() >= self.n_regions):
            raise ValueError(f'{what}: region ids must be integers in 0..{self.n_regions - 1}, '
                             f'got {ids.tolist()}')
        return ids.astype(np.int64)

    def set_region_closed(self, region_ids: npt.ArrayLike, closed: bool = True) -> None:
        """Close (no-fly zone) or reopen whole hexagons; bumps status_version on a change."""
        ids = self._region_ids(region_ids, 'set_region_closed')
        if np.any(self._status.closed_regions[ids] != bool(closed)):
            self._status.closed_regions[ids] = bool(closed)
            self._status.version += 1

    def set_subcells_closed(self, region_id: int, subcells: npt.ArrayLike,
                            closed: bool = True) -> None:
        """Close or reopen triangular sub-cells 0..5 of one hexagon; bumps status_version."""
        rid = int(self._region_ids(region_id, 'set_subcells_closed')[0])
        cells = np.atleast_1d(np.asarray(subcells))
        if cells.size and (cells.dtype.kind not in 'iu' or cells.min() < 0 or cells.max() > 5):
            raise ValueError(f'set_subcells_closed: sub-cells of region {rid} must be integers '
                             f'in 0..5, got {cells.tolist()}')
        cells = cells.astype(np.int64)
        if np.any(self._status.closed_subcells[rid, cells] != bool(closed)):
            self._status.closed_subcells[rid, cells] = bool(closed)
            self._status.version += 1

    def set_critical_accumulation(self, region_ids: npt.ArrayLike, value: float) -> None:
        """Set N_cr [aircraft] of regions (capacity); bumps status_version on a change."""
        ids = self._region_ids(region_ids, 'set_critical_accumulation')
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f'set_critical_accumulation: value must be finite and >= 0, got '
                             f'{value!r}')
        if np.any(self._status.critical_accumulation[ids] != value):
            self._status.critical_accumulation[ids] = value
            self._status.version += 1

    def region_blocked(self) -> np.ndarray:
        """(R,) bool: closed as a whole, or every sub-cell closed."""
        return self._status.closed_regions | self._status.closed_subcells.all(axis=1)

    def region_partial(self) -> np.ndarray:
        """(R,) bool: open, with some (not all) sub-cells closed."""
        some = self._status.closed_subcells.any(axis=1)
        return some & ~self.region_blocked()

    # ------------------------------------------------------------------ geometry helpers
    def hexagon_vertices(self, region_id: int) -> np.ndarray:
        """(6, 3) vertices of a region's hexagon [m], vertex k at angle 60 k - 30 degrees."""
        rid = int(self._region_ids(region_id, 'hexagon_vertices')[0])
        out = np.empty((6, 3))
        out[:, :2] = self.centres[rid, :2] + self._vertex_offsets
        out[:, 2] = self.centres[rid, 2]
        return out

    def subcell_vertices(self, region_id: int, subcell: int) -> np.ndarray:
        """(3, 3) triangle (centre, vertex s, vertex s+1) of sub-cell s of a region [m]."""
        if not 0 <= int(subcell) <= 5:
            raise ValueError(f'subcell_vertices: sub-cell must be 0..5, got {subcell!r}')
        hexv = self.hexagon_vertices(region_id)
        s = int(subcell)
        return np.stack([self.centres[int(region_id)], hexv[s], hexv[(s + 1) % 6]])

    # ------------------------------------------------------------------ point location
    @staticmethod
    def _as_points(positions: npt.ArrayLike) -> np.ndarray:
        pts = np.asarray(positions, dtype=float)
        if pts.ndim == 1:
            pts = pts.reshape(1, -1)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f'positions must have shape (N, 3), got {np.shape(positions)}')
        return pts

    def layer_of(self, z_m: npt.ArrayLike) -> np.ndarray:
        """Layer whose band holds each altitude.

        Args:
            z_m: (N,) altitudes [m].

        Returns:
            (N,) int64 layer index, -1 in no band (NaN included); touching bands: lower layer.
        """
        z = np.atleast_1d(np.asarray(z_m, dtype=float))
        inside = ((z[:, None] >= self.layer_z_min_m[None, :] - BOUNDARY_TOL_M)
                  & (z[:, None] <= self.layer_z_max_m[None, :] + BOUNDARY_TOL_M))
        out = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
        return out.astype(np.int64)

    def band_of(self, positions: npt.ArrayLike) -> np.ndarray:
        """(N, 2) [z_min, z_max] of the layer each point is in (nearest layer if in none) [m]."""
        pts = self._as_points(positions)
        z = pts[:, 2]
        gap = np.maximum(self.layer_z_min_m[None, :] - z[:, None],
                         z[:, None] - self.layer_z_max_m[None, :])
        gap = np.where(np.isnan(gap), np.inf, np.maximum(gap, 0.0))
        layer = gap.argmin(axis=1)
        return np.stack([self.layer_z_min_m[layer], self.layer_z_max_m[layer]], axis=1)

    def _axial_round(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axial (q, r) of the lattice hexagon holding each point (cube rounding), any ring."""
        d = self.neighbour_distance_m
        r_f = xy[:, 1] / (0.5 * SQRT3 * d)
        q_f = xy[:, 0] / d - 0.5 * r_f
        s_f = -q_f - r_f
        q, r, s = np.rint(q_f), np.rint(r_f), np.rint(s_f)
        dq, dr, ds = np.abs(q - q_f), np.abs(r - r_f), np.abs(s - s_f)
        fix_q = (dq > dr) & (dq > ds)
        fix_r = ~fix_q & (dr > ds)
        q = np.where(fix_q, -r - s, q)
        r = np.where(fix_r, -q - s, r)
        return q, r

    def _lattice_candidates(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lattice hexagon of each point and its 6 neighbours, as region ids of layer 0.

        Returns:
            (ids (N, 7) int64, -1 where that hexagon is not in the network; inside (N,) bool:
            the point's own lattice hexagon is in the network).
        """
        q, r = self._axial_round(xy)
        margin = self._axial_margin
        width = self._axial_index.shape[0]
        finite = np.isfinite(q) & np.isfinite(r)
        big = float(width)
        qi = (np.where(finite, np.clip(q, -big, big), big) + margin).astype(np.int64)
        ri = (np.where(finite, np.clip(r, -big, big), big) + margin).astype(np.int64)
        cq = qi[:, None] + self._cand_dq[None, :]
        cr = ri[:, None] + self._cand_dr[None, :]
        valid = (cq >= 0) & (cq < width) & (cr >= 0) & (cr < width)
        ids = np.where(valid, self._axial_index[np.clip(cq, 0, width - 1),
                                                np.clip(cr, 0, width - 1)], -1)
        return ids, ids[:, 0] >= 0

    def _nearest_brute_force(self, xy: np.ndarray) -> np.ndarray:
        """Nearest centre of layer 0 (lowest id on ties) over every region, in row chunks."""
        local = self.centres[:self.regions_per_layer, :2]
        out = np.empty(xy.shape[0], dtype=np.int64)
        chunk = max(1, 2_000_000 // max(1, local.shape[0]))
        for start in range(0, xy.shape[0], chunk):
            part = xy[start:start + chunk]
            diff = part[:, None, :] - local[None, :, :]
            dist = np.sqrt(np.einsum('nkc,nkc->nk', diff, diff))
            dmin = dist.min(axis=1, keepdims=True)
            out[start:start + chunk] = (dist <= dmin + BOUNDARY_TOL_M).argmax(axis=1)
        return out

    def _nearest_local(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest centre of layer 0 among the point's lattice hexagon and its 6 neighbours.

        Returns:
            (ids (N,) int64, the lowest id within ``BOUNDARY_TOL_M`` of the least distance
            among the candidates in the network, -1 when none is; in_network (N,): the point's
            own lattice hexagon is a region, so ids is the nearest of the whole layer; any (N,):
            some candidate is a region).
        """
        ids, in_network = self._lattice_candidates(xy)
        local = self.centres[:self.regions_per_layer, :2]
        ok = ids >= 0
        diff = xy[:, None, :] - local[np.where(ok, ids, 0)]
        dist = np.where(ok, np.sqrt(np.einsum('nkc,nkc->nk', diff, diff)), np.inf)
        dmin = dist.min(axis=1, keepdims=True)
        tied = ok & (dist <= dmin + BOUNDARY_TOL_M)
        best = np.where(tied, ids, np.iinfo(np.int64).max).min(axis=1)
        found = np.asarray(ok.any(axis=1))
        return np.where(found, best, -1), in_network, found

    def nearest_in_layer(self, xy: np.ndarray, layer: np.ndarray) -> np.ndarray:
        """Region of each layer nearest in x, y (lowest id on ties), ignoring hexagon bounds.

        O(1) per point: the regions are a regular pointy-top lattice, so axial cube rounding
        gives the hexagon holding the point, and the nearest centre (with every tie within
        ``BOUNDARY_TOL_M``) is that hexagon or one of its 6 neighbours. Points whose own lattice
        hexagon lies outside the network (outside the airspace, rare) are searched by brute
        force over the layer's centres.

        Args:
            xy: (N, 2) horizontal positions [m].
            layer: (N,) layer indices (valid ones).

        Returns:
            (N,) int64 region ids.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out, in_network, _ = self._nearest_local(xy)
        rest = np.flatnonzero(~in_network)
        if rest.size:
            out[rest] = self._nearest_brute_force(xy[rest])
        return out + np.asarray(layer, dtype=np.int64) * self.regions_per_layer

    def region_of(self, positions: npt.ArrayLike) -> np.ndarray:
        """Region of each point (see the module docstring for the tie rules).

        Args:
            positions: (N, 3) points [m].

        Returns:
            (N,) int64 region ids; -1 outside every hexagon or every band (or not finite).
        """
        pts = self._as_points(positions)
        out = np.full(pts.shape[0], -1, dtype=np.int64)
        finite = np.isfinite(pts).all(axis=1)
        layer = self.layer_of(np.where(finite, pts[:, 2], np.nan))
        ok = np.flatnonzero(layer >= 0)
        if ok.size == 0:
            return out
        # Most points lie more than 1 mm inside the lattice hexagon they round to: when that
        # hexagon is a region, no other centre is within the tolerance of the nearest one
        # (the distances differ by at least sqrt(3) mm), so it is the answer.
        xy = pts[ok, :2]
        q, r = self._axial_round(xy)
        d = self.neighbour_distance_m
        ex = xy[:, 0] - d * (q + 0.5 * r)
        ey = xy[:, 1] - (0.5 * SQRT3 * d) * r
        half, root = 0.5, 0.5 * SQRT3
        deep = ((np.maximum(np.abs(q), np.maximum(np.abs(r), np.abs(q + r))) <= self.config.rings)
                & (np.maximum(np.abs(ex), np.maximum(np.abs(half * ex + root * ey),
                                                     np.abs(root * ey - half * ex)))
                   <= self.deep_inside_m))
        margin = self._axial_margin
        fast = np.flatnonzero(deep)
        out[ok[fast]] = (self._axial_index[q[fast].astype(np.int64) + margin,
                                           r[fast].astype(np.int64) + margin]
                         + layer[ok[fast]] * self.regions_per_layer)
        ok = ok[~deep]
        if ok.size == 0:
            return out
        # A point whose lattice hexagon and its neighbours are all outside the network is
        # outside; otherwise the nearest of those candidates is the nearest region that can
        # hold it (a region within the tolerance of the point is one of them).
        local, _, found = self._nearest_local(pts[ok, :2])
        ok, local = ok[found], local[found]
        cand = local + layer[ok] * self.regions_per_layer
        rel = pts[ok, :2] - self.centres[cand, :2]
        proj = np.abs(rel @ self.direction_unit[:3].T)           # edge-normal projections
        inside = proj.max(axis=1) <= self.apothem_m + BOUNDARY_TOL_M
        out[ok[inside]] = cand[inside]
        return out

    def contains_point(self, x_m: float, y_m: float, z_m: float) -> bool:
        """``region_of`` of one point >= 0, in scalar arithmetic (no array overhead).

        The same rules as ``region_of`` (layer band, nearest centre among the lattice hexagon of
        the point and its neighbours, ties within ``BOUNDARY_TOL_M``, edge-normal test); for
        rejection sampling, which tests one point at a time.

        Args:
            x_m, y_m, z_m: the point [m].
        """
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(z_m)):
            return False
        tol = BOUNDARY_TOL_M
        in_band = False
        for lo, hi in zip(self._layer_z_min_list, self._layer_z_max_list):
            if lo - tol <= z_m <= hi + tol:
                in_band = True
                break
        if not in_band:
            return False
        d = self.neighbour_distance_m
        r_f = y_m / (0.5 * SQRT3 * d)
        q_f = x_m / d - 0.5 * r_f
        s_f = -q_f - r_f
        q, r, s = round(q_f), round(r_f), round(s_f)
        dq, dr, ds = abs(q - q_f), abs(r - r_f), abs(s - s_f)
        if dq > dr and dq > ds:
            q = -r - s
        elif dr > ds:
            r = -q - s
        q, r = int(q), int(r)
        rings = self.config.rings
        if max(abs(q), abs(r), abs(q + r)) <= rings:
            # Well inside its own hexagon (1 mm from every edge): no other centre is within
            # the tolerance of the nearest one, so region_of finds this hexagon and keeps it.
            ex, ey = x_m - d * (q + 0.5 * r), y_m - 0.5 * SQRT3 * d * r
            inner = self.deep_inside_m
            (ax, ay), (bx, by), (cx, cy) = self._edge_normals_list
            if abs(ex * ax + ey * ay) <= inner and abs(ex * bx + ey * by) <= inner \
                    and abs(ex * cx + ey * cy) <= inner:
                return True
        best_d = math.inf
        candidates = []
        for dq_, dr_ in zip(self._cand_dq_list, self._cand_dr_list):
            rid = self._axial_dict.get((q + dq_, r + dr_), -1)
            if rid >= 0:
                cx, cy = self._centre_xy_list[rid]
                ex, ey = x_m - cx, y_m - cy
                dist = math.sqrt(ex * ex + ey * ey)
                candidates.append((rid, dist))
                best_d = min(best_d, dist)
        if not candidates:
            return False
        best_id = min(rid for rid, dist in candidates if dist <= best_d + tol)
        cx, cy = self._centre_xy_list[best_id]
        ex, ey = x_m - cx, y_m - cy
        limit = self.apothem_m + tol
        for ux, uy in self._edge_normals_list:
            if abs(ex * ux + ey * uy) > limit:
                return False
        return True

    def is_inside(self, positions: npt.ArrayLike) -> np.ndarray:
        """(N,) bool: the point lies in some region of some layer band."""
        return self.region_of(positions) >= 0

    def subcell_of(self, positions: npt.ArrayLike, region_ids: npt.ArrayLike | None = None
                   ) -> np.ndarray:
        """Sub-cell 0..5 of each point within its region (-1 outside the airspace).

        Args:
            positions: (N, 3) points [m].
            region_ids: (N,) their regions if already known (else region_of is called).

        Returns:
            (N,) int64; intervals of angle are [60 s - 30, 60 s + 30) degrees, centre -> 0.
        """
        pts = self._as_points(positions)
        regions = self.region_of(pts) if region_ids is None else np.asarray(region_ids)
        out = np.full(pts.shape[0], -1, dtype=np.int64)
        ok = np.flatnonzero(regions >= 0)
        if ok.size:
            rel = pts[ok, :2] - self.centres[regions[ok], :2]
            near_centre = np.hypot(rel[:, 0], rel[:, 1]) <= BOUNDARY_TOL_M
            ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
            s = np.floor((ang + 30.0) / 60.0 + 1e-9).astype(np.int64) % 6
            out[ok] = np.where(near_centre, 0, s)
        return out

    def is_blocked(self, positions: npt.ArrayLike) -> np.ndarray:
        """(N,) bool: the point lies in a closed region or in a closed sub-cell's interior side.

        Points outside the airspace are not blocked (they are outside).
        """
        pts = self._as_points(positions)
        regions = self.region_of(pts)
        out = np.zeros(pts.shape[0], dtype=bool)
        ok = np.flatnonzero(regions >= 0)
        if ok.size:
            sub = self.subcell_of(pts[ok], regions[ok])
            out[ok] = (self._status.closed_regions[regions[ok]]
                       | self._status.closed_subcells[regions[ok], sub])
        return out

    # ------------------------------------------------------------------ segment tests
    def closed_cell_halfplanes(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed cells (closed hexagons, closed sub-cells of open hexagons) as half-planes.

        Returns:
            (normals (S, 6, 2), offsets (S, 6)): a point x is inside cell c when
            ``normals[c] @ x <= offsets[c]`` for all six rows (triangles repeat a row).
        """
        normals, offsets, _ = self._closed_cells()
        return normals, offsets

    def _closed_cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """closed_cell_halfplanes plus the (S,) layer of every closed cell."""
        normals, offsets, regions = [], [], []
        closed = self._status.closed_regions
        for rid in np.flatnonzero(closed):
            c = self.centres[rid, :2]
            n6 = np.concatenate([self.direction_unit[:3], -self.direction_unit[:3]])
            normals.append(n6)
            offsets.append(n6 @ c + self.apothem_m)
            regions.append(rid)
        for rid, s in zip(*np.nonzero(self._status.closed_subcells & ~closed[:, None])):
            c = self.centres[rid, :2]
            angles = np.deg2rad([60.0 * s, 60.0 * s - 120.0, 60.0 * s + 120.0])
            n3 = np.stack([np.cos(angles), np.sin(angles)], axis=1)
            off = n3 @ c + np.array([self.apothem_m, 0.0, 0.0])
            normals.append(np.concatenate([n3, n3]))
            offsets.append(np.concatenate([off, off]))
            regions.append(rid)
        if not normals:
            return np.zeros((0, 6, 2)), np.zeros((0, 6)), np.zeros(0, dtype=np.int64)
        layers = self.region_layer[np.array(regions, dtype=np.int64)]
        return np.array(normals), np.array(offsets), layers

    def segment_cuts_closed(self, starts: npt.ArrayLike, ends: npt.ArrayLike,
                            margin_m: float = 1e-6) -> np.ndarray:
        """Whether each horizontal segment passes through the interior of a closed cell.

        Touching a closed cell's boundary (within ``margin_m``) does not count. Cells are prisms
        through the whole band of their layer: a segment is tested against the closed cells of
        the layers its end points are in (of every layer when an end point is in no band, e.g.
        in a tube); the altitude within the band is ignored.

        Args:
            starts, ends: (N, 3) segment end points [m].
            margin_m: cells are shrunk by this much [m].

        Returns:
            (N,) bool.
        """
        starts = self._as_points(starts)
        ends = self._as_points(ends)
        p, q = starts[:, :2], ends[:, :2]
        normals, offsets, cell_layer = self._closed_cells()
        if normals.shape[0] == 0 or p.shape[0] == 0:
            return np.zeros(p.shape[0], dtype=bool)
        layer_p = self.layer_of(starts[:, 2])[:, None]
        layer_q = self.layer_of(ends[:, 2])[:, None]
        relevant = ((cell_layer[None, :] == layer_p) | (cell_layer[None, :] == layer_q)
                    | (layer_p < 0) | (layer_q < 0))                     # (N, C)
        d = q - p
        num = (offsets - margin_m)[None] - np.einsum('ckx,nx->nck', normals, p)  # (N, C, 6)
        den = np.einsum('ckx,nx->nck', normals, d)
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = num / den
        t_hi = np.where(den > 0, ratio, np.inf).min(axis=2).clip(max=1.0)
        t_lo = np.where(den < 0, ratio, -np.inf).max(axis=2).clip(min=0.0)
        parallel_out = ((den == 0) & (num < 0)).any(axis=2)
        hit = (t_hi - t_lo > 1e-12) & ~parallel_out & relevant
        return hit.any(axis=1)
