"""Exact search vs the fast approximation (Alg. 4) on the Alg. 3 cost: time and cost gap."""

import statistics
import sys
import time

NAME = 'guidance-gap'
DESCRIPTION = ('exhaustive (branch and bound, and plain enumeration) vs fast approximation, '
               'N = 2..10 aircraft, >= 20 random OD sets each: times and relative cost gap')

TIME_LIMIT_S = 60.0          # stop growing N once one exact search takes longer than this
ENUMERATION_MAX_SPACE = 2e7  # plain enumeration only while the joint space is this small
MIN_OD_DISTANCE_M = 1000.0   # OD pairs at least this far apart (several candidate paths each)


def _random_points(airspace, rng, n):
    import numpy as np
    pts = []
    extent = airspace.centres[:, :2].max() + airspace.region_radius_m
    while len(pts) < n:
        p = np.c_[rng.uniform(-extent, extent, (4 * n, 2)), np.full(4 * n, 500.0)]
        pts.extend(p[airspace.is_inside(p)].tolist())
    return np.array(pts[:n])


def _od_pairs(airspace, rng, n):
    import numpy as np
    o, d = np.zeros((0, 3)), np.zeros((0, 3))
    while o.shape[0] < n:
        a, b = _random_points(airspace, rng, 4 * n), _random_points(airspace, rng, 4 * n)
        far = np.linalg.norm(a - b, axis=1) >= MIN_OD_DISTANCE_M
        o, d = np.vstack([o, a[far]]), np.vstack([d, b[far]])
    return o[:n], d[:n]


def run(quick):
    import numpy as np

    from uam_common.airspace import Airspace, AirspaceConfig
    from uam_guidance.planner import make_planner
    from uam_guidance.prediction import predict_trajectories

    sizes = list(range(2, 7)) if quick else list(range(2, 11)) + [12, 15, 20]
    n_sets = 6 if quick else 20
    airspace = Airspace(AirspaceConfig())
    fast = make_planner('fast', airspace)
    improved = make_planner('fast', airspace, improvement_passes=3)
    exact = make_planner('exhaustive', airspace)
    enumerate_all = make_planner('exhaustive', airspace, prune=False)
    rng = np.random.default_rng(2025)
    warm_o, warm_d = _random_points(airspace, rng, 3), _random_points(airspace, rng, 3)
    for planner in (fast, improved, exact, enumerate_all):   # load numba kernels before timing
        planner.plan(np.arange(3), warm_o, warm_d)
    records = []
    for n in sizes:
        exact_ms, approx_ms, enum_ms, gaps, nodes, spaces, differ = [], [], [], [], [], [], []
        improved_ms, improved_gaps, predicted_gaps = [], [], []
        slowest = 0.0
        for _ in range(n_sets):
            ids = np.arange(n)
            o, d = _od_pairs(airspace, rng, n)
            fast.plan(ids, o, d)                              # fill the candidate caches
            exact.plan(ids, o, d)
            a = fast.plan(ids, o, d)
            b = improved.plan(ids, o, d)
            started = time.perf_counter()
            e = exact.plan(ids, o, d)
            slowest = max(slowest, time.perf_counter() - started)
            if not e.stats['complete']:
                raise RuntimeError(f'exhaustive search incomplete at N={n}')
            approx_ms.append(a.plan_ms)
            exact_ms.append(e.plan_ms)
            gaps.append(100.0 * (a.cost_s - e.cost_s) / e.cost_s if e.cost_s > 0 else 0.0)
            # The same two joint paths under the 4D prediction (Alg. 2).
            pa, pe = (predict_trajectories(airspace, [r.paths[i].waypoints for i in ids],
                                           horizon_s=1e5).total_cost_s for r in (a, e))
            predicted_gaps.append(100.0 * (pa - pe) / pe)
            improved_ms.append(b.plan_ms)
            improved_gaps.append(100.0 * (b.cost_s - e.cost_s) / e.cost_s if e.cost_s > 0
                                 else 0.0)
            nodes.append(e.stats['nodes'])
            spaces.append(e.stats['joint_space'])
            differ.append(sum(not np.array_equal(a.paths[i].waypoints, e.paths[i].waypoints)
                              for i in ids))
            if e.stats['joint_space'] <= ENUMERATION_MAX_SPACE:
                enumerate_all.plan(ids, o, d)
                enum_ms.append(enumerate_all.plan(ids, o, d).plan_ms)
        record = {'n_aircraft': n, 'n_sets': n_sets,
                  'exact_ms': statistics.mean(exact_ms), 'approx_ms': statistics.mean(approx_ms),
                  'gap_mean_pct': statistics.mean(gaps), 'gap_max_pct': max(gaps),
                  'share_with_gap_pct': 100.0 * sum(g > 1e-9 for g in gaps) / len(gaps),
                  'aircraft_differing_mean': statistics.mean(differ),
                  'predicted_gap_mean_pct': statistics.mean(predicted_gaps),
                  'improved_ms': statistics.mean(improved_ms),
                  'improved_gap_mean_pct': statistics.mean(improved_gaps),
                  'improved_gap_max_pct': max(improved_gaps),
                  'bnb_nodes_mean': statistics.mean(nodes),
                  'joint_space_mean': statistics.mean(spaces),
                  'enumerate_ms': (statistics.mean(enum_ms) if len(enum_ms) == n_sets
                                   else ''),
                  }
        print(f'{NAME}: {record}', file=sys.stderr)
        records.append(record)
        if slowest > TIME_LIMIT_S:
            print(f'{NAME}: stopping, exact search took {slowest:.0f} s at N={n}', file=sys.stderr)
            break
    return records
