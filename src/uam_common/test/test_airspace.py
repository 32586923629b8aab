"""Airspace geometry, numbering, point location at boundaries, status."""

import math

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig, critical_density_per_km2, LayerConfig

R = 250.0
D = math.sqrt(3.0) * R


@pytest.fixture
def air():
    return Airspace(AirspaceConfig())


@pytest.fixture
def two():
    return Airspace(AirspaceConfig.two_layer())


def test_numbering_rings_start_east_and_go_counter_clockwise(air):
    assert air.n_regions == 19
    np.testing.assert_allclose(air.centres[0], [0, 0, 500])
    # Ring 1 at bearings 0, 60, ..., 300 degrees, distance sqrt(3) R.
    for k in range(6):
        a = math.radians(60 * k)
        np.testing.assert_allclose(air.centres[1 + k, :2], [D * math.cos(a), D * math.sin(a)],
                                   atol=1e-9)
    # Ring 2 starts due east at 2 sqrt(3) R; R10 is due north, R13 due west, R16 due south.
    np.testing.assert_allclose(air.centres[7, :2], [2 * D, 0], atol=1e-9)
    np.testing.assert_allclose(air.centres[10, :2], [0, 3 * R], atol=1e-9)
    np.testing.assert_allclose(air.centres[13, :2], [-2 * D, 0], atol=1e-9)
    np.testing.assert_allclose(air.centres[16, :2], [0, -3 * R], atol=1e-9)
    bearings = np.degrees(np.arctan2(air.centres[7:19, 1], air.centres[7:19, 0])) % 360
    assert np.all(np.diff(bearings) > 0)


def test_graph_adjacency_and_tubes(air, two):
    assert air.graph.number_of_nodes() == 19
    assert air.graph.number_of_edges() == 42        # degrees 6 + 6*6 + 6*3 + 6*4 = 84
    for _u, _v, data in air.graph.edges(data=True):
        assert data['weight'] == pytest.approx(D)
    assert sorted(air.graph.neighbors(0)) == [1, 2, 3, 4, 5, 6]
    assert two.n_regions == 38
    assert two.graph.edges[10, 29]['tube'] and two.graph.edges[16, 35]['tube']
    assert two.graph.edges[10, 29]['weight'] == pytest.approx(200.0)
    np.testing.assert_allclose(two.centres[29, :2], two.centres[10, :2])
    assert not two.graph.has_edge(0, 19)


def test_critical_accumulation_from_table_2():
    area_km2 = 1.5 * math.sqrt(3) * R ** 2 / 1e6
    flat = Airspace(AirspaceConfig())
    np.testing.assert_allclose(flat.critical_accumulation, 13.67 * area_km2)
    band100 = Airspace(AirspaceConfig(layers=(LayerConfig(500, 450, 550),)))
    np.testing.assert_allclose(band100.critical_accumulation, 27.66 * area_km2)
    band200 = Airspace(AirspaceConfig(layers=(LayerConfig(500, 400, 600),)))
    np.testing.assert_allclose(band200.critical_accumulation, 40.75 * area_km2)
    assert critical_density_per_km2(50) == pytest.approx((13.67 + 27.66) / 2)
    fixed = Airspace(AirspaceConfig(critical_accumulation=4.0))
    np.testing.assert_allclose(fixed.critical_accumulation, 4.0)


def test_region_of_centres_and_interior(air):
    np.testing.assert_array_equal(air.region_of(air.centres), np.arange(19))
    rng = np.random.default_rng(1)
    for rid in range(19):
        offsets = rng.uniform(-1, 1, (50, 2)) * 0.7 * air.apothem_m
        pts = np.c_[air.centres[rid, :2] + offsets, np.full(50, 500.0)]
        np.testing.assert_array_equal(air.region_of(pts), rid)


def test_points_within_deep_inside_m_of_a_centre_are_in_that_region(two):
    """The disc that demand sampling accepts without a lookup: every point in it, its rim
    included, is its region's and contains_point agrees.
    """
    rng = np.random.default_rng(3)
    regions = rng.integers(two.n_regions, size=4000)
    radius = two.deep_inside_m * np.sqrt(rng.random(4000))
    radius[:500] = two.deep_inside_m                       # on the rim
    angle = 2 * np.pi * rng.random(4000)
    points = two.centres[regions].copy()
    points[:, 0] += radius * np.cos(angle)
    points[:, 1] += radius * np.sin(angle)
    assert np.array_equal(two.region_of(points), regions)
    assert all(two.contains_point(*p) for p in points.tolist())
    assert two.deep_inside_m == pytest.approx(two.apothem_m - 1e-3)


def test_region_of_edges_and_vertices_go_to_lowest_id(air):
    for a in range(19):
        verts = air.hexagon_vertices(a)
        for k in range(6):
            b = air.neighbour_table[a, k]
            mid = 0.5 * (air.centres[a] + air.centres[b]) if b >= 0 else None
            if mid is not None:
                # The shared edge: its midpoint and points along it.
                assert air.region_of(mid[None])[0] == min(a, b)
                edge = (verts[(k + 1) % 6] - verts[k])
                for t in (0.1, 0.5, 0.9):
                    p = verts[k] + t * edge
                    assert air.region_of(p[None])[0] == min(a, b), (a, b, t)
        # Every vertex: the lowest id among the regions whose hexagon holds it.
        for v in verts:
            owners = [r for r in range(19)
                      if np.linalg.norm(air.centres[r, :2] - v[:2]) <= R + 1e-6]
            assert air.region_of(v[None])[0] == min(owners)


def test_region_of_outer_boundary_inside_and_just_beyond_outside(air):
    # R7 is due east on the outer ring; its east edge (x = 2D + apothem) is the boundary.
    x_edge = air.centres[7, 0] + air.apothem_m
    on_edge = np.array([[x_edge, 0.0, 500.0], [x_edge, 0.3 * R, 500.0]])
    np.testing.assert_array_equal(air.region_of(on_edge), [7, 7])
    beyond = on_edge + [1e-4, 0, 0]
    np.testing.assert_array_equal(air.region_of(beyond), [-1, -1])
    far = np.array([[5000.0, 0.0, 500.0], [np.nan, 0.0, 500.0]])
    np.testing.assert_array_equal(air.region_of(far), [-1, -1])


def test_region_of_layer_bands(two):
    xy = two.centres[3, :2]
    pts = np.array([[*xy, 400.0], [*xy, 600.0], [*xy, 500.0], [*xy, 400.0 + 1e-4]])
    np.testing.assert_array_equal(two.region_of(pts), [3, 22, -1, -1])
    band = Airspace(AirspaceConfig(layers=(LayerConfig(450, 400, 500),
                                           LayerConfig(550, 500, 600))))
    # Touching bands: the shared edge belongs to the lower layer.
    np.testing.assert_array_equal(band.layer_of([400.0, 500.0, 500.0 + 1e-4, 600.0, 600.1]),
                                  [0, 0, 1, 1, -1])
    np.testing.assert_array_equal(band.region_of(np.array([[0, 0, 500.0], [0, 0, 600.0]])),
                                  [0, 19])
    np.testing.assert_allclose(two.band_of(np.array([[0, 0, 480.0], [0, 0, 700.0]])),
                               [[400, 400], [600, 600]])


def test_subcell_of_and_tie_rule(air):
    c = air.centres[0]
    for s in range(6):
        a = math.radians(60 * s)
        p = c + [0.5 * R * math.cos(a), 0.5 * R * math.sin(a), 0]
        assert air.subcell_of(p[None])[0] == s
        # On the ray at 60 s + 30 degrees (vertex s + 1): belongs to s + 1.
        b = math.radians(60 * s + 30)
        q = c + [0.5 * R * math.cos(b), 0.5 * R * math.sin(b), 0]
        assert air.subcell_of(q[None])[0] == (s + 1) % 6
    assert air.subcell_of(c[None])[0] == 0
    np.testing.assert_allclose(air.subcell_centroids[0, 0, :2],
                               air.subcell_vertices(0, 0)[:, :2].mean(axis=0))


def test_status_changes_bump_version_only_on_change(air):
    v0 = air.status_version
    air.set_region_closed([0, 1, 4])
    assert air.status_version == v0 + 1
    air.set_region_closed([0, 1, 4])
    assert air.status_version == v0 + 1
    air.set_subcells_closed(5, [0, 1])
    air.set_critical_accumulation([2], 1.0)
    assert air.status_version == v0 + 3
    assert air.closed_regions[[0, 1, 4]].all() and air.closed_subcells[5, :2].all()
    assert air.is_blocked(air.centres[[0, 2]]).tolist() == [True, False]
    with pytest.raises(ValueError, match='region ids'):
        air.set_region_closed([19])
    with pytest.raises(ValueError, match='sub-cells of region 3'):
        air.set_subcells_closed(3, [6])
    with pytest.raises(ValueError):
        air.closed_regions[0] = False


def test_segment_cuts_closed(air):
    air.set_region_closed([0])
    p = np.array([[air.centres[4, 0], 0, 500], [air.centres[4, 0], 0, 500]])
    q = np.array([[air.centres[1, 0], 0, 500], [air.centres[4, 0], 300, 500]])
    np.testing.assert_array_equal(air.segment_cuts_closed(p, q), [True, False])
    # Along the shared edge of R0 and R1: touching only.
    v = air.hexagon_vertices(0)
    assert not air.segment_cuts_closed(v[[0]], v[[1]])[0]


@pytest.mark.parametrize('kwargs, field', [
    ({'rings': -1}, 'rings'),
    ({'region_radius_m': 0.0}, 'region_radius_m'),
    ({'max_speed_mps': -1.0}, 'max_speed_mps'),
    ({'layers': ()}, 'layers'),
    ({'layers': (LayerConfig(600, 550, 650), LayerConfig(500, 450, 560))}, 'layers'),
    ({'tubes': ((0, 1),)}, 'tubes'),
    ({'tubes': ((0, 99),)}, 'tubes'),
    ({'critical_accumulation': -2.0}, 'critical_accumulation'),
])
def test_config_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        AirspaceConfig(**kwargs)


def test_layer_and_from_dict_validation():
    with pytest.raises(ValueError, match='z_min_m <= z_m'):
        LayerConfig(500, 510, 600)
    cfg = AirspaceConfig.from_dict({'rings': 1, 'layers': [{'z_m': 400}, {'z_m': 600}],
                                    'tubes': [[1, 8]]})
    assert Airspace(cfg).n_regions == 14
    with pytest.raises(ValueError, match='unknown key'):
        AirspaceConfig.from_dict({'radius': 3})


def test_region_of_matches_brute_force_nearest_centre_and_polygon(air):
    rng = np.random.default_rng(11)
    pts = np.c_[rng.uniform(-1300, 1300, (4000, 2)), np.full(4000, 500.0)]
    got = air.region_of(pts)
    dist = np.linalg.norm(pts[:, None, :2] - air.centres[None, :, :2], axis=2)
    nearest = dist.argmin(axis=1)
    # Inside the network iff the point lies in the hexagon polygon of its nearest centre.
    inside = np.zeros(len(pts), dtype=bool)
    for k, (p, r) in enumerate(zip(pts, nearest)):
        v = air.hexagon_vertices(r)[:, :2]
        e = np.roll(v, -1, axis=0) - v
        w = p[:2] - v
        inside[k] = np.all(e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0] >= 0)
    np.testing.assert_array_equal(got, np.where(inside, nearest, -1))
    assert 0.3 < inside.mean() < 0.9


def test_three_rings_numbering():
    big = Airspace(AirspaceConfig(rings=3))
    assert big.n_regions == 37
    np.testing.assert_allclose(big.centres[19, :2], [3 * D, 0], atol=1e-9)
    ring3 = big.centres[19:37, :2]
    np.testing.assert_allclose(np.linalg.norm(ring3, axis=1).max(), 3 * D)
    bearings = np.degrees(np.arctan2(ring3[:, 1], ring3[:, 0])) % 360
    assert np.all(np.diff(bearings) > 0)
    assert big.graph.number_of_edges() == (6 + 6 * 6 + 12 * 6 + 6 * 3 + 12 * 4) // 2


def _region_of_brute_force(airspace, pts):
    """The reference: layer band, nearest centre over every region of the layer (lowest id
    within the tolerance), then the hexagon's edge-normal test.
    """
    from uam_common.airspace import BOUNDARY_TOL_M
    out = np.full(len(pts), -1, dtype=np.int64)
    finite = np.isfinite(pts).all(axis=1)
    layer = airspace.layer_of(np.where(finite, pts[:, 2], np.nan))
    per = airspace.regions_per_layer
    local = airspace.centres[:per, :2]
    for k in np.flatnonzero(layer >= 0):
        diff = pts[k, :2] - local
        dist = np.sqrt(np.einsum('kc,kc->k', diff, diff))
        cand = int(np.flatnonzero(dist <= dist.min() + BOUNDARY_TOL_M)[0]) + layer[k] * per
        rel = pts[k, :2] - airspace.centres[cand, :2]
        if np.abs(rel @ airspace.direction_unit[:3].T).max() <= airspace.apothem_m \
                + BOUNDARY_TOL_M:
            out[k] = cand
    return out


@pytest.mark.parametrize('rings', [0, 1, 2, 5, 22])
def test_region_of_lattice_rounding_equals_brute_force(rings):
    """O(1) lookup == search over every centre: random points, every vertex, edge points,
    points a tolerance inside and outside edges and vertices, the outer boundary, far away.
    """
    air = Airspace(AirspaceConfig(rings=rings, layers=(LayerConfig(400, 350, 450),
                                                       LayerConfig(600, 600, 600))))
    rng = np.random.default_rng(rings)
    per = air.regions_per_layer
    extent = (rings + 1.5) * D
    n = 3000
    layer = rng.integers(0, 2, n)
    random_pts = np.c_[rng.uniform(-extent, extent, (n, 2)),
                       np.where(layer == 0, rng.uniform(340, 460, n), 600.0)]
    special = []
    sample = rng.choice(per, size=min(per, 60), replace=False)
    for rid in sample:
        verts = air.hexagon_vertices(int(rid))[:, :2]
        c = air.centres[rid, :2]
        for k in range(6):
            a, b = verts[k], verts[(k + 1) % 6]
            special.append(a)
            for t in (0.0, 0.25, 0.5, 1.0 / 3.0, 0.9):
                p = a + t * (b - a)
                outward = (p - c) / np.linalg.norm(p - c)
                for eps in (0.0, 1e-7, -1e-7, 5e-7, 2e-6, -2e-6, 1e-4):
                    special.append(p + eps * outward)
    special = np.array(special)
    special_pts = np.c_[special, np.where(rng.random(len(special)) < 0.5, 400.0, 600.0)]
    far = np.array([[1e7, 0, 400], [-1e9, 3e9, 600], [np.nan, 0, 400], [0, 0, np.inf],
                    [0, 0, 500], [0, 0, 450 + 1e-7], [0, 0, 450 + 1e-5]])
    pts = np.vstack([random_pts, special_pts, air.centres, far])
    expected = _region_of_brute_force(air, pts)
    np.testing.assert_array_equal(air.region_of(pts), expected)
    np.testing.assert_array_equal([air.contains_point(*p) for p in pts.tolist()], expected >= 0)
    got = air.region_of(special_pts)
    assert (got >= 0).mean() > 0.5 and (got < 0).any()


def test_nearest_in_layer_far_outside_is_the_nearest_centre():
    air = Airspace(AirspaceConfig(rings=3))
    pts = np.array([[1e4, 0.0], [0.0, -5e3], [3.4 * D, 0.1]])
    got = air.nearest_in_layer(pts, np.zeros(3, dtype=np.int64))
    expected = np.linalg.norm(pts[:, None] - air.centres[None, :, :2], axis=2).argmin(axis=1)
    np.testing.assert_array_equal(got, expected)
