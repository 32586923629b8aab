"""Behaviour of the ORCA core (uam_avoidance.orca): safety, symmetry, call shapes, bad input."""

import math

from fleets import random_fleet
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from uam_avoidance import orca_kernels
from uam_avoidance.orca import (
    _orca_velocity,
    integrate_rvo2,
    orca_batch,
    orca_velocity,
    OrcaParams,
)

PLAIN = OrcaParams(symmetry_breaking_rad=0.0)
FAST = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


def constraints(aircraft_id, p, v, nb_ids, nb_pos, nb_vel, params, dim, band=None, fence=None):
    """The kernel's constraints for one agent: (points, dirs/normals, n_hard)."""
    return orca_kernels.constraints_one(
        dim, aircraft_id, np.asarray(p, float), np.asarray(v, float),
        np.asarray(nb_ids, np.int64), np.asarray(nb_pos, float).reshape(-1, 3),
        np.asarray(nb_vel, float).reshape(-1, 3), params.safety_radius_m,
        params.detection_radius_m, params.max_speed_mps, params.time_horizon_s,
        params.time_step_s, params.max_neighbors, band is not None,
        *(band if band is not None else (0.0, 0.0)),
        np.zeros((0, 3)) if fence is None else np.asarray(fence, float).reshape(-1, 3))


def penetrations(points, dirs, v, dim):
    """Penetration of v into each constraint [m/s] (<= 0: satisfied)."""
    if dim == 2:
        d = points[:, :2] - v[:2]
        return dirs[:, 0] * d[:, 1] - dirs[:, 1] * d[:, 0]
    return np.einsum('ij,ij->i', dirs, points - v)


def fly_pair(p0, p1, g0, g1, params, dim, steps=400, band=None):
    """Two aircraft to their goals with perfect velocity tracking; return min centre distance."""
    pos = np.array([p0, p1], float)
    goals = np.array([g0, g1], float)
    vel = np.zeros((2, 3))
    dt = params.time_step_s
    best = np.linalg.norm(pos[0] - pos[1])
    bands = None if band is None else np.tile(band, (2, 1))
    for _ in range(steps):
        to_goal = goals - pos
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        pref = to_goal / np.maximum(dist, 1e-9) * np.minimum(params.max_speed_mps, dist / dt)
        res = orca_batch([0, 1], pos, vel, pref, params, dim=dim, z_bands=bands)
        vel = res.velocities
        # sample inside the step too: the straight segments can pass closer than the ends
        for s in np.linspace(0.0, 1.0, 11)[1:]:
            q = pos + vel * dt * s
            best = min(best, np.linalg.norm(q[0] - q[1]))
        pos = pos + vel * dt
        if np.all(np.linalg.norm(goals - pos, axis=1) < 1e-6):
            break
    return best


# ------------------------------------------------------------------------- safety of pairs

@pytest.mark.parametrize('angle_deg', list(range(0, 181, 10)) + [1, 179, 45.5])
@pytest.mark.parametrize('dim', [2, 3])
def test_crossing_pair_keeps_separation(angle_deg, dim):
    """Two aircraft meeting at the origin at any angle (180 = head-on) never lose separation."""
    params = OrcaParams()
    a = math.radians(angle_deg)
    # start far enough apart that the pair begins separated even at shallow angles
    leg = 1000.0 if angle_deg == 0 else max(1000.0, 150.0 / math.sin(a / 2))
    p0, g0 = [-leg, 0, 500], [leg, 0, 500]
    # aircraft 1 flies along (cos a, sin a) through the origin at the same time
    p1 = [-leg * math.cos(a), -leg * math.sin(a), 500]
    g1 = [-p1[0], -p1[1], 500]
    if angle_deg == 0:  # same track: the second one starts 300 m behind
        p1, g1 = [-leg - 300, 0, 500], [leg + 300, 0, 500]
    best = fly_pair(p0, p1, g0, g1, params, dim, steps=int(2 * leg / 20) + 300,
                    band=(450.0, 550.0) if dim == 3 else None)
    assert best >= 2 * params.safety_radius_m - 0.5


@pytest.mark.parametrize('dim', [2, 3])
def test_exact_head_on_pair_passes(dim):
    """Exactly opposed on one line: both turn (right) instead of stopping nose to nose."""
    params = OrcaParams()
    best = fly_pair([-800, 0, 500], [800, 0, 500], [800, 0, 500], [-800, 0, 500], params, dim)
    assert best >= 2 * params.safety_radius_m - 0.5


def test_vertical_head_on_in_3d():
    """Opposed in altitude (no band): the pair still separates."""
    params = OrcaParams()
    best = fly_pair([0, 0, 200], [0, 30, 800], [0, 0, 800], [0, 30, 200], params, 3)
    assert best >= 2 * params.safety_radius_m - 0.5


pair_state = st.tuples(
    st.floats(-400, 400), st.floats(-400, 400), st.floats(-60, 60),
    st.floats(-20, 20), st.floats(-20, 20), st.floats(-5, 5),
    st.floats(-20, 20), st.floats(-20, 20), st.floats(-5, 5))


@FAST
@given(pair_state, st.sampled_from([2, 3]), st.floats(1.0, 10.0), st.floats(5.0, 60.0))
def test_reciprocal_pair_commands_leave_the_velocity_obstacle(state, dim, tau, r_s):
    """When both commands are feasible, the pair is collision-free for the horizon."""
    x, y, z, vx0, vy0, vz0, vx1, vy1, vz1 = state
    params = OrcaParams(time_horizon_s=tau, safety_radius_m=r_s, detection_radius_m=1000.0,
                        symmetry_breaking_rad=0.0)
    if dim == 2:
        z = vz0 = vz1 = 0.0
    pos = np.array([[0.0, 0.0, 0.0], [x, y, z]])
    rel = pos[1] - pos[0]
    if np.linalg.norm(rel) <= 2 * r_s + 1e-6:
        return
    vel = np.array([[vx0, vy0, vz0], [vx1, vy1, vz1]])
    res = orca_batch([0, 1], pos, vel, vel * 1.3, params, dim=dim)
    if not res.feasible.all():
        return
    w = res.velocities[0] - res.velocities[1]
    # closest approach of rel - w t over t in [0, tau]
    t = np.clip(np.dot(rel, w) / max(np.dot(w, w), 1e-300), 0.0, tau)
    assert np.linalg.norm(rel - w * t) >= 2 * r_s * (1 - 1e-7)


# ------------------------------------------------------------------------- linear program

fleet = st.integers(0, 2**31 - 1).flatmap(lambda seed: st.tuples(
    st.just(seed), st.integers(1, 40), st.sampled_from([2, 3]), st.floats(60.0, 600.0),
    st.floats(0.5, 10.0), st.integers(0, 12), st.booleans()))


@FAST
@given(fleet)
def test_feasible_commands_satisfy_constraints_and_speed(case):
    """Feasible: every half-plane/space and the speed bound hold; the command is finite."""
    seed, n, dim, box, tau, max_nb, with_band = case
    params = OrcaParams(time_horizon_s=tau, max_neighbors=max_nb)
    ids, pos, vel, pref, bands = random_fleet(seed, n, dim, box, with_band)
    res = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands)
    assert np.isfinite(res.velocities).all()
    assert (np.linalg.norm(res.velocities, axis=1) <= params.max_speed_mps * (1 + 1e-9)).all()
    for i in range(n):
        others = np.arange(n) != i
        points, dirs, n_hard = constraints(ids[i], pos[i], vel[i], ids[others], pos[others],
                                           vel[others], params, dim,
                                           None if bands is None else tuple(bands[i]))
        pen = penetrations(points, dirs, res.velocities[i], dim)
        assert (pen[:n_hard] <= 1e-9).all(), 'hard altitude band violated'
        if res.feasible[i]:
            assert (pen <= 1e-7).all()


def minimax_bracket(points, dirs, n_hard, radius, dim):
    """Independent min over |v| <= radius of the max soft penetration, by scipy linprog.

    The disc (ball) is replaced by circumscribed tangent constraints, which gives a lower
    bound; the LP's optimiser pulled back into the disc gives an upper bound.
    """
    from scipy.optimize import linprog
    if dim == 2:
        phi = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
        tangents = np.c_[np.cos(phi), np.sin(phi)]
        # penetration = a . v + b  with a = (d_y, -d_x), b = d_x P_y - d_y P_x
        a = np.c_[dirs[:, 1], -dirs[:, 0]]
        b = dirs[:, 0] * points[:, 1] - dirs[:, 1] * points[:, 0]
    else:
        k = 4000
        i = np.arange(k) + 0.5
        polar = np.arccos(1 - 2 * i / k)
        azim = np.pi * (1 + 5 ** 0.5) * i
        tangents = np.c_[np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar),
                         np.cos(polar)]
        a = -dirs
        b = np.einsum('ij,ij->i', dirs, points)
    soft = slice(n_hard, None)
    # variables (v..., t): minimise t s.t. a_k v + b_k <= t (soft), a_k v + b_k <= 0 (hard)
    a_ub = np.r_[np.c_[a[soft], -np.ones(len(a[soft]))], np.c_[a[:n_hard], np.zeros(n_hard)],
                 np.c_[tangents, np.zeros(len(tangents))]]
    b_ub = np.r_[-b[soft], -b[:n_hard], np.full(len(tangents), radius)]
    cost = np.r_[np.zeros(dim), 1.0]
    sol = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * (dim + 1),
                  method='highs')
    assert sol.status == 0
    lower = sol.x[-1]
    v = sol.x[:dim]
    if np.linalg.norm(v) > radius:
        v = v / np.linalg.norm(v) * radius
    upper = np.max(a[soft] @ v + b[soft])
    return lower, upper


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]), st.booleans())
def test_infeasible_commands_minimise_the_maximal_penetration(seed, dim, with_band):
    """Infeasible: finite, within the speed bound, and minimal max violation (scipy check)."""
    rng = np.random.default_rng(seed)
    params = OrcaParams(symmetry_breaking_rad=0.0)
    n = int(rng.integers(3, 14))
    # a crowd packed around the agent, all closing in: usually infeasible
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = rng.uniform(40.0, 160.0, n)
    nb_pos = np.c_[rad * np.cos(ang), rad * np.sin(ang),
                   rng.uniform(-40, 40, n) if dim == 3 else np.zeros(n)] + [0, 0, 500]
    nb_vel = -(nb_pos - [0, 0, 500]) / rad[:, None] * rng.uniform(5, 20, (n, 1))
    if dim == 2:
        nb_vel[:, 2] = 0.0
    p = np.array([0.0, 0.0, 500.0 + (rng.uniform(-45, 45) if dim == 3 else 0.0)])
    v = rng.uniform(-10, 10, 3) * ([1, 1, 1] if dim == 3 else [1, 1, 0])
    pref = rng.uniform(-20, 20, 3) * ([1, 1, 1] if dim == 3 else [1, 1, 0])
    band = (450.0, 550.0) if (dim == 3 and with_band) else None
    ids = np.arange(1, n + 1)
    cmd, feasible, _ = _orca_velocity(
        0, p, v, pref, ids, nb_pos, nb_vel, params, dim=dim, z_band=band)
    assert np.isfinite(cmd).all()
    assert np.linalg.norm(cmd) <= params.max_speed_mps * (1 + 1e-9)
    points, dirs, n_hard = constraints(0, p, v, ids, nb_pos, nb_vel, params, dim, band)
    pen = penetrations(points, dirs, cmd, dim)
    assert (pen[:n_hard] <= 1e-9).all()
    if feasible:
        assert (pen <= 1e-7).all()
        return
    lower, upper = minimax_bracket(points, dirs, n_hard, params.max_speed_mps, dim)
    ours = pen[n_hard:].max()
    assert lower - 1e-6 <= ours <= upper + 1e-6 + 1e-6 * abs(upper)


# ------------------------------------------------------------------------- symmetry, shapes

@FAST
@given(fleet)
def test_mirror_symmetric_scene_gives_mirrored_commands(case):
    """Reflecting the scene in the x-z plane reflects every command (plain ORCA)."""
    seed, n, dim, box, tau, max_nb, with_band = case
    params = OrcaParams(time_horizon_s=tau, max_neighbors=max_nb, symmetry_breaking_rad=0.0)
    ids, pos, vel, pref, bands = random_fleet(seed, n, dim, box, with_band)
    flip = np.array([1.0, -1.0, 1.0])
    a = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands)
    b = orca_batch(ids, pos * flip, vel * flip, pref * flip, params, dim=dim, z_bands=bands)
    assert np.allclose(a.velocities * flip, b.velocities, atol=1e-7)


def test_symmetric_pair_gets_point_symmetric_commands():
    params = PLAIN
    pos = np.array([[-90.0, 10.0, 500.0], [90.0, -10.0, 500.0]])
    vel = np.array([[15.0, 0.0, 0.0], [-15.0, 0.0, 0.0]])
    res = orca_batch([3, 4], pos, vel, vel, params)
    assert np.allclose(res.velocities[0], -res.velocities[1], atol=1e-12)
    assert res.velocities[0][1] > 0  # it turns away from the other


@pytest.mark.parametrize('gap_m', [150.0, 200.0])
def test_exact_vertical_head_on_gets_point_symmetric_commands(gap_m):
    """One above the other, closing along the line of sight (a tube climb meeting a descent):
    the horizontal escape is shared, each one moving to its own side, not both to +x.
    """
    pos = np.array([[0.0, 0.0, 400.0], [0.0, 0.0, 400.0 + gap_m]])
    vel = np.array([[0.0, 0.0, 20.0], [0.0, 0.0, -20.0]])
    res = orca_batch([3, 4], pos, vel, vel, PLAIN, dim=3)
    assert np.isfinite(res.velocities).all()
    assert np.abs(res.velocities[:, :2]).max() > 1.0     # it does sidestep
    assert np.allclose(res.velocities[0], -res.velocities[1], atol=1e-12)


@pytest.mark.parametrize('params', [
    OrcaParams(safety_radius_m=1e4, detection_radius_m=4e4, time_horizon_s=1e-3,
               time_step_s=1e-3),
    OrcaParams(safety_radius_m=1e4, detection_radius_m=4e4, max_speed_mps=1e-3)])
def test_speed_bound_holds_when_constraints_lie_far_beyond_it(params):
    """r_s / dt many orders above v_max puts the ORCA lines ~1e7 v_max away, where the
    incremental programs lose digits; the command must still respect the speed bound.
    """
    rng = np.random.default_rng(5)
    v_max = params.max_speed_mps
    for _ in range(1500):
        for dim in (2, 3):
            n = int(rng.integers(1, 5))
            scale = 10 ** rng.uniform(-3, 4)
            p = rng.normal(size=3) * scale
            cmd = orca_velocity(0, p, rng.normal(size=3) * v_max, rng.normal(size=3) * v_max,
                                np.arange(1, n + 1), p + rng.normal(size=(n, 3)) * scale,
                                rng.normal(size=(n, 3)) * v_max, params, dim)
            assert np.isfinite(cmd).all()
            assert np.linalg.norm(cmd) <= v_max * (1 + 1e-12)


@FAST
@given(st.floats(-100, 100), st.floats(-100, 100), st.floats(-100, 100),
       st.sampled_from([2, 3]))
def test_no_neighbours_gives_preferred_clipped(px, py, pz, dim):
    params = OrcaParams()
    pref = np.array([px, py, pz if dim == 3 else 0.0])
    cmd = orca_velocity(1, [0, 0, 500], [3, 4, 0], pref, [], np.zeros((0, 3)),
                        np.zeros((0, 3)), params, dim=dim)
    speed = np.linalg.norm(pref)
    expected = pref if speed <= params.max_speed_mps else pref / speed * params.max_speed_mps
    assert np.allclose(cmd, expected, atol=1e-12)
    far = orca_velocity(1, [0, 0, 500], [3, 4, 0], pref, [2], [[200.001, 0, 500]],
                        [[-20, 0, 0]], params, dim=dim)
    assert np.allclose(far, expected, atol=1e-12)


@FAST
@given(fleet)
def test_batch_equals_single_agent_calls(case):
    seed, n, dim, box, tau, max_nb, with_band = case
    params = OrcaParams(time_horizon_s=tau, max_neighbors=max_nb)
    ids, pos, vel, pref, bands = random_fleet(seed, n, dim, box, with_band)
    res = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands)
    for i in range(n):
        others = np.arange(n) != i
        single = orca_velocity(ids[i], pos[i], vel[i], pref[i], ids[others], pos[others],
                               vel[others], params, dim=dim,
                               z_band=None if bands is None else tuple(bands[i]))
        assert np.allclose(single, res.velocities[i], rtol=0, atol=1e-12)


@FAST
@given(fleet)
def test_batch_does_not_depend_on_row_order(case):
    seed, n, dim, box, tau, max_nb, with_band = case
    params = OrcaParams(time_horizon_s=tau, max_neighbors=max_nb)
    ids, pos, vel, pref, bands = random_fleet(seed, n, dim, box, with_band)
    perm = np.random.default_rng(seed + 1).permutation(n)
    a = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands)
    b = orca_batch(ids[perm], pos[perm], vel[perm], pref[perm], params, dim=dim,
                   z_bands=None if bands is None else bands[perm])
    assert np.allclose(a.velocities[perm], b.velocities, rtol=0, atol=1e-9)


def test_agent_index_selects_rows():
    ids, pos, vel, pref, _ = random_fleet(5, 30, 2, 300.0, False)
    full = orca_batch(ids, pos, vel, pref, OrcaParams())
    part = orca_batch(ids, pos, vel, pref, OrcaParams(), agent_index=[4, 0, 29])
    assert np.array_equal(part.velocities, full.velocities[[4, 0, 29]])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleet, st.booleans())
def test_threads_and_subsets_give_the_same_bits(case, tie_break):
    """Multi-threaded == single-threaded == any subset of agents (agent_index), bit for bit:
    the distributed hosts compute subsets and must equal the batch runner.
    """
    seed, n, dim, box, tau, max_nb, with_band = case
    params = OrcaParams(time_horizon_s=tau, max_neighbors=max_nb, goal_tie_break=tie_break)
    ids, pos, vel, pref, bands = random_fleet(seed, 3 * n, dim, box / 2, with_band)
    one = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands)
    two = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands, threads=2)
    assert np.array_equal(one.velocities, two.velocities)
    assert np.array_equal(one.feasible, two.feasible)
    assert np.array_equal(one.n_neighbours, two.n_neighbours)
    subset = np.random.default_rng(seed).permutation(3 * n)[:n]
    for threads in (1, 2):
        part = orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands,
                          agent_index=subset, threads=threads)
        assert np.array_equal(part.velocities, one.velocities[subset])
        assert np.array_equal(part.feasible, one.feasible[subset])


def test_threads_must_be_a_positive_integer():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match='threads'):
            orca_batch([1], np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), OrcaParams(),
                       threads=bad)


# ------------------------------------------------------------------------- reference mode

def test_rvo2_reference_switches_every_extension_off():
    ref = OrcaParams.rvo2_reference(time_horizon_s=3.0)
    assert ref.time_horizon_s == 3.0
    assert (ref.symmetry_breaking_rad, ref.goal_tie_break, ref.altitude_band,
            ref.geofence) == (0.0, False, False, False)
    ids, pos, vel, pref, bands = random_fleet(8, 40, 3, 250.0, True)
    fences = np.full((40, 1, 3), np.nan)
    fences[:, 0] = [1.0, 0.0, -0.5]          # would push everyone west
    with_all = orca_batch(ids, pos, vel, pref, ref, dim=3, z_bands=bands, fences=fences)
    without = orca_batch(ids, pos, vel, pref, ref, dim=3)
    assert np.array_equal(with_all.velocities, without.velocities)   # band, fence ignored
    plain = OrcaParams(time_horizon_s=3.0, symmetry_breaking_rad=0.0, goal_tie_break=False)
    assert np.array_equal(without.velocities,
                          orca_batch(ids, pos, vel, pref, plain, dim=3).velocities)


def test_integrate_rvo2_takes_the_command_as_velocity():
    p = np.array([[0.0, 0.0, 500.0], [10.0, 0.0, 500.0]])
    v = np.array([[1.0, 2.0, 0.0], [-3.0, 0.0, 0.5]])
    p2, v2 = integrate_rvo2(p, v, 2.0)
    assert np.array_equal(p2, p + 2.0 * v) and np.array_equal(v2, v) and v2 is not v


def test_neighbour_selection_nearest_first_ties_by_id():
    params = OrcaParams(max_neighbors=1, symmetry_breaking_rad=0.0)
    p, v, pref = [0, 0, 500], [10, 0, 0], [10, 0, 0]
    # two neighbours at the same distance on either side, closing in: id 5 must be chosen
    nb_pos = np.array([[120.0, 40.0, 500.0], [120.0, -40.0, 500.0]])
    nb_vel = np.array([[-15.0, 0.0, 0.0], [-15.0, 0.0, 0.0]])
    both = orca_velocity(1, p, v, pref, [9, 5], nb_pos, nb_vel, params)
    only5 = orca_velocity(1, p, v, pref, [5], nb_pos[1:], nb_vel[1:], params)
    only9 = orca_velocity(1, p, v, pref, [9], nb_pos[:1], nb_vel[:1], params)
    assert np.array_equal(both, only5) and not np.allclose(both, only9)
    # nearest wins over id
    nb_pos[0, 0] = 110.0
    assert np.array_equal(orca_velocity(1, p, v, pref, [9, 5], nb_pos, nb_vel, params),
                          orca_velocity(1, p, v, pref, [9], nb_pos[:1], nb_vel[:1], params))


# ------------------------------------------------------------------------- altitude band

@FAST
@given(st.floats(300.0, 700.0), st.floats(-20, 20), st.integers(0, 2**31 - 1))
def test_band_bounds_vertical_speed(z, vz_pref, seed):
    """v_z stays within the band over one step, even among traffic (hard constraints)."""
    params = OrcaParams()
    rng = np.random.default_rng(seed)
    nb_pos = np.c_[rng.uniform(-150, 150, (6, 2)), rng.uniform(z - 60, z + 60, 6)]
    nb_vel = rng.uniform(-20, 20, (6, 3))
    cmd = orca_velocity(0, [0, 0, z], [0, 0, 0], [5, 0, vz_pref], np.arange(1, 7), nb_pos,
                        nb_vel, params, dim=3, z_band=(450.0, 550.0))
    cap = 0.999 * params.max_speed_mps
    lo = min((450.0 - z) / params.time_step_s, cap)
    hi = max((550.0 - z) / params.time_step_s, -cap)
    assert lo - 1e-9 <= cmd[2] <= hi + 1e-9


def test_zero_thickness_band_flies_level():
    params = OrcaParams()
    cmd = orca_velocity(0, [0, 0, 500], [0, 0, 0], [10, 0, 8], [1], [[120, 5, 500]],
                        [[-20, 0, 0]], params, dim=3, z_band=(500.0, 500.0))
    assert abs(cmd[2]) <= 1e-9 and np.isfinite(cmd).all()


def test_zero_thickness_band_off_the_aircraft_altitude_is_still_hard():
    """A band z_min = z_max away from the aircraft pins v_z = (z_band - z) / dt, with or
    without traffic: the two antiparallel hard planes touch, and rounding in the projection
    onto one of them must not make the pair look infeasible (which dropped the band).
    """
    params = OrcaParams()
    rng = np.random.default_rng(3)
    for _ in range(3000):
        z = rng.uniform(300.0, 700.0)
        band_z = z + rng.uniform(-15.0, 15.0)
        n_nb = int(rng.integers(0, 3))
        nb_pos = np.c_[rng.uniform(-180, 180, (n_nb, 2)), rng.uniform(z - 50, z + 50, n_nb)]
        nb_vel = rng.uniform(-20, 20, (n_nb, 3))
        cmd, feasible, _ = _orca_velocity(0, [0, 0, z], rng.normal(size=3) * 10,
                                       rng.normal(size=3) * 20, np.arange(1, n_nb + 1), nb_pos,
                                       nb_vel, params, dim=3, z_band=(band_z, band_z))
        want = (band_z - z) / params.time_step_s
        assert abs(cmd[2] - want) <= 1e-6, (z, band_z, cmd)
        assert np.linalg.norm(cmd) <= params.max_speed_mps * (1 + 1e-12)
        if n_nb == 0:
            assert feasible, (z, band_z, cmd)

# ------------------------------------------------------------------------- deadlock

def test_symmetric_ring_does_not_deadlock():
    """A perfectly symmetric ring (plain ORCA's deadlock case) completes with the default."""
    n, radius = 24, 1000.0
    params = OrcaParams()
    ang = 2 * np.pi * np.arange(n) / n
    pos = np.c_[radius * np.cos(ang), radius * np.sin(ang), np.full(n, 500.0)]
    goals = pos * [-1, -1, 1]
    vel = np.zeros((n, 3))
    done = np.zeros(n, bool)
    for _ in range(800):
        a = np.flatnonzero(~done)
        if not a.size:
            break
        to_goal = goals[a] - pos[a]
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        pref = to_goal / np.maximum(dist, 1e-9) * np.minimum(20.0, dist)
        vel[a] = orca_batch(a, pos[a], vel[a], pref, params).velocities
        pos[a] += vel[a]
        done[a[np.linalg.norm(goals[a] - pos[a], axis=1) < 1.0]] = True
    assert done.all()


# ------------------------------------------------------------------------- bad input

@pytest.mark.parametrize('field, value', [
    ('safety_radius_m', -1.0), ('detection_radius_m', -5.0), ('detection_radius_m', 0.0),
    ('max_speed_mps', 0.0), ('time_horizon_s', float('nan')), ('time_step_s', -1.0),
    ('max_neighbors', -1), ('max_neighbors', 2.5), ('symmetry_breaking_rad', -0.1),
    ('safety_radius_m', float('inf')), ('goal_tie_break', 1), ('altitude_band', 'yes'),
    ('geofence', None)])
def test_params_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        OrcaParams(**{field: value})


@pytest.mark.parametrize('which', ['position', 'velocity', 'preferred_velocity'])
@pytest.mark.parametrize('bad', [float('nan'), float('inf')])
def test_single_call_rejects_non_finite_state(which, bad):
    args = {'position': [0, 0, 500.0], 'velocity': [1, 0, 0.0],
            'preferred_velocity': [20, 0, 0.0]}
    args[which][1] = bad
    with pytest.raises(ValueError, match=f'aircraft 17: {which}'):
        orca_velocity(17, args['position'], args['velocity'], args['preferred_velocity'],
                      [1], [[100, 0, 500]], [[0, 0, 0]], OrcaParams())


def test_single_call_rejects_bad_neighbours():
    params = OrcaParams()
    with pytest.raises(ValueError, match='aircraft 17: its own id'):
        orca_velocity(17, [0, 0, 0], [0, 0, 0], [1, 0, 0], [3, 17], [[90, 0, 0], [0, 90, 0]],
                      [[0, 0, 0], [0, 0, 0]], params)
    with pytest.raises(ValueError, match=r'aircraft 17: non-finite state of neighbour\(s\) \[3\]'):
        orca_velocity(17, [0, 0, 0], [0, 0, 0], [1, 0, 0], [3], [[np.nan, 0, 0]], [[0, 0, 0]],
                      params)
    with pytest.raises(ValueError, match='aircraft 17: duplicate neighbour ids'):
        orca_velocity(17, [0, 0, 0], [0, 0, 0], [1, 0, 0], [3, 3], [[90, 0, 0], [0, 90, 0]],
                      [[0, 0, 0], [0, 0, 0]], params)
    with pytest.raises(ValueError, match='aircraft 17: z_band'):
        orca_velocity(17, [0, 0, 0], [0, 0, 0], [1, 0, 0], [], [], [], params, dim=3,
                      z_band=(10.0, 0.0))


def test_batch_excludes_and_reports_bad_rows():
    ids, pos, vel, pref, _ = random_fleet(3, 12, 2, 200.0, False)
    pos[2, 0] = np.nan
    vel[5, 1] = np.inf
    pref[7, 0] = np.nan
    res = orca_batch(ids, pos, vel, pref, OrcaParams())
    bad = {int(ids[2]), int(ids[5]), int(ids[7])}
    assert set(res.excluded) == bad
    assert 'non-finite position' in res.excluded[int(ids[2])]
    assert 'non-finite velocity' in res.excluded[int(ids[5])]
    assert 'preferred' in res.excluded[int(ids[7])]
    good = [i for i in range(12) if i not in (2, 5, 7)]
    assert np.isfinite(res.velocities).all()
    assert not res.velocities[[2, 5, 7]].any()
    # the good rows equal single calls that see the valid traffic (pref-NaN row 7 included)
    seen = [i for i in range(12) if i not in (2, 5)]
    for i in good:
        others = [j for j in seen if j != i]
        single = orca_velocity(ids[i], pos[i], vel[i], pref[i], ids[others], pos[others],
                               vel[others], OrcaParams())
        assert np.allclose(single, res.velocities[i], rtol=0, atol=1e-12)


def test_batch_excludes_duplicate_ids():
    ids, pos, vel, pref, _ = random_fleet(4, 8, 3, 200.0, False)
    ids[3] = ids[6]
    res = orca_batch(ids, pos, vel, pref, OrcaParams(), dim=3)
    assert set(res.excluded) == {int(ids[3])}
    assert 'appears 2 times' in res.excluded[int(ids[3])]
    assert not res.velocities[[3, 6]].any() and not res.feasible[[3, 6]].any()
    assert np.isfinite(res.velocities).all()


def test_batch_rejects_bad_shapes():
    with pytest.raises(ValueError, match='positions'):
        orca_batch([1, 2], np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((2, 3)), OrcaParams())
    with pytest.raises(ValueError, match='dim'):
        orca_batch([1], np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), OrcaParams(),
                   dim=4)
