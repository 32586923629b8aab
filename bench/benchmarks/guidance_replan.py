"""Replan time of the 'fast' route guidance (Alg. 1 + 3 + 4) for growing fleets."""

import statistics
import sys

NAME = 'guidance-replan'
DESCRIPTION = ("replan time of the 'fast' planner, N = 10..5000 aircraft, default and "
               'two-layer networks (cold = empty candidate cache)')


def _random_points(airspace, rng, n):
    import numpy as np
    pts = []
    extent = airspace.centres[:, :2].max() + airspace.region_radius_m
    while len(pts) < n:
        m = 4 * n
        layer = rng.integers(0, airspace.n_layers, m)
        z = rng.uniform(airspace.layer_z_min_m[layer], airspace.layer_z_max_m[layer])
        p = np.c_[rng.uniform(-extent, extent, (m, 2)), z]
        pts.extend(p[airspace.is_inside(p)].tolist())
    return np.array(pts[:n])


def run(quick):
    import numpy as np

    from uam_common.airspace import Airspace, AirspaceConfig
    from uam_guidance.planner import make_planner

    sizes = [10, 250, 1000] if quick else [10, 50, 250, 1000, 5000]
    repeats = 3 if quick else 7
    networks = {'default': AirspaceConfig(), 'two-layer': AirspaceConfig.two_layer()}
    records = []
    for network, config in networks.items():
        airspace = Airspace(config)
        rng = np.random.default_rng(0)
        warm = make_planner('fast', airspace)          # numba kernels loaded before timing
        warm.plan(np.arange(4), _random_points(airspace, rng, 4), _random_points(airspace, rng, 4))
        for n in sizes:
            origins = _random_points(airspace, rng, n)
            destinations = _random_points(airspace, rng, n)
            ids = np.arange(n)
            planner = make_planner('fast', airspace)
            cold = planner.plan(ids, origins, destinations)
            times = []
            for _ in range(repeats):
                # Replanning: the aircraft have moved a little (same flights, new origins).
                moved = origins + np.c_[rng.uniform(-30, 30, (n, 2)), np.zeros(n)]
                moved[~airspace.is_inside(moved)] = origins[~airspace.is_inside(moved)]
                times.append(planner.plan(ids, moved, destinations).plan_ms)
            record = {'n_aircraft': n, 'network': network, 'method': 'fast',
                      'replan_ms': statistics.median(times), 'replan_max_ms': max(times),
                      'cold_ms': cold.plan_ms, 'n_planned': len(cold.paths),
                      'n_failed': len(cold.failures)}
            print(f'{NAME}: {record}', file=sys.stderr)
            records.append(record)
    return records
