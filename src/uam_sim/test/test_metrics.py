"""Metrics against hand-computed values on tiny scripted runs (aircraft on straight lines)."""

import subprocess
import sys

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.spatial import cKDTree

from uam_sim import energy
from uam_sim.metrics import MetricsRecorder, nearest_neighbour_m


def scripted_three():
    """A: (-200 + 10 t, 0) for t = 0..40; B: (200 - 10 t, 30) for t = 0..40 (both arrive at
    t = 40); C: (-100 + 10 (t - 10), 500) for t = 10..30, never arrives. z = 500 m.
    """
    def a(t):
        return np.array([-200.0 + 10.0 * t, 0.0, 500.0])

    def b(t):
        return np.array([200.0 - 10.0 * t, 30.0, 500.0])

    def c(t):
        return np.array([-100.0 + 10.0 * (t - 10), 500.0, 500.0])

    recorder = MetricsRecorder(n_flights=3, dt_s=1.0, safety_radius_m=50.0, n_regions=19,
                               circle_centre_m=(0.0, 0.0), circle_radius_m=100.0)
    for k in range(40):
        movers = [(0, a), (1, b)] + ([(2, c)] if 10 <= k < 30 else [])
        ids = np.array([i for i, _ in movers])
        before = np.array([f(k) for _, f in movers])
        after = np.array([f(k + 1) for _, f in movers])
        arrived = [0, 1] if k == 39 else []
        recorder.update(float(k), ids, before, after, np.zeros(len(ids), dtype=int), arrived)
    return recorder


def test_minimum_separation_by_hand():
    recorder = scripted_three()
    # A and B pass 30 m apart at t = 20; C's nearest is B at t = 20: dy = 470, dx = 0.
    np.testing.assert_allclose(recorder.min_separation_m, [30.0, 30.0, 470.0])
    summary = recorder.summary(sim_time_s=40.0, wall_s=2.0)
    assert summary['average_min_separation_m'] == pytest.approx((30 + 30 + 470) / 3)


def test_loss_of_separation_by_hand():
    summary = scripted_three().summary(sim_time_s=40.0)
    # |400 - 20 k| < sqrt(100^2 - 30^2) = 95.39  <=>  k = 16..24: 9 pair-steps, 1 onset.
    assert summary['los_pair_steps'] == 9
    assert summary['los_events'] == 1


def test_speed_completion_energy_by_hand():
    summary = scripted_three().summary(sim_time_s=40.0, wall_s=2.0)
    assert summary['average_travel_speed_mps'] == pytest.approx(10.0)
    assert summary['mean_trip_speed_mps'] == pytest.approx(10.0)
    assert summary['trips_completed'] == 2
    assert summary['trip_completion_rate_per_s'] == pytest.approx(2 / 40)
    p_h10 = 0.5 * 0.025 * 0.2 * 1.2 * 10 ** 3 + 3.5 ** 2 / (1.2 * 10 * 0.25 ** 2)
    assert energy.safadi_horizontal_power_w(10.0) == pytest.approx(p_h10)
    assert summary['energy_per_trip_kwh'] == pytest.approx(40 * p_h10 / 3.6e6)
    assert summary['energy_total_kwh'] == pytest.approx(100 * p_h10 / 3.6e6)
    assert summary['steps'] == 40
    assert summary['steps_per_wall_s'] == pytest.approx(20.0)


def test_measurement_circle_by_hand():
    series = scripted_three().timeseries()
    acc = series['circle_accumulation']
    # A inside for k = 10..30 (|x| <= 100), B for k = 11..29 (x^2 + 30^2 <= 100^2), C never.
    expected = np.zeros(40, dtype=int)
    expected[10:31] += 1
    expected[11:30] += 1
    np.testing.assert_array_equal(acc, expected)
    exits = series['circle_exits']
    assert exits.sum() == 2 and exits[29] == 1 and exits[30] == 1
    entries = series['circle_entries']
    assert entries.sum() == 2 and entries[9] == 1 and entries[10] == 1
    # Distance flown inside: 10 m per aircraft-step inside.
    np.testing.assert_allclose(series['circle_distance_m'], 10.0 * expected)
    assert series['region_accumulation'].shape == (40, 19)
    np.testing.assert_array_equal(series['region_accumulation'][:, 0], series['active'])
    assert series['traj_pos'].shape == (40 * 2 + 20, 3)


def test_lonely_aircraft_do_not_count_for_separation():
    recorder = MetricsRecorder(n_flights=3, dt_s=1.0, safety_radius_m=50.0, n_regions=1)
    # Aircraft 2 flies alone; 0 and 1 fly together 200 m apart later.
    recorder.update(0.0, np.array([2]), np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]),
                    np.array([0]), [2])
    recorder.update(1.0, np.array([0, 1]), np.array([[0.0, 0, 0], [200.0, 0, 0]]),
                    np.array([[0.0, 0, 0], [200.0, 0, 0]]), np.array([0, 0]))
    summary = recorder.summary(sim_time_s=2.0)
    assert summary['average_min_separation_m'] == pytest.approx(200.0)
    # A stopped aircraft costs nothing in the Safadi model; the one flying 1 m/s hovers.
    assert summary['energy_total_kwh'] == pytest.approx(
        energy.safadi_horizontal_power_w(1.0) * 0 + energy.safadi_vertical_power_w() / 3.6e6)


def test_los_onsets_count_again_after_separating():
    recorder = MetricsRecorder(n_flights=2, dt_s=1.0, safety_radius_m=50.0, n_regions=1)
    for distance in (150, 90, 80, 120, 99.9, 100.0, 50):
        p = np.array([[0.0, 0, 0], [distance, 0, 0]])
        recorder.update(0.0, np.array([0, 1]), p, p, np.array([0, 0]))
    summary = recorder.summary(sim_time_s=7.0)
    assert summary['los_pair_steps'] == 4          # 90, 80, 99.9, 50 (100.0 is not < 100)
    assert summary['los_events'] == 3


def test_time_average_nearest_neighbour_distance_of_two_aircraft_at_known_distances():
    # A at the origin, B at distances 100, 200, 300, 400 m over four steps; C joins at step 2,
    # 1000 m from A (its nearest is B: 1000 - 300 = 700 m, then 600 m).
    recorder = MetricsRecorder(n_flights=3, dt_s=1.0, safety_radius_m=50.0, n_regions=19)
    for k, d in enumerate((100.0, 200.0, 300.0, 400.0)):
        ids = [0, 1] + ([2] if k >= 2 else [])
        pos = [[0.0, 0.0, 500.0], [d, 0.0, 500.0]] + ([[1000.0, 0.0, 500.0]] if k >= 2 else [])
        recorder.update(float(k), np.array(ids), np.array(pos), np.array(pos),
                        np.zeros(len(ids), dtype=int))
    series = recorder.timeseries()
    np.testing.assert_allclose(series['flight_mean_nn_distance_m'], [250.0, 250.0, 650.0])
    summary = recorder.summary(sim_time_s=4.0)
    assert summary['average_nearest_neighbour_distance_m'] == pytest.approx(
        (250.0 + 250.0 + 650.0) / 3)
    # The per-flight minimum of the same run, for contrast: 100, 100, 600.
    assert summary['average_min_separation_m'] == pytest.approx((100.0 + 100.0 + 600.0) / 3)


def test_completion_rate_in_a_fixed_window_with_known_arrivals():
    # Four flights arrive at the ends of steps 2, 5, 9 and 14 (t_a = 3, 6, 10, 15 s).
    arrive_at = {2: 0, 5: 1, 9: 2, 14: 3}

    def run(window, steps):
        recorder = MetricsRecorder(n_flights=4, dt_s=1.0, safety_radius_m=50.0, n_regions=19,
                                   completion_window_s=window)
        active = [0, 1, 2, 3]
        for k in range(steps):
            ids = np.array(active)
            pos = np.c_[1000.0 * ids, np.zeros((len(ids), 1)), np.full((len(ids), 1), 500.0)]
            arrived = [arrive_at[k]] if k in arrive_at else []
            recorder.update(float(k), ids, pos, pos, np.zeros(len(ids), dtype=int), arrived)
            active = [i for i in active if i not in arrived]
        return recorder.summary(sim_time_s=float(steps))

    summary = run((5.0, 15.0), 20)            # t_a in (5, 15]: 6, 10, 15
    assert summary['trips_completed_in_window'] == 3
    assert summary['window_trip_completion_rate_per_s'] == pytest.approx(3 / 10)
    assert summary['trip_completion_rate_per_s'] == pytest.approx(4 / 20)   # the old figure
    assert run((0.0, 6.0), 20)['trips_completed_in_window'] == 2            # 3 and 6
    short = run((5.0, 15.0), 12)              # the run ended before the window did
    assert short['trips_completed_in_window'] is None
    assert np.isnan(short['window_trip_completion_rate_per_s'])
    assert 'window_trip_completion_rate_per_s' not in run(None, 20)
    with pytest.raises(ValueError, match='completion_window_s'):
        MetricsRecorder(n_flights=1, dt_s=1.0, safety_radius_m=50.0, n_regions=19,
                        completion_window_s=(10.0, 5.0))


def test_queue_term_charges_the_waiting_power_for_the_known_waiting_time():
    # Flight 1 waits on the ground for 7 steps, then both cruise at 10 m/s for 20 steps.
    def run(charge):
        recorder = MetricsRecorder(n_flights=2, dt_s=1.0, safety_radius_m=50.0, n_regions=19,
                                   charge_waiting=charge)
        for k in range(27):
            ids = [0] if k < 7 else [0, 1]
            waiting = [1] if k < 7 else []
            x = 10.0 * k
            before = np.array([[x, 0.0, 500.0], [x - 70.0, 300.0, 500.0]][:len(ids)])
            after = before + [10.0, 0.0, 0.0]
            arrived = [0, 1] if k == 26 else []
            recorder.update(float(k), np.array(ids), before, after,
                            np.zeros(len(ids), dtype=int), arrived, waiting_ids=waiting)
        return recorder

    p_h = energy.safadi_horizontal_power_w(10.0)
    p_v = energy.safadi_vertical_power_w()
    charged, uncharged = run(True), run(False)
    np.testing.assert_allclose(charged.timeseries()['flight_waiting_s'], [0.0, 7.0])
    np.testing.assert_allclose(charged.energy_kwh,
                               np.array([27 * p_h, 20 * p_h + 7 * p_v]) / 3.6e6)
    np.testing.assert_allclose(uncharged.energy_kwh, np.array([27 * p_h, 20 * p_h]) / 3.6e6)
    summary = charged.summary(sim_time_s=27.0)
    assert summary['waiting_aircraft_s'] == 7.0 and summary['energy_charges_waiting']
    assert summary['energy_per_trip_kwh'] == pytest.approx((47 * p_h + 7 * p_v) / 2 / 3.6e6)
    # Every model from the same steps: the variant pays P_V on top of P_H in the air too.
    by_model = summary['energy_per_trip_kwh_by_model']
    assert by_model['safadi'] == pytest.approx(summary['energy_per_trip_kwh'])
    assert by_model['safadi_pv_throughout'] == pytest.approx(
        (47 * (p_v + p_h) + 7 * p_v) / 2 / 3.6e6)
    zeng = energy.zeng2019_power_w(np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert by_model['zeng2019'] == pytest.approx((47 * zeng[0] + 7 * zeng[1]) / 2 / 3.6e6)


def test_los_pairs_of_dense_random_fleets_equal_a_brute_force_count():
    rng = np.random.default_rng(5)
    for n, spread_m in [(2, 80.0), (40, 300.0), (300, 2000.0), (300, 200.0)]:
        recorder = MetricsRecorder(n_flights=n, dt_s=1.0, safety_radius_m=50.0, n_regions=1,
                                   circle_centre_m=(0.0, 0.0), circle_radius_m=100.0)
        expected = 0
        for k in range(3):
            positions = rng.uniform(-spread_m, spread_m, (n, 3))
            gaps = np.linalg.norm(positions[:, None] - positions[None], axis=2)
            expected += int(np.count_nonzero(np.triu(gaps < 100.0, 1)))
            recorder.update(float(k), np.arange(n), positions, positions,
                            np.zeros(n, dtype=int))
        assert recorder.summary(sim_time_s=3.0)['los_pair_steps'] == expected, (n, spread_m)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.integers(2, 400), st.sampled_from(['area', 'column',
                                                                         'far cluster']))
def test_nearest_neighbour_equals_a_kd_tree(seed, n, layout):
    """Equal to scipy's k-d tree, also where the grid leaves rows to it (a column of aircraft,
    a cluster far from the rest).
    """
    rng = np.random.default_rng(seed)
    pos = np.c_[rng.uniform(-8000, 8000, (n, 2)), rng.choice([300.0, 400.0], n)]
    if layout == 'column':
        pos[:, :2] = rng.normal(0.0, 1.0, (n, 2))
        pos[:, 2] = rng.uniform(0.0, 1e5, n)
    elif layout == 'far cluster':
        pos[: n // 2] = [50_000.0, 0.0, 300.0] + rng.normal(0.0, 5.0, (n // 2, 3))
    want = cKDTree(pos).query(pos, k=2)[0][:, 1]
    np.testing.assert_array_equal(nearest_neighbour_m(pos), want)


def test_warm_up_loads_every_kernel_a_city_step_of_the_metrics_needs():
    # In a fresh process (nothing loaded yet): after warm_up, the nearest neighbours of a city
    # fleet load no further kernel specialisation, so a real-time first step spends nothing
    # on it.
    code = """
import numpy as np
from numba.core.registry import CPUDispatcher
from uam_avoidance import neighbours
from uam_sim import metrics

def loaded():
    return {name: len(f.signatures) for name, f in vars(neighbours).items()
            if isinstance(f, CPUDispatcher)}

before = loaded()
metrics.warm_up()
warm = loaded()
rng = np.random.default_rng(0)
fleet = np.column_stack([rng.uniform(-9e3, 9e3, (10000, 2)), rng.uniform(390, 410, 10000)])
metrics.nearest_neighbour_m(fleet)
print(sum(before.values()), sum(warm.values()), warm == loaded())
"""
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    before, warm, unchanged = done.stdout.split()
    assert int(before) == 0 and int(warm) > 0
    assert unchanged == 'True'
