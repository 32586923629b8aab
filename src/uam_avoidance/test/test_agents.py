"""Avoidance agents: path following, waypoint advance, bad input, subset == whole fleet."""

import numpy as np
import pytest

from uam_avoidance.agents import AvoidanceAgents
from uam_avoidance.orca import OrcaParams
from uam_common.airspace import Airspace, AirspaceConfig, LayerConfig

PARAMS = OrcaParams()


def agents(dim=2, airspace=None, capture=100.0):
    return AvoidanceAgents(PARAMS, dim, airspace, waypoint_capture_radius_m=capture)


def test_lone_aircraft_flies_at_vmax_toward_its_target():
    host = agents()
    host.set_path(3, np.array([[0.0, 0, 500], [300.0, 400.0, 500], [900.0, 400.0, 500]]))
    commands, excluded = host.commands([3], [3], [[0.0, 0, 500]], [[0.0, 0, 0]])
    assert excluded == {}
    np.testing.assert_allclose(commands[0], [12.0, 16.0, 0.0], atol=1e-9)


def test_slows_down_near_the_destination_to_not_overshoot():
    host = agents()
    host.set_path(1, np.array([[0.0, 0, 500], [100.0, 0, 500]]))
    commands, _ = host.commands([1], [1], [[92.0, 0, 500]], [[20.0, 0, 0]])
    np.testing.assert_allclose(commands[0], [8.0, 0.0, 0.0], atol=1e-9)   # d / dt


def test_waypoint_advances_by_capture_radius():
    host = agents(capture=100.0)
    path = np.array([[0.0, 0, 500], [1000.0, 0, 500], [1000.0, 1000.0, 500], [0, 1000, 500]])
    host.set_path(0, path)
    host.commands([0], [0], [[850.0, -50.0, 500]], [[0.0, 0, 0]])
    assert host.target_index(0) == 1                      # 158 m away, not behind
    host.commands([0], [0], [[930.0, -50.0, 500]], [[0.0, 0, 0]])
    assert host.target_index(0) == 2                      # 86 m away: captured
    # Never past the destination.
    host.commands([0], [0], [[0.0, 1000.0, 500]], [[0.0, 0, 0]])
    assert host.target_index(0) == 3


def test_waypoint_advances_when_target_is_behind_wrt_next_leg():
    host = agents(capture=50.0)
    path = np.array([[0.0, 0, 500], [500.0, 0, 500], [1000.0, 0, 500]])
    host.set_path(0, path)
    # Pushed 200 m aside but already past x = 500: the target is behind w.r.t. the next leg.
    commands, _ = host.commands([0], [0], [[520.0, 200.0, 500]], [[0.0, 0, 0]])
    assert host.target_index(0) == 2
    direction = np.array([480.0, -200.0, 0]) / np.hypot(480, 200)
    np.testing.assert_allclose(commands[0], 20.0 * direction, atol=1e-9)


def test_new_path_resets_the_target():
    host = agents()
    host.set_path(0, np.array([[0.0, 0, 500], [50.0, 0, 500], [900.0, 0, 500]]), revision=1)
    host.commands([0], [0], [[0.0, 0, 500]], [[0.0, 0, 0]])
    assert host.target_index(0) == 2
    host.set_path(0, np.array([[0.0, 0, 500], [0.0, 600.0, 500]]), revision=2)
    assert host.target_index(0) == 1 and host.revision(0) == 2


def test_bad_paths_name_the_aircraft():
    host = agents()
    with pytest.raises(ValueError, match='aircraft 7: waypoints must have shape'):
        host.set_path(7, np.array([[0.0, 0, 0]]))
    with pytest.raises(ValueError, match='aircraft 8: waypoints must be finite'):
        host.set_path(8, np.array([[0.0, 0, 0], [np.nan, 0, 0]]))


def test_bad_rows_are_excluded_not_fatal():
    host = agents()
    host.set_path(0, np.array([[0.0, 0, 500], [900.0, 0, 500]]))
    host.set_path(2, np.array([[0.0, 500, 500], [900.0, 500, 500]]))
    traffic = np.array([0, 1, 2])
    positions = np.array([[0.0, 0, 500], [0.0, 300, 500], [np.nan, 500, 500]])
    velocities = np.zeros((3, 3))
    commands, excluded = host.commands([0, 1, 2, 9], traffic, positions, velocities)
    assert set(excluded) == {1, 2, 9}
    assert 'aircraft 1: no path' in excluded[1]
    assert 'aircraft 2' in excluded[2] and 'non-finite' in excluded[2]
    assert 'aircraft 9: not in the traffic' in excluded[9]
    np.testing.assert_allclose(commands[0], [20.0, 0, 0], atol=1e-9)
    np.testing.assert_array_equal(commands[1:], 0.0)


def fleet(n=60, seed=3):
    rng = np.random.default_rng(seed)
    ids = rng.permutation(1000)[:n]
    positions = np.column_stack([rng.uniform(-600, 600, (n, 2)), np.full(n, 500.0)])
    velocities = np.column_stack([rng.uniform(-15, 15, (n, 2)), np.zeros(n)])
    paths = {}
    for i, aircraft_id in enumerate(ids):
        mid = rng.uniform(-800, 800, 2)
        end = rng.uniform(-800, 800, 2)
        paths[int(aircraft_id)] = np.array([positions[i], [*mid, 500.0], [*end, 500.0]])
    return ids, positions, velocities, paths


def test_subset_hosts_give_the_same_commands_as_the_whole_fleet():
    ids, positions, velocities, paths = fleet()
    whole = agents()
    hosts = [agents(), agents(), agents()]
    owner = {int(a): k % 3 for k, a in enumerate(ids)}
    for aircraft_id, path in paths.items():
        whole.set_path(aircraft_id, path)
        hosts[owner[aircraft_id]].set_path(aircraft_id, path)
    for _ in range(15):
        all_commands, _ = whole.commands(ids, ids, positions, velocities)
        combined = np.zeros_like(all_commands)
        for k, host in enumerate(hosts):
            mine = np.array([a for a in ids if owner[int(a)] == k])
            commands, excluded = host.commands(mine, ids, positions, velocities)
            assert excluded == {}
            for row, aircraft_id in enumerate(mine):
                combined[np.flatnonzero(ids == aircraft_id)[0]] = commands[row]
        assert np.array_equal(all_commands, combined)
        # Advance the world with the commands (simple Euler is enough here).
        velocities = all_commands
        positions = positions + all_commands * 1.0


def test_commands_do_not_depend_on_traffic_order():
    ids, positions, velocities, paths = fleet(seed=5)
    a, b = agents(), agents()
    for aircraft_id, path in paths.items():
        a.set_path(aircraft_id, path)
        b.set_path(aircraft_id, path)
    order = np.random.default_rng(0).permutation(len(ids))
    own = ids[:20]
    ca, _ = a.commands(own, ids, positions, velocities)
    cb, _ = b.commands(own, ids[order], positions[order], velocities[order])
    np.testing.assert_allclose(ca, cb, atol=1e-12)


def test_3d_region_waypoints_keep_altitude_and_band_allows_tube_climb():
    band = Airspace(AirspaceConfig(layers=(LayerConfig(500.0, 400.0, 600.0),)))
    host = agents(dim=3, airspace=band)
    host.set_path(0, np.array([[0.0, 0, 430], [866.0, 0, 500], [866.0, 750.0, 560]]))
    pref, z_band = host.preferred_velocity(0, np.array([0.0, 0, 430]))
    np.testing.assert_allclose(pref, [20.0, 0, 0], atol=1e-9)   # aims at its own altitude
    assert z_band == (400.0, 600.0)
    two = Airspace(AirspaceConfig.two_layer())
    host = agents(dim=3, airspace=two)
    r10, r29, r28 = two.centres[10], two.centres[29], two.centres[28]
    host.set_path(1, np.array([r10 + [0, -10, 0], r10, r29, r28, r28 + [100, 0, 0]]))
    commands, excluded = host.commands([1], [1], [r10 + [0, -10, 0]], [[0.0, 0, 0]])
    assert excluded == {} and host.target_index(1) == 2       # R10 captured: climb to R29
    pref, z_band = host.preferred_velocity(1, r10 + [0, -10, 0])
    assert pref[2] > 19.0 and z_band == (400.0, 600.0)
    assert commands[0, 2] > 19.0


def test_band_corrected_for_velocity_lag_keeps_the_position_inside():
    # Climbing at 20 m/s, 10 m below the top of [450, 550], to a destination just under it:
    # the command (9.9 m/s) respects the band, but the first-order lag carries the aircraft to
    # 551.9 m; with the gain the band is tightened so that the position after the step stays in.
    band = Airspace(AirspaceConfig(layers=(LayerConfig(500.0, 450.0, 550.0),)))
    gain, dt = 5.0, 1.0
    host = AvoidanceAgents(PARAMS, 3, band, control_gain_per_s=gain)
    plain = AvoidanceAgents(PARAMS, 3, band)
    start = np.array([0.0, 0.0, 540.0])
    for h in (host, plain):
        h.set_path(0, np.array([start, [0.0, 0.0, 549.9]]))
    velocity = np.array([[0.0, 0.0, 20.0]])
    lag = (1 - np.exp(-gain * dt)) / gain
    for h, inside in ((host, True), (plain, False)):
        command, _ = h.commands([0], [0], start[None], velocity)
        z_next = start[2] + command[0, 2] * dt + (velocity[0, 2] - command[0, 2]) * lag
        assert (z_next <= 550.0 + 1e-6) == inside


def test_outside_the_target_layer_the_vertical_part_comes_first():
    two = Airspace(AirspaceConfig.two_layer())
    host = agents(dim=3, airspace=two)
    target = two.centres[2]                                    # lower layer, z = 400 m
    host.set_path(0, np.array([[295.0, 768.0, 429.0], target, two.centres[6]]))
    pref, z_band = host.preferred_velocity(0, np.array([295.0, 768.0, 429.0]))
    np.testing.assert_allclose(pref, [0.0, 0.0, -20.0], atol=1e-9)   # 29 m: all vertical
    assert z_band == (400.0, 429.0)
    pref, _ = host.preferred_velocity(0, np.array([295.0, 768.0, 409.0]))
    assert pref[2] == pytest.approx(-9.0)
    assert np.hypot(pref[0], pref[1]) == pytest.approx(np.sqrt(400.0 - 81.0))
