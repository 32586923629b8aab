"""Metrics against hand-computed values on tiny scripted runs (aircraft on straight lines)."""

import numpy as np
import pytest

from uam_sim import energy
from uam_sim.metrics import MetricsRecorder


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
