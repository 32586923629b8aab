"""The live view's 3D scene as Foxglove ``SceneUpdate`` messages, from numpy arrays. No rclpy.

Four scenes, one per Foxglove channel of the live view (``live_view``), so each can be shown or
hidden in the 3D panel:

- **regions**: one entity per layer: every hexagon filled at its layer's altitude, coloured by
  its accumulation (aircraft in it / its critical accumulation N_cr: green at 0, yellow at half,
  red at N_cr and above), closed regions and closed sub-cells dark red, with outlines;
- **aircraft**: one entity, an arrow per aircraft along its velocity (heading and climb), at its
  position, and a label ``a<id> <z> m``; its metadata say the step and the aircraft count;
- **paths**: one entity, the current planned path (waypoints) of every active aircraft;
- **separation**: one entity, a red line between every pair of aircraft closer than 2 r_s
  (a loss of separation), metadata ``pairs``.

All in the frame ``airspace`` (ENU, metres). Times are nanoseconds.
"""

import math

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)
import numpy as np
from scipy.spatial import cKDTree

FRAME_ID = 'airspace'
ARROW_LENGTH_M = 60.0
CLOSED = Color(r=0.55, g=0.05, b=0.05, a=0.75)
OUTLINE = Color(r=0.6, g=0.6, b=0.6, a=0.8)
PATH = Color(r=0.1, g=0.75, b=0.95, a=0.7)
LOSS = Color(r=1.0, g=0.1, b=0.1, a=1.0)
AIRCRAFT = Color(r=1.0, g=1.0, b=1.0, a=1.0)
AIRCRAFT_IN_LOSS = Color(r=1.0, g=0.35, b=0.2, a=1.0)


def decoded(update):
    """A foxglove message (e.g. a SceneUpdate) as the protobuf message its own schema
    describes: what a Foxglove client decodes (for tests and previews).
    """
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    schema = update.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return cls.FromString(update.encode())


def timestamp(time_ns):
    seconds, nanoseconds = divmod(int(time_ns), 1_000_000_000)
    return Timestamp(sec=seconds, nsec=nanoseconds)


def accumulation_colour(ratio):
    """Colour of a region at ``ratio`` = aircraft / critical accumulation [-]."""
    ratio = float(ratio) if math.isfinite(ratio) else 0.0
    if ratio <= 0.0:
        return Color(r=0.3, g=0.6, b=0.3, a=0.15)
    q = min(ratio, 1.0)
    # green (0) -> yellow (0.5) -> red (1); a little more opaque the fuller
    red = min(1.0, 2.0 * q)
    green = min(1.0, 2.0 * (1.0 - q))
    return Color(r=red, g=green, b=0.1, a=0.35 + 0.3 * q)


def _quaternion_yaw_pitch(yaw_rad, pitch_rad):
    """Rotation taking +x to the direction of (yaw about z, then pitch up)."""
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    cp, sp = math.cos(-pitch_rad / 2), math.sin(-pitch_rad / 2)
    return Quaternion(x=-sy * sp, y=cy * sp, z=sy * cp, w=cy * cp)


def region_update(airspace, counts, time_ns):
    """Regions scene: one entity per layer.

    Args:
        airspace: a ``uam_common.airspace.Airspace`` (geometry and current closures).
        counts: aircraft per region id (n_regions,) [-].
        time_ns: the scene's time [ns].
    """
    counts = np.asarray(counts, dtype=float)
    critical = np.asarray(airspace.critical_accumulation, dtype=float)
    closed = np.asarray(airspace.closed_regions, dtype=bool)
    closed_subcells = np.asarray(airspace.closed_subcells, dtype=bool)
    stamp = timestamp(time_ns)
    entities = []
    for layer in sorted({int(k) for k in airspace.region_layer}):
        triangles, outline = [], []
        z = None
        for region in np.flatnonzero(np.asarray(airspace.region_layer) == layer):
            region = int(region)
            z = float(airspace.centres[region, 2])
            centre = Point3(x=float(airspace.centres[region, 0]),
                            y=float(airspace.centres[region, 1]), z=z)
            vertices = airspace.hexagon_vertices(region)[:6]
            corners = [Point3(x=float(v[0]), y=float(v[1]), z=z) for v in vertices]
            ratio = counts[region] / critical[region] if critical[region] > 0 else 0.0
            colour = CLOSED if closed[region] else accumulation_colour(ratio)
            points = []
            colours = []
            for s in range(6):
                sub_closed = closed_subcells.ndim == 2 and closed_subcells[region, s]
                points += [centre, corners[s], corners[(s + 1) % 6]]
                colours += [CLOSED if sub_closed else colour] * 3
            triangles.append(TriangleListPrimitive(points=points, colors=colours))
            for s in range(6):
                outline += [corners[s], corners[(s + 1) % 6]]
        entities.append(SceneEntity(
            timestamp=stamp, frame_id=FRAME_ID, id=f'regions-layer{layer}',
            metadata=[KeyValuePair(key='layer', value=str(layer)),
                      KeyValuePair(key='z_m', value=f'{z:.1f}')],
            triangles=triangles,
            lines=[LinePrimitive(type=LinePrimitiveLineType.LineList, points=outline,
                                 thickness=1.5, scale_invariant=True, color=OUTLINE)]))
    return SceneUpdate(entities=entities)


def loss_pairs(positions, separation_m):
    """Index pairs (i, j), i < j, of aircraft closer than ``separation_m`` [m]: a (P, 2) array."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    if len(positions) < 2:
        return np.zeros((0, 2), dtype=int)
    pairs = cKDTree(positions).query_pairs(float(separation_m), output_type='ndarray')
    return np.asarray(pairs, dtype=int).reshape(-1, 2)


def aircraft_update(step, ids, positions, velocities, time_ns, in_loss=(), labels=True):
    """Aircraft scene: an arrow per aircraft along its velocity, with labels.

    Args:
        step: the traffic step [-].
        ids: aircraft ids (N,).
        positions, velocities: (N, 3) [m], [m/s].
        time_ns: the scene's time [ns].
        in_loss: indices of the aircraft in a loss of separation (drawn in another colour).
        labels: draw a text label per aircraft.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    flagged = {int(i) for i in in_loss}
    arrows, texts = [], []
    for index, (aircraft_id, p, v) in enumerate(zip(ids, positions, velocities)):
        horizontal = math.hypot(v[0], v[1])
        yaw = math.atan2(v[1], v[0]) if horizontal > 1e-6 else 0.0
        pitch = math.atan2(v[2], horizontal) if horizontal > 1e-6 or abs(v[2]) > 1e-6 else 0.0
        position = Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        colour = AIRCRAFT_IN_LOSS if index in flagged else AIRCRAFT
        arrows.append(ArrowPrimitive(
            pose=Pose(position=position, orientation=_quaternion_yaw_pitch(yaw, pitch)),
            shaft_length=0.6 * ARROW_LENGTH_M, shaft_diameter=8.0,
            head_length=0.4 * ARROW_LENGTH_M, head_diameter=20.0, color=colour))
        if labels:
            texts.append(TextPrimitive(
                pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]) + 25.0),
                          orientation=Quaternion(w=1.0)),
                billboard=True, font_size=12.0, scale_invariant=True, color=colour,
                text=f'a{int(aircraft_id)} {p[2]:.0f} m'))
    entity = SceneEntity(
        timestamp=timestamp(time_ns), frame_id=FRAME_ID, id='aircraft',
        metadata=[KeyValuePair(key='step', value=str(int(step))),
                  KeyValuePair(key='aircraft', value=str(len(arrows)))],
        arrows=arrows, texts=texts)
    return SceneUpdate(entities=[entity])


def paths_update(paths, active_ids, time_ns):
    """Paths scene: the current path of every active aircraft.

    Args:
        paths: aircraft id -> (K, 3) waypoints [m].
        active_ids: ids of the aircraft in the air.
        time_ns: the scene's time [ns].
    """
    lines = []
    for aircraft_id in active_ids:
        waypoints = paths.get(int(aircraft_id))
        if waypoints is None or len(waypoints) < 2:
            continue
        lines.append(LinePrimitive(
            type=LinePrimitiveLineType.LineStrip, thickness=2.0, scale_invariant=True,
            color=PATH, points=[Point3(x=float(w[0]), y=float(w[1]), z=float(w[2]))
                                for w in np.asarray(waypoints, dtype=float).reshape(-1, 3)]))
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(time_ns), frame_id=FRAME_ID, id='paths',
        metadata=[KeyValuePair(key='paths', value=str(len(lines)))], lines=lines)])


def separation_update(positions, pairs, time_ns):
    """Separation scene: a red line between the two aircraft of every pair in ``pairs``."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    points = []
    for i, j in pairs:
        points += [Point3(x=float(positions[i, 0]), y=float(positions[i, 1]),
                          z=float(positions[i, 2])),
                   Point3(x=float(positions[j, 0]), y=float(positions[j, 1]),
                          z=float(positions[j, 2]))]
    lines = [LinePrimitive(type=LinePrimitiveLineType.LineList, points=points, thickness=5.0,
                           scale_invariant=True, color=LOSS)] if points else []
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(time_ns), frame_id=FRAME_ID, id='loss_of_separation',
        metadata=[KeyValuePair(key='pairs', value=str(len(pairs)))], lines=lines)])
