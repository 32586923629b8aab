"""The uniform-grid neighbour search equals brute force (uam_avoidance.neighbours)."""

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from uam_avoidance.neighbours import nearest_distances, neighbours_within


def brute(positions, radius, dim, valid):
    n = len(positions)
    out = []
    for i in range(n):
        if not valid[i]:
            out.append(set())
            continue
        d = np.sqrt(((positions[:, :dim] - positions[i, :dim]) ** 2).sum(axis=1))
        out.append({j for j in range(n) if j != i and valid[j] and d[j] <= radius})
    return out


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.integers(0, 120), st.sampled_from([2, 3]),
       st.floats(1.0, 500.0), st.sampled_from([10.0, 1000.0, 1e7]))
def test_grid_matches_brute_force(seed, n, dim, radius, spread):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-spread, spread, (n, 3))
    if n > 3:
        pos[1] = pos[0] + [radius, 0, 0]          # exactly at the radius: included
        pos[2] = pos[0] + [0, radius * 1.0000001, 0]
        pos[3] = pos[0]                           # coincident
    valid = rng.random(n) > 0.1
    indptr, indices = neighbours_within(pos, radius, dim, valid)
    got = [set(indices[indptr[i]:indptr[i + 1]].tolist()) for i in range(n)]
    assert got == brute(pos, radius, dim, valid)


def test_two_d_ignores_altitude():
    pos = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 900.0]])
    indptr, indices = neighbours_within(pos, 100.0, dim=2)
    assert indices[indptr[0]:indptr[1]].tolist() == [1]
    indptr, indices = neighbours_within(pos, 100.0, dim=3)
    assert len(indices) == 0


def test_non_finite_rows_are_left_out_and_bad_radius_rejected():
    pos = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [10.0, 0.0, 0.0]])
    indptr, indices = neighbours_within(pos, 100.0)
    assert indices[indptr[0]:indptr[1]].tolist() == [2]
    assert indptr[2] - indptr[1] == 0
    with pytest.raises(ValueError, match='radius_m'):
        neighbours_within(pos, 0.0)
    with pytest.raises(ValueError, match='positions'):
        neighbours_within(np.zeros((3, 2)), 1.0)


def brute_nearest(positions):
    d = np.sqrt(((positions[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2))
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.integers(0, 150), st.sampled_from([1.0, 1000.0, 1e7]),
       st.sampled_from([0.0, 1.0, 300.0, 1e6]), st.booleans(), st.sampled_from([0, 1, 3]))
def test_nearest_distances_are_exact_where_found(seed, n, spread, height, clustered, shells):
    """Every distance given equals brute force; NaN only where the shells gave up. Sparse,
    dense, flat, tall, clustered and coincident fleets (a cluster beside outliers makes the
    search go far).
    """
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-spread, spread, (n, 3))
    pos[:, 2] = rng.uniform(0.0, height, n)
    if clustered and n > 4:
        pos[: n // 2] = pos[0] + rng.normal(0.0, 1.0, (n // 2, 3))
        pos[3] = pos[2]                           # coincident
    got = nearest_distances(pos, max_shells=shells)
    want = brute_nearest(pos) if n else np.zeros(0)
    found = ~np.isnan(got)
    np.testing.assert_array_equal(got[found], want[found])
    if n >= 50 and spread == 1000.0 and height <= 300.0 and not clustered and shells == 3:
        assert found.mean() > 0.9               # an area fleet: the grid finds nearly all


def test_nearest_distances_give_up_beyond_their_shells():
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 5000.0]])
    got = nearest_distances(pos, max_shells=1)
    assert got[:2].tolist() == [1.0, 1.0] and np.isnan(got[2])
    assert nearest_distances(pos, max_shells=10**4)[2] == 5000.0


def test_nearest_distances_rejects_bad_input():
    with pytest.raises(ValueError, match='finite'):
        nearest_distances(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match='positions'):
        nearest_distances(np.zeros((3, 2)))
    assert np.isinf(nearest_distances(np.zeros((1, 3)))).all()
