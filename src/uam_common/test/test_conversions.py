"""The live metrics and marker messages built from arrays: fields, colours, serialisation."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.contract import FRAME_ID
from uam_common.conversions import (
    aircraft_marker,
    metrics_to_msg,
    outline_points,
    outline_vertices_m,
    region_outlines_marker,
    serialized_markers,
)
from uam_interfaces.msg import Metrics


def test_metrics_carry_counts_figures_and_rejections_and_nan_for_missing_figures():
    rows = [('/uam/sim', '/uam/commands', 'stale_step', 3), ('/uam/h0', '/uam/traffic',
                                                             'bad_value', 2)]
    msg = metrics_to_msg(12.5, 25, (4, 7, 9), {'average_travel_speed_mps': 11.0,
                                               'energy_per_trip_kwh': None, 'los_events': 2},
                         deadline_misses=5, min_separation_m=61.5, traffic_resends=1,
                         rejection_rows=rows)
    back = deserialize_message(serialize_message(msg), Metrics)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (12, 500_000_000)
    assert back.header.frame_id == FRAME_ID and back.step == 25
    assert (back.n_scheduled, back.n_active, back.n_arrived) == (4, 7, 9)
    assert back.avg_travel_speed_mps == 11.0 and back.los_events == 2
    assert np.isnan(back.energy_per_trip_kwh) and np.isnan(back.avg_min_separation_m)
    assert back.deadline_misses == 5 and back.min_separation_m == 61.5
    assert list(back.rejected_nodes) == ['/uam/sim', '/uam/h0']
    assert list(back.rejected_counts) == [3, 2] and back.rejected_total == 5


def test_aircraft_marker_has_one_sphere_per_aircraft_at_its_position():
    positions = np.array([[1.0, 2.0, 3.0], [-4.0, 5.5, 450.0]])
    marker = aircraft_marker(3.0, positions, diameter_m=20.0, lifetime_s=0.4)
    back = deserialize_message(serialize_message(marker), Marker)
    assert back.type == Marker.SPHERE_LIST and back.header.frame_id == FRAME_ID
    assert [(p.x, p.y, p.z) for p in back.points] == [tuple(p) for p in positions]
    assert back.scale.x == 20.0 and back.lifetime.sec == 1       # at least a second


@pytest.mark.parametrize('n_aircraft', [1, 2, 3, 7, 2000])
def test_serialized_markers_decode_as_rclpy_serialises_the_messages(n_aircraft):
    """The bytes spliced around one-sentinel templates decode to exactly what rclpy's own
    serialisation of the same MarkerArray decodes to (float32 colours rounded alike), with and
    without the region outlines, at every fleet size.
    """
    rng = np.random.default_rng(n_aircraft)
    positions = rng.uniform(-6000.0, 6000.0, (n_aircraft, 3))
    airspace = Airspace(AirspaceConfig(rings=3))
    outline = outline_vertices_m(airspace.hexagon_vertices(r) for r in range(airspace.n_regions))
    loads = rng.uniform(0.0, 1.5, airspace.n_regions)
    closed = rng.random(airspace.n_regions) < 0.2
    aircraft = aircraft_marker(17.25, positions, 100.0, 2.0)
    for regions, markers in (
            (None, [aircraft]),
            ((outline, loads, closed, 20.0),
             [aircraft, region_outlines_marker(17.25, outline_points(
                 airspace.hexagon_vertices(r) for r in range(airspace.n_regions)),
                 loads, closed, 20.0)])):
        want = MarkerArray(markers=markers)
        data = serialized_markers(17.25, positions, 100.0, 2.0, regions)
        assert len(data) == len(serialize_message(want))
        back = deserialize_message(data, MarkerArray)
        assert back == deserialize_message(serialize_message(want), MarkerArray)
        assert np.array_equal([(p.x, p.y, p.z) for p in back.markers[0].points], positions)
    with pytest.raises(ValueError, match='at least one'):
        serialized_markers(0.0, np.zeros((0, 3)), 100.0, 2.0)


def test_region_outlines_close_each_hexagon_and_colour_it_by_load_and_closure():
    airspace = Airspace(AirspaceConfig(rings=1))
    points = outline_points(airspace.hexagon_vertices(r) for r in range(airspace.n_regions))
    assert len(points) == 12 * airspace.n_regions
    first = airspace.hexagon_vertices(0)
    assert (points[0].x, points[0].y) == (first[0, 0], first[0, 1])
    assert (points[11].x, points[11].y) == (first[0, 0], first[0, 1])    # back to the start
    loads = np.linspace(0.0, 2.0, airspace.n_regions)                    # above 1 = full
    closed = np.zeros(airspace.n_regions, dtype=bool)
    closed[1] = True
    marker = region_outlines_marker(0.0, points, loads, closed, lifetime_s=20.0)
    assert marker.type == Marker.LINE_LIST and len(marker.colors) == len(points)
    colour = [(c.r, c.g, c.b) for c in marker.colors[::12]]
    assert colour[0] == (0.0, 1.0, 0.2)                                  # empty: green
    assert colour[1] == (1.0, 0.0, 0.0)                                  # closed: red
    assert colour[-1] == (1.0, 0.4, 0.2)                                 # loaded: capped at 1
    assert marker.lifetime.sec == 20
