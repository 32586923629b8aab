"""Steps per wall second of the in-process batch runner, baseline and guidance."""

import os
import sys
import time

NAME = 'sim-batch'
DESCRIPTION = ('batch runner steps/s and RSS, baseline and guidance, 250 and 1000 simultaneous '
               'aircraft (2D, uniform OD, about 40 aircraft/km^2)')

# n_aircraft -> rings of the hex layer: 37 regions (6.0 km^2) and 169 regions (27.4 km^2).
RINGS = {250: 3, 1000: 7}
MIN_TRIP_M = {250: 1500.0, 1000: 2500.0}


def _rss_mb():
    with open('/proc/self/statm', encoding='ascii') as handle:
        resident_pages = int(handle.read().split()[1])
    return resident_pages * os.sysconf('SC_PAGE_SIZE') / 2 ** 20


def scenario_dict(n_aircraft, strategy, steps):
    """All aircraft depart at t = 0 on long trips (>= 1.5 km, 2.5 km), so all stay airborne."""
    return {
        'name': f'bench_{n_aircraft}', 'seed': 1, 'duration_s': float(steps), 'dim': 2,
        'strategy': strategy, 'record_trajectories': False,
        'airspace': {'rings': RINGS[n_aircraft]},
        'guidance': {'planner': 'fast', 'replan_period_s': 60.0},
        'demand': {'inflow': [{
            'name': 'uniform', 'origin': {'regions': 'all', 'spread_m': 216.0},
            'destination': {'regions': 'all', 'spread_m': 216.0}, 'count': n_aircraft,
            'departure_s': 0.0, 'min_trip_m': MIN_TRIP_M[n_aircraft]}],
            'departure_clearance_m': 0.0},
    }


def run(quick):
    from uam_sim.scenario import scenario_from_dict
    from uam_sim.simulation import InProcessController, Simulation

    steps = 20 if quick else 60
    sizes = [250, 1000]
    records = []
    # Warm-up: numba compilation (cached on disk after the first run) stays out of the figures.
    warm = scenario_from_dict(scenario_dict(250, 'guidance', 3), source='<bench warm-up>')
    sim = Simulation(warm)
    controller = InProcessController(warm, sim.airspace)
    while not sim.done:
        sim.step(controller)
    for n_aircraft in sizes:
        for strategy in ('baseline', 'guidance'):
            scenario = scenario_from_dict(scenario_dict(n_aircraft, strategy, steps),
                                          source=f'<bench {n_aircraft} {strategy}>')
            sim = Simulation(scenario)
            controller = InProcessController(scenario, sim.airspace)
            started = time.perf_counter()
            while not sim.done:
                sim.step(controller)
            wall_s = time.perf_counter() - started
            summary = sim.summary(wall_s)
            active = summary['flights_active_at_end']
            records.append({
                'n_aircraft': n_aircraft, 'strategy': strategy, 'steps': sim.step_index,
                'active_at_end': active, 'steps_per_s': sim.step_index / wall_s,
                'step_ms': 1e3 * wall_s / sim.step_index,
                'plan_ms_total': controller.plan_ms_total, 'replans': controller.replans,
                'rss_mb': _rss_mb()})
            print(f'sim-batch: {n_aircraft} aircraft {strategy}: '
                  f'{records[-1]["steps_per_s"]:.1f} steps/s', file=sys.stderr)
    return records
