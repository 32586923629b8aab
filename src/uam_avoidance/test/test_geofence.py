"""Geofence: closed airspace as hard ORCA half-planes (orca fences=..., AvoidanceAgents.fences)."""

from fleets import random_fleet
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from uam_avoidance.agents import AvoidanceAgents, FENCE_MARGIN_M
from uam_avoidance.orca import _orca_velocity, orca_batch, orca_velocity, OrcaParams
from uam_common.airspace import Airspace, AirspaceConfig

PARAMS = OrcaParams()
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def polygon_distance(point_xy, vertices_xy):
    """Distance from a point to a convex polygon's boundary [m] (test-side geometry)."""
    best = np.inf
    for a, b in zip(vertices_xy, np.roll(vertices_xy, -1, axis=0)):
        e = b - a
        t = np.clip(np.dot(point_xy - a, e) / max(np.dot(e, e), 1e-300), 0.0, 1.0)
        best = min(best, np.linalg.norm(a + t * e - point_xy))
    return best


def fly(host, starts, goals, steps, airspace):
    """Fly aircraft 1..n from starts to goals with perfect tracking; returns (positions per
    step (steps + 1, n, 3), blocked per step (steps, n)).
    """
    ids = np.arange(1, len(starts) + 1)
    pos = np.array(starts, float)
    vel = np.zeros_like(pos)
    for i, start, goal in zip(ids, starts, goals):
        host.set_path(int(i), np.array([start, goal], float))
    track, blocked = [pos.copy()], []
    for _ in range(steps):
        cmd, excluded = host.commands(ids, ids, pos, vel)
        assert excluded == {}
        assert np.isfinite(cmd).all()
        pos = pos + cmd * PARAMS.time_step_s
        vel = cmd
        track.append(pos.copy())
        blocked.append(airspace.is_blocked(pos))
    return np.array(track), np.array(blocked)


def closed_airspace(regions=(), subcells=None):
    airspace = Airspace(AirspaceConfig())
    if regions:
        airspace.set_region_closed(list(regions))
    if subcells is not None:
        airspace.set_subcells_closed(*subcells)
    return airspace


# ------------------------------------------------------------------------- end to end

def test_aircraft_heading_into_closed_hexagon_stops_at_boundary_and_slides_around():
    airspace = closed_airspace([0])
    host = AvoidanceAgents(PARAMS, 2, airspace)
    start, goal = [-700.0, -150.0, 500.0], [700.0, 150.0, 500.0]
    track, blocked = fly(host, [start], [goal], 200, airspace)
    assert not blocked.any()
    hexagon = airspace.hexagon_vertices(0)[:, :2]
    distances = [polygon_distance(p[0, :2], hexagon) for p in track]
    assert min(distances) >= FENCE_MARGIN_M - 1e-6
    assert min(distances) <= FENCE_MARGIN_M + 1.0        # it did meet the fence and slid
    assert np.linalg.norm(track[-1, 0, :2] - goal[:2]) < 1.0   # and got round to its goal
    # without the closure it flies straight through the hexagon
    open_air = closed_airspace()
    _, through = fly(AvoidanceAgents(PARAMS, 2, open_air), [start], [goal], 200, airspace)
    assert through.any()


def test_head_on_pair_next_to_closed_hexagon_does_not_push_either_in():
    # R0's west edge is the line x = -apothem; the pair meets head-on 30 m west of it, and
    # ORCA sends each to its right: the northbound one toward the hexagon
    airspace = closed_airspace([0])
    x = -airspace.apothem_m - 30.0
    starts = [[x, -600.0, 500.0], [x + 1e-3, 600.0, 500.0]]
    goals = [[x, 600.0, 500.0], [x, -600.0, 500.0]]
    track, blocked = fly(AvoidanceAgents(PARAMS, 2, airspace), starts, goals, 150, airspace)
    assert not blocked.any()
    assert np.linalg.norm(track[-1, :, :2] - np.array(goals)[:, :2], axis=1).max() < 1.0
    # the same encounter without the closure enters the hexagon's area
    _, pushed = fly(AvoidanceAgents(PARAMS, 2, closed_airspace()), starts, goals, 150,
                    airspace)
    assert pushed.any()


def test_closed_subcell_is_avoided():
    airspace = closed_airspace(subcells=(0, [0]))   # the triangle east of R0's centre
    tri = airspace.subcell_vertices(0, 0)[:, :2]
    start, goal = [300.0, -400.0, 500.0], [60.0, 400.0, 500.0]
    host = AvoidanceAgents(PARAMS, 2, airspace)
    track, blocked = fly(host, [start], [goal], 150, airspace)
    assert not blocked.any()
    assert min(polygon_distance(p[0, :2], tri) for p in track) >= FENCE_MARGIN_M - 1e-6
    assert np.linalg.norm(track[-1, 0, :2] - goal[:2]) < 1.0
    _, through = fly(AvoidanceAgents(PARAMS, 2, closed_airspace()), [start], [goal], 150,
                     airspace)
    assert through.any()


def test_aircraft_inside_a_closed_cell_gets_no_fence_and_leaves():
    airspace = closed_airspace([0, 1])
    host = AvoidanceAgents(PARAMS, 2, airspace)
    inside = np.array([[20.0, 10.0, 500.0]])
    assert host.fences(inside, np.zeros((1, 3))) is None
    near_r1 = np.array([[airspace.apothem_m - 8.0, 0.0, 500.0]])   # in R0, 8 m from R1
    assert host.fences(near_r1, np.zeros((1, 3))) is None       # R1 must not trap it
    goal = [0.0, 700.0, 500.0]
    track, _ = fly(host, [inside[0]], [goal], 60, airspace)
    assert np.linalg.norm(track[-1, 0, :2] - goal[:2]) < 1.0
    assert airspace.region_of(track[-1])[0] != 0


def test_aircraft_caught_in_a_closed_cell_is_not_trapped_by_the_next_closed_cell():
    """Caught in R0 with its path through closed R1 (east): it crosses R1 and gets out."""
    airspace = closed_airspace([0, 1])
    host = AvoidanceAgents(PARAMS, 2, airspace)
    start = [0.0, 0.0, 500.0]
    goal = [3.0 * airspace.apothem_m + 150.0, 0.0, 500.0]       # beyond R1, in R7
    track, _ = fly(host, [start], [goal], 80, airspace)
    assert np.linalg.norm(track[-1, 0, :2] - np.array(goal[:2])) < 1.0
    once_out = np.flatnonzero(~np.isin(airspace.region_of(track[:, 0]), [0, 1]))
    assert once_out.size and (~np.isin(airspace.region_of(track[once_out[0]:, 0]), [0, 1])).all()


def test_fence_values_and_lag_correction():
    airspace = closed_airspace([0])
    x = -airspace.apothem_m - 15.0                   # 15 m west of R0's west edge
    plain = AvoidanceAgents(PARAMS, 2, airspace)
    f = plain.fences([[x, 0.0, 500.0]], [[20.0, 0.0, 0.0]])
    np.testing.assert_allclose(f[0, 0], [1.0, 0.0, 15.0 - FENCE_MARGIN_M], atol=1e-9)  # d/dt
    lagged = AvoidanceAgents(PARAMS, 2, airspace, control_gain_per_s=5.0)
    f = lagged.fences([[x, 0.0, 500.0]], [[20.0, 0.0, 0.0]])
    lag = (1.0 - np.exp(-5.0)) / 5.0
    offset = f[0, 0, 2]
    # first-order tracking: the position after the step reaches exactly d
    assert abs(offset * (1.0 - lag) + 20.0 * lag - (15.0 - FENCE_MARGIN_M)) < 1e-9
    # far from the cell: nothing to do; other layer's cells are ignored
    assert plain.fences([[-900.0, 0.0, 500.0]], [[0.0, 0.0, 0.0]]) is None
    two = Airspace(AirspaceConfig.two_layer())
    two.set_region_closed([19])                      # centre hexagon of layer 1 (z = 600)
    host = AvoidanceAgents(PARAMS, 3, two)
    assert host.fences([[x, 0.0, 400.0]], [[0.0, 0.0, 0.0]]) is None
    assert host.fences([[x, 0.0, 600.0]], [[0.0, 0.0, 0.0]]).shape == (1, 1, 3)


def test_lagged_tracking_never_enters_under_pressure():
    """Simulator-like first-order tracking (l = 5 1/s): many aircraft aimed across R0."""
    airspace = closed_airspace([0, 1, 4])
    gain = 5.0
    host = AvoidanceAgents(PARAMS, 2, airspace, control_gain_per_s=gain)
    rng = np.random.default_rng(3)
    n = 16
    angle = rng.uniform(0, 2 * np.pi, n)
    starts = np.column_stack([900 * np.cos(angle), 900 * np.sin(angle), np.full(n, 500.0)])
    goals = np.column_stack([-starts[:, :2] + rng.normal(0, 50, (n, 2)), np.full(n, 500.0)])
    ids = np.arange(1, n + 1)
    for i in range(n):
        host.set_path(int(ids[i]), np.array([starts[i], goals[i]]))
    pos, vel = starts.copy(), np.zeros((n, 3))
    decay, lag = np.exp(-gain), -np.expm1(-gain) / gain
    for _ in range(200):
        cmd, _ = host.commands(ids, ids, pos, vel)
        pos = pos + cmd + (vel - cmd) * lag
        vel = cmd + (vel - cmd) * decay
        assert not airspace.is_blocked(pos).any()
    assert host.fence_drops == 0


# ------------------------------------------------------------------------- ORCA API

def random_fences(rng, n, k, low=-1.0, high=25.0, unused=0.3):
    angle = rng.uniform(0, 2 * np.pi, (n, k))
    out = np.stack([np.cos(angle), np.sin(angle), rng.uniform(low, high, (n, k))], axis=2)
    out[rng.random((n, k)) < unused] = np.nan
    return out


@pytest.mark.parametrize('dim', [2, 3])
@pytest.mark.parametrize('seed', range(6))
def test_no_fences_is_bit_identical(dim, seed):
    ids, pos, vel, pref, bands = random_fleet(seed, 60, dim, 250.0)
    base = orca_batch(ids, pos, vel, pref, PARAMS, dim=dim, z_bands=bands)
    assert not base.feasible.all()                   # the fallback path is exercised too
    for fences in (np.zeros((60, 0, 3)), np.full((60, 3, 3), np.nan)):
        other = orca_batch(ids, pos, vel, pref, PARAMS, dim=dim, z_bands=bands, fences=fences)
        assert np.array_equal(base.velocities, other.velocities)
        assert np.array_equal(base.feasible, other.feasible)
    single = orca_velocity(ids[0], pos[0], vel[0], pref[0], ids[1:], pos[1:], vel[1:], PARAMS,
                           dim=dim, z_band=None if bands is None else tuple(bands[0]),
                           fences=np.full((2, 3), np.nan))
    assert np.array_equal(single, base.velocities[0])


def test_agents_with_nothing_active_pass_no_fences():
    """Nothing closed, or closed cells out of reach: the same commands as no airspace."""
    rng = np.random.default_rng(1)
    n = 40
    pos = np.column_stack([rng.uniform(-300, 300, (n, 2)), np.full(n, 500.0)])
    vel = np.column_stack([rng.uniform(-20, 20, (n, 2)), np.zeros(n)])
    goals = np.column_stack([rng.uniform(-300, 300, (n, 2)), np.full(n, 500.0)])
    ids = np.arange(n) + 1
    far = closed_airspace([15])                      # ring 2, > 600 m from every aircraft
    hosts = [AvoidanceAgents(PARAMS, 2, None), AvoidanceAgents(PARAMS, 2, closed_airspace()),
             AvoidanceAgents(PARAMS, 2, far)]
    out = []
    for host in hosts:
        for i in range(n):
            host.set_path(int(ids[i]), np.array([pos[i], goals[i]]))
        out.append(host.commands(ids, ids, pos, vel)[0])
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]), st.integers(1, 5))
def test_batch_equals_single_calls_with_fences(seed, dim, k):
    rng = np.random.default_rng(seed)
    n = 25
    ids, pos, vel, pref, bands = random_fleet(seed, n, dim, 200.0)
    fences = random_fences(rng, n, k)
    res = orca_batch(ids, pos, vel, pref, PARAMS, dim=dim, z_bands=bands, fences=fences)
    for i in range(n):
        others = np.arange(n) != i
        single, feasible, dropped = _orca_velocity(
            ids[i], pos[i], vel[i], pref[i], ids[others], pos[others], vel[others], PARAMS,
            dim=dim, z_band=None if bands is None else tuple(bands[i]), fences=fences[i])
        assert np.array_equal(single, res.velocities[i])
        assert feasible == res.feasible[i] and dropped == res.fence_dropped[i]


@FAST
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]), st.integers(0, 12),
       st.integers(1, 6), st.floats(0.0, 1.0))
def test_commands_satisfy_every_fence(seed, dim, n_nb, k, spread):
    """Every fence holds within 1e-9 unless the hard set was empty (then reported); never NaN.
    Offsets >= 0 always leave v_xy = 0, so they must never be dropped.
    """
    rng = np.random.default_rng(seed)
    nb_pos = rng.uniform(-150, 150, (n_nb, 3))
    nb_pos[:, 2] = rng.uniform(480, 520, n_nb) if dim == 3 else 500.0
    nb_vel = rng.uniform(-20, 20, (n_nb, 3))
    z = 500.0 + (rng.uniform(-80, 80) if dim == 3 else 0.0)
    band = (450.0, 550.0) if dim == 3 else None
    fences = random_fences(rng, 1, k, low=-2.0 * spread, high=25.0, unused=0.2)[0]
    cmd, _, dropped = _orca_velocity(0, [0, 0, z], rng.uniform(-20, 20, 3),
                                     rng.uniform(-30, 30, 3), np.arange(1, n_nb + 1), nb_pos,
                                     nb_vel, PARAMS, dim=dim, z_band=band, fences=fences)
    assert np.isfinite(cmd).all()
    assert np.linalg.norm(cmd) <= PARAMS.max_speed_mps * (1 + 1e-9)
    used = np.isfinite(fences[:, 2])
    if not dropped:
        assert (fences[used, :2] @ cmd[:2] <= fences[used, 2] + 1e-9).all()
    else:
        assert (fences[used, 2] < 0).any()
    if dim == 3:   # the band is never dropped
        dt = PARAMS.time_step_s
        cap = 0.999 * PARAMS.max_speed_mps
        assert min((band[0] - z) / dt, cap) - 1e-9 <= cmd[2] <= max((band[1] - z) / dt,
                                                                      -cap) + 1e-9


@pytest.mark.parametrize('dim', [2, 3])
def test_infeasible_fence_set_is_dropped_and_reported(dim):
    fences = np.array([[1.0, 0.0, -12.0], [-1.0, 0.0, -12.0]])   # |v_x| >= 12 both ways
    band = (450.0, 550.0) if dim == 3 else None
    args = (3, [0, 0, 500.0], [5.0, 0, 0], [20.0, 0, 0], [], np.zeros((0, 3)), np.zeros((0, 3)),
            PARAMS)
    cmd, feasible, dropped = _orca_velocity(*args, dim=dim, z_band=band, fences=fences)
    assert dropped
    np.testing.assert_allclose(cmd, orca_velocity(*args, dim=dim, z_band=band), atol=0)
    res = orca_batch([3], [[0, 0, 500.0]], [[5.0, 0, 0]], [[20.0, 0, 0]], PARAMS, dim=dim,
                     z_bands=None if band is None else [band], fences=fences[None])
    assert res.fence_dropped.tolist() == [True]


def test_bad_fences_are_rejected_or_excluded():
    args = (3, [0, 0, 500.0], [0, 0, 0], [20.0, 0, 0], [], np.zeros((0, 3)), np.zeros((0, 3)),
            PARAMS)
    with pytest.raises(ValueError, match='aircraft 3: fences'):
        orca_velocity(*args, fences=[[2.0, 0.0, 1.0]])            # not a unit normal
    with pytest.raises(ValueError, match='aircraft 3: fences'):
        orca_velocity(*args, fences=[[1.0, 0.0]])                 # wrong shape
    fences = np.full((2, 1, 3), np.nan)
    fences[1, 0] = [1.0, np.nan, 0.0]                             # partly NaN
    res = orca_batch([1, 2], [[0, 0, 500.0], [500, 0, 500.0]], np.zeros((2, 3)),
                     [[20.0, 0, 0], [20.0, 0, 0]], PARAMS, fences=fences)
    assert list(res.excluded) == [2] and 'aircraft 2: bad fence' in res.excluded[2]
    np.testing.assert_allclose(res.velocities[0], [20.0, 0, 0])
    with pytest.raises(ValueError, match='fences: expected shape'):
        orca_batch([1, 2], np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), PARAMS,
                   fences=np.zeros((3, 1, 3)))
