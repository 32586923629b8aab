"""The goal tie-break never ends deeper than the fallback it breaks the ties of.

OrcaParams.goal_tie_break re-solves an infeasible program for the velocity closest to the
preferred one among those whose maximal soft penetration does not exceed the fallback's
(+1e-10 m/s). Property, 2D and 3D, with and without hard constraints: with the tie-break on,
the maximal soft penetration exceeds the fallback's by at most 1e-9 m/s and the hard
constraints hold as well as they did. Constraint sets are drawn at random, with near-parallel
cases built on purpose (a plane nearly parallel to the line where two others meet: lp1 used to
skip it as parallel up to ~0.2 degrees and end ~0.01-0.1 m/s inside it; nearly parallel pairs),
and from crowds around an agent through the whole ORCA step.
"""

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np

from uam_avoidance import orca_kernels
from uam_avoidance.orca import _orca_velocity, OrcaParams

V_MAX = 20.0
TOLERANCE = 1e-9
PROPERTY = settings(max_examples=1000, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def unit(v):
    return v / np.linalg.norm(v)


def penetration(points, dirs, v, dim):
    """Penetration of v into each constraint [m/s] (<= 0: satisfied), orca_lp conventions."""
    if dim == 2:
        d = points[:, :2] - v[:2]
        return dirs[:, 0] * d[:, 1] - dirs[:, 1] * d[:, 0]
    return np.einsum('ij,ij->i', dirs, points - v)


def random_constraints(rng, dim, n_soft, n_hard, near_parallel):
    """(points, dirs, goal) : constraint rows, n_hard hard ones first (feasible together within
    v_max), then soft ones closing in from all sides (usually infeasible), with near-parallel
    cases; and a preferred velocity (near the near-parallel geometry when there is one).
    """
    goal = rng.uniform(-25, 25, 3) * ([1, 1, 1] if dim == 3 else [1, 1, 0])
    points, dirs = [], []
    if dim == 3:
        if n_hard:
            lo, hi = sorted(rng.uniform(-8, 8, 2))
            points += [[0, 0, lo], [0, 0, hi]][:n_hard]
            dirs += [[0, 0, 1.0], [0, 0, -1.0]][:n_hard]
        for _ in range(n_soft):
            n = unit(rng.normal(size=3))
            points.append(n * rng.uniform(-4, 14))
            dirs.append(n)
    else:
        for _ in range(n_hard):   # fence-like lines, each keeping the origin allowed
            phi = rng.uniform(0, 2 * np.pi)
            normal = np.array([np.cos(phi), np.sin(phi)])
            offset = rng.uniform(2, 15)
            # allowed side of direction d is its left: det(d, P - v) <= 0
            points.append([*(normal * offset), 0.0])
            dirs.append([-normal[1], normal[0], 0.0])
        for _ in range(n_soft):
            phi = rng.uniform(0, 2 * np.pi)
            normal = np.array([np.cos(phi), np.sin(phi)])   # allowed: normal . v >= c
            c = rng.uniform(-4, 14)
            points.append([*(normal * c), 0.0])
            dirs.append([normal[1], -normal[0], 0.0])
    points, dirs = np.array(points, float), np.array(dirs, float)
    soft = np.arange(n_hard, len(points))
    if near_parallel and len(soft) >= 3:
        a, b, c = rng.choice(soft, 3, replace=False)
        # tilt [rad] around the reference's parallel tests (it skipped up to ~3e-3 rad in 3D
        # and 1e-5 in 2D)
        tilt = 10 ** (rng.uniform(-6, -2) if dim == 3 else rng.uniform(-8, -4))
        hard_one = n_hard and rng.random() < 0.5
        if dim == 3 and hard_one:
            # the line where planes a and b meet nearly parallel to a band plane, near it
            k = int(rng.integers(n_hard))
            theta = rng.uniform(0, 2 * np.pi)
            line_dir = unit([np.cos(theta), np.sin(theta), np.sin(tilt)])
            x = np.r_[rng.uniform(-5, 5, 2), points[k, 2] + rng.uniform(-0.5, 0.5)]
            for row in (a, b):
                dirs[row] = unit(np.cross(line_dir, rng.normal(size=3)))
                points[row] = x
            goal = x + line_dir * rng.choice([-1, 1]) * rng.uniform(5, 30)
        elif dim == 3:
            # plane c nearly parallel to the line where planes a and b meet, passing near it
            line_dir = unit(np.cross(dirs[a], dirs[b]))
            across = unit(np.cross(line_dir, rng.normal(size=3)))
            dirs[c] = unit(np.cos(tilt) * across + np.sin(tilt) * line_dir)
            x = np.linalg.lstsq(np.array([dirs[a], dirs[b]]),
                                np.array([dirs[a] @ points[a], dirs[b] @ points[b]]),
                                rcond=None)[0]
            points[c] = x + dirs[c] * rng.uniform(-0.5, 0.5)
            # a goal along that line on the side where plane c cuts into it
            goal = x - np.sign(dirs[c] @ line_dir) * line_dir * rng.uniform(5, 30)
        else:
            # line a nearly parallel to line c (a hard one if there is one), close to it
            ref = int(rng.integers(n_hard)) if hard_one else c
            rot = np.array([[np.cos(tilt), -np.sin(tilt)], [np.sin(tilt), np.cos(tilt)]])
            dirs[a, :2] = rot @ dirs[ref, :2]
            points[a] = points[ref] + np.r_[rng.uniform(-0.5, 0.5, 2), 0.0]
            goal = points[a] + dirs[a] * rng.choice([-1, 1]) * rng.uniform(5, 30)
        if len(soft) >= 4 and rng.random() < 0.5:
            # and a nearly parallel (or antiparallel) pair
            d = [x for x in soft if x not in (a, b, c)][0]
            sign = 1.0 if rng.random() < 0.5 else -1.0
            dirs[d] = unit(sign * dirs[b] + rng.normal(size=3) * 10 ** rng.uniform(-7, -2)
                           * ([1, 1, 1] if dim == 3 else [1, 1, 0]))
            points[d] = points[b] + rng.normal(size=3) * rng.uniform(0, 1) * (
                [1, 1, 1] if dim == 3 else [1, 1, 0])
    order = np.r_[np.arange(n_hard), rng.permutation(soft)]
    return np.ascontiguousarray(points[order]), np.ascontiguousarray(dirs[order]), goal


def check(points, dirs, n_hard, dim, opt):
    fallback, feasible = orca_kernels.solve_constraints(dim, points, dirs, n_hard, V_MAX, opt,
                                                        False)
    if feasible:
        return False
    tie, _ = orca_kernels.solve_constraints(dim, points, dirs, n_hard, V_MAX, opt, True)
    pen_fb = penetration(points, dirs, fallback, dim)
    pen_tie = penetration(points, dirs, tie, dim)
    assert pen_tie[n_hard:].max() <= pen_fb[n_hard:].max() + TOLERANCE, (
        pen_tie[n_hard:].max() - pen_fb[n_hard:].max())
    if n_hard:
        assert pen_tie[:n_hard].max() <= max(pen_fb[:n_hard].max(), 0.0) + TOLERANCE
    assert np.linalg.norm(tie) <= V_MAX * (1 + 1e-12)
    return True


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]), st.integers(3, 16),
       st.integers(0, 2), st.booleans())
def test_tie_break_never_exceeds_the_fallback_penetration(seed, dim, n_soft, n_hard,
                                                          near_parallel):
    rng = np.random.default_rng(seed)
    points, dirs, goal = random_constraints(rng, dim, n_soft, n_hard, near_parallel)
    check(points, dirs, n_hard, dim, goal)


def test_near_parallel_cases_are_infeasible_and_checked_in_bulk():
    """Many deliberate near-parallel sets at once (the hypothesis test samples them too):
    most are infeasible, and the property holds on every one.
    """
    rng = np.random.default_rng(20261215)
    infeasible = {2: 0, 3: 0}
    for _ in range(4000):
        dim = int(rng.choice([2, 3]))
        n_hard = int(rng.integers(0, 3))
        points, dirs, goal = random_constraints(rng, dim, int(rng.integers(3, 16)), n_hard,
                                                True)
        infeasible[dim] += check(points, dirs, n_hard, dim, goal)
    assert min(infeasible.values()) > 500


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]), st.booleans())
def test_tie_break_in_a_crowd_never_exceeds_the_fallback(seed, dim, with_band):
    """The whole ORCA step of an agent in a crowd closing in (usually infeasible)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 16))
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = rng.uniform(40.0, 160.0, n)
    nb_pos = np.c_[rad * np.cos(ang), rad * np.sin(ang),
                   rng.uniform(-40, 40, n) if dim == 3 else np.zeros(n)] + [0, 0, 500]
    nb_vel = -(nb_pos - [0, 0, 500]) / rad[:, None] * rng.uniform(5, 20, (n, 1))
    if dim == 3:
        nb_vel[:, 2] += rng.uniform(-3, 3, n)
    p = np.array([0.0, 0.0, 500.0 + (rng.uniform(-45, 45) if dim == 3 else 0.0)])
    v = rng.uniform(-10, 10, 3) * ([1, 1, 1] if dim == 3 else [1, 1, 0])
    pref = rng.uniform(-20, 20, 3) * ([1, 1, 1] if dim == 3 else [1, 1, 0])
    band = (450.0, 550.0) if (dim == 3 and with_band) else None
    ids = np.arange(1, n + 1)
    results = {}
    for tie in (False, True):
        params = OrcaParams(symmetry_breaking_rad=0.0, goal_tie_break=tie)
        results[tie] = _orca_velocity(0, p, v, pref, ids, nb_pos, nb_vel, params, dim=dim,
                                      z_band=band)
    if results[False][1]:
        assert np.array_equal(results[False][0], results[True][0])   # feasible: no tie-break
        return
    params = OrcaParams(symmetry_breaking_rad=0.0)
    points, dirs, n_hard = orca_kernels.constraints_one(
        dim, 0, p, v, ids, nb_pos, nb_vel, params.safety_radius_m, params.detection_radius_m,
        params.max_speed_mps, params.time_horizon_s, params.time_step_s, params.max_neighbors,
        band is not None, *(band or (0.0, 0.0)), np.zeros((0, 3)))
    pen_fb = penetration(points, dirs, results[False][0], dim)
    pen_tie = penetration(points, dirs, results[True][0], dim)
    assert pen_tie[n_hard:].max() <= pen_fb[n_hard:].max() + TOLERANCE
    if n_hard:
        assert pen_tie[:n_hard].max() <= 1e-9


def test_tie_break_slides_towards_the_goal_where_the_fallback_stops():
    """Squeezed between two opposed neighbours: the fallback's minimum is a segment; the
    reference returns a point of it regardless of the goal, the tie-break the one nearest
    the preferred velocity (along the free direction).
    """
    nb_pos = [[0, 60, 500], [0, -60, 500]]
    nb_vel = [[0, -20, 0], [0, 20, 0]]
    for goal in ([20.0, 0, 0], [-20.0, 0, 0]):
        args = (0, [0, 0, 500], [0, 0, 0], goal, [1, 2], nb_pos, nb_vel)
        plain, feasible, _ = _orca_velocity(*args, OrcaParams(symmetry_breaking_rad=0.0))
        tie, _, _ = _orca_velocity(*args, OrcaParams(symmetry_breaking_rad=0.0,
                                                     goal_tie_break=True))
        assert not feasible
        assert np.allclose(tie, goal, atol=1e-6)
        assert abs(plain[0]) == 20.0     # one end of the segment, the same for both goals
    assert np.linalg.norm(plain - goal) > 30.0    # it was the other end for this goal
