"""A top view of what the live view's 3D panel shows, drawn from its own SceneUpdate messages.

Runs a scenario in process (``uam_sim``, no ROS) to a step, builds the live view's four scenes
with ``uam_tools.live_scene`` exactly as the ``live_view`` node does, decodes them from their
protobuf encoding (as Foxglove does) and draws them from above with matplotlib: hexagons in
their accumulation colours, outlines, aircraft arrows, planned paths, loss-of-separation lines.
It is a preview for readers without the Foxglove app, not a screenshot of it.

Usage: ``python scripts/live_view_preview.py [SCENARIO] [--step K] [--out PNG]`` (after
``source scripts/env.sh``); the README's picture is ``docs/live_view.png`` from the defaults.
"""

import argparse
import math
import pathlib

import matplotlib
import numpy as np

matplotlib.use('Agg')
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402  (backend first)

ROOT = pathlib.Path(__file__).resolve().parents[1]


def draw(axes, scene):
    for entity in scene.entities:
        for triangles in entity.triangles:
            points = [(p.x, p.y) for p in triangles.points]
            faces = [points[k:k + 3] for k in range(0, len(points), 3)]
            colours = [(c.r, c.g, c.b, 0.55) for c in triangles.colors[::3]]
            axes.add_collection(PolyCollection(faces, facecolors=colours, edgecolors='none'))
        for line in entity.lines:
            points = [(p.x, p.y) for p in line.points]
            colour = (line.color.r, line.color.g, line.color.b, max(line.color.a, 0.6))
            if line.type == 2:        # LINE_LIST: pairs
                segments = [points[k:k + 2] for k in range(0, len(points) - 1, 2)]
            else:                     # LINE_STRIP
                segments = [points]
            axes.add_collection(LineCollection(segments, colors=[colour],
                                               linewidths=0.4 * line.thickness))
        for arrow in entity.arrows:
            q = arrow.pose.orientation
            yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            length = arrow.shaft_length + arrow.head_length
            axes.arrow(arrow.pose.position.x, arrow.pose.position.y, length * math.cos(yaw),
                       length * math.sin(yaw), width=8.0, head_width=40.0,
                       head_length=arrow.head_length, length_includes_head=True,
                       color=(arrow.color.r, arrow.color.g, arrow.color.b), zorder=3)


def main(argv=None):
    from uam_sim.scenario import load_scenario
    from uam_sim.simulation import InProcessController, Simulation
    from uam_tools import live_scene

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('scenario', nargs='?',
                        default=str(ROOT / 'config' / 'scenarios' / 'default.yaml'))
    parser.add_argument('--step', type=int, default=90, help='draw the scene of this step')
    parser.add_argument('--out', default=str(ROOT / 'docs' / 'live_view.png'))
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    sim = Simulation(scenario)
    controller = InProcessController(scenario, sim.airspace)
    while sim.step_index < args.step and not sim.done:
        sim.step(controller)
    traffic = sim.traffic()
    time_ns = int(traffic.time_s * 1e9)
    airspace = sim.airspace
    counts = np.bincount(traffic.region_ids[traffic.region_ids >= 0],
                         minlength=airspace.n_regions)
    pairs = live_scene.loss_pairs(traffic.positions, 2 * scenario.aircraft.orca.safety_radius_m)
    guidance = getattr(controller, 'guidance', None)
    paths = ({i: p.waypoints for i, p in guidance.paths.items()} if guidance is not None
             else {})
    in_loss = sorted({int(k) for k in pairs.reshape(-1)})
    scenes = [live_scene.region_update(airspace, counts, time_ns),
              live_scene.paths_update(paths, traffic.ids, time_ns),
              live_scene.separation_update(traffic.positions, pairs, time_ns),
              live_scene.aircraft_update(traffic.step, traffic.ids, traffic.positions,
                                         traffic.velocities, time_ns, in_loss, labels=False)]
    figure, axes = plt.subplots(figsize=(7.5, 7))
    axes.set_facecolor('#1b1b22')            # Foxglove's 3D panel is dark
    for scene in scenes:
        draw(axes, live_scene.decoded(scene))
    axes.set_aspect('equal')
    axes.autoscale_view()
    axes.set_xlabel('x (east) [m]')
    axes.set_ylabel('y (north) [m]')
    axes.set_title(f'live view, top: {scenario.name}, step {traffic.step}, '
                   f'{len(traffic.ids)} aircraft (hexagons: accumulation / N_cr, '
                   f'green 0 -> red 1)', fontsize=9)
    figure.tight_layout()
    figure.savefig(args.out, dpi=110)
    print(f'live view preview: {args.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
