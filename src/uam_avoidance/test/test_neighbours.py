"""The uniform-grid neighbour search equals brute force (uam_avoidance.neighbours)."""

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from uam_avoidance.neighbours import neighbours_within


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
