"""The ``live_view`` node: a run (or a replay) live in Foxglove, without any ROS install there.

Subscribes to the contract topics like any other node (``/uam/scenario``, ``/uam/airspace``,
``/uam/traffic``, ``/uam/paths``, ``/uam/metrics``) and serves them to the Foxglove app through
the Foxglove SDK's WebSocket server (the vendor's own library, ``foxglove-sdk``): in the app,
*Open connection* -> *Foxglove WebSocket* -> ``ws://HOST:PORT``, then import the layout
``config/foxglove/uam-live.json`` (a 3D scene and plots of the live metrics).

Channels served (scenes: ``live_scene``):

- ``/live/regions`` (foxglove.SceneUpdate): hexagons by layer, coloured by accumulation or
  closure;
- ``/live/aircraft`` (foxglove.SceneUpdate): an arrow per aircraft (heading, climb), labels;
- ``/live/paths`` (foxglove.SceneUpdate): every active aircraft's planned path;
- ``/live/separation`` (foxglove.SceneUpdate): a red line per loss-of-separation pair;
- ``/live/metrics`` (JSON): the fields of ``/uam/metrics``, for plots.

Parameters: ``host`` ('127.0.0.1'), ``port`` (8765; 0 = any free port, printed),
``max_rate_hz`` (5: scenes per second at most; the newest traffic wins), ``labels`` (True).
Messages are checked before use (lengths, finiteness); a bad one is dropped, counted and logged
once per topic and reason. Any user can run it beside a run: ``ros2 run uam_tools live_view``
(or ``install/uam_tools/lib/uam_tools/live_view``); ``uam run --foxglove`` and
``uam replay --foxglove`` start it.
"""

import math
import sys
import time

import numpy as np

DEFAULT_PORT = 8765
SCENE_CHANNELS = ('/live/regions', '/live/aircraft', '/live/paths', '/live/separation')
METRICS_CHANNEL = '/live/metrics'
METRIC_FIELDS = (
    ('step', 'integer'), ('n_scheduled', 'integer'), ('n_active', 'integer'),
    ('n_arrived', 'integer'), ('avg_min_separation_m', 'number'),
    ('avg_travel_speed_mps', 'number'), ('trip_completion_rate_per_s', 'number'),
    ('energy_per_trip_kwh', 'number'), ('steps_per_wall_s', 'number'), ('los_events', 'integer'),
    ('deadline_misses', 'integer'), ('min_separation_m', 'number'))
METRICS_SCHEMA = {
    'type': 'object', 'title': 'uam_atm.LiveMetrics',
    'properties': {name: {'type': [kind, 'null']} for name, kind in METRIC_FIELDS}}


def metrics_record(msg):
    """The JSON record of a Metrics message (non-finite numbers as null)."""
    record = {}
    for name, _kind in METRIC_FIELDS:
        value = getattr(msg, name)
        if isinstance(value, float):
            value = value if math.isfinite(value) else None
        else:
            value = int(value)
        record[name] = value
    return record


def layout():
    """The saved Foxglove layout of the live view (``config/foxglove/uam-live.json``)."""
    import foxglove.layouts as fl

    scene = {topic: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
             for topic in SCENE_CHANNELS}
    three_d = fl.ThreeDeePanel(title='airspace (ENU)', config=fl.ThreeDeeConfig(
        follow_tf='airspace', topics=scene,
        camera_state=fl.ThreeDeeCameraState(distance=3500.0, perspective=True, phi=50.0,
                                            target=(0.0, 0.0, 400.0), theta_offset=0.0,
                                            fovy=45.0, near=1.0, far=50000.0)))

    def plot(title, *fields):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f'{METRICS_CHANNEL}.{name}', label=label)
                   for name, label in fields], show_legend=True))

    plots = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(content=plot('aircraft', ('n_active', 'active'),
                                  ('n_arrived', 'arrived'), ('n_scheduled', 'scheduled'))),
        fl.SplitItem(content=plot('speed [m/s]', ('avg_travel_speed_mps', 'average speed'))),
        fl.SplitItem(content=plot('separation [m]',
                                  ('avg_min_separation_m', 'average minimum'),
                                  ('min_separation_m', 'smallest this step'))),
        fl.SplitItem(content=plot('events', ('los_events', 'losses of separation'),
                                  ('deadline_misses', 'deadline misses'))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=2, content=three_d), fl.SplitItem(proportion=1, content=plots)]))


def layout_json():
    """The layout as the JSON text saved in the repository (indented, newline at the end)."""
    import json
    return json.dumps(json.loads(layout().to_json()), indent=2) + '\n'


def _node_class():
    import foxglove
    from foxglove.channels import SceneUpdateChannel
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        ParameterType,
    )
    from rclpy.node import Node
    import yaml

    from uam_common import contract, validation
    from uam_common.airspace import Airspace
    from uam_common.conversions import apply_airspace_status, traffic_from_msg
    from uam_tools import live_scene

    class LiveView(Node):
        """Serves the contract topics to Foxglove as scenes and plots."""

        def __init__(self, **kwargs):
            super().__init__('live_view', **kwargs)

            def declare(name, default, kind, description, **ranges):
                return self.declare_parameter(name, default, ParameterDescriptor(
                    type=kind, read_only=True, description=description, **ranges)).value

            host = declare('host', '127.0.0.1', ParameterType.PARAMETER_STRING,
                           'address the WebSocket server listens on')
            port = declare('port', DEFAULT_PORT, ParameterType.PARAMETER_INTEGER,
                           'WebSocket port; 0 = any free port (printed at start)',
                           integer_range=[IntegerRange(from_value=0, to_value=65535)])
            rate = declare('max_rate_hz', 5.0, ParameterType.PARAMETER_DOUBLE,
                           'scenes per second at most [Hz]',
                           floating_point_range=[FloatingPointRange(from_value=0.1,
                                                                    to_value=100.0)])
            self.labels = declare('labels', True, ParameterType.PARAMETER_BOOL,
                                  'a text label (id, altitude) per aircraft')
            # The scenario schema loads the numba kernels its defaults name (seconds): here,
            # before subscribing, and not in the first /uam/scenario callback, which would hold
            # every message behind it (the replay waits for our subscriptions).
            from uam_sim.scenario import scenario_from_dict
            self.scenario_from_dict = scenario_from_dict
            self.server = foxglove.start_server(name='uam-atm live view', host=host, port=port)
            self.channels = {topic: SceneUpdateChannel(topic) for topic in SCENE_CHANNELS}
            self.metrics_channel = foxglove.Channel(METRICS_CHANNEL, schema=METRICS_SCHEMA)
            self.airspace = None
            self.separation_m = None
            self.limits = None
            self.pending_paths = None
            self.paths = {}
            self.traffic = None
            self.traffic_new = False
            self.scenes_sent = 0
            self.rejected = {}
            subscriptions = (
                (contract.SCENARIO, self.on_scenario), (contract.AIRSPACE, self.on_airspace),
                (contract.TRAFFIC, self.on_traffic), (contract.PATHS, self.on_paths),
                (contract.METRICS, self.on_metrics))
            self.subscriptions_by_topic = {
                topic.name: self.create_subscription(
                    contract.message_class(topic.type_name), topic.name,
                    self._guarded(topic.name, callback), topic.qos)
                for topic, callback in subscriptions}
            self.timer = self.create_timer(1.0 / rate, self.publish_scene)
            print(f'live view: Foxglove WebSocket server on ws://{host}:{self.server.port} '
                  f'(Foxglove app: Open connection -> Foxglove WebSocket; layout '
                  f'config/foxglove/uam-live.json)', flush=True)

        def _guarded(self, topic, callback):
            def guarded(msg):
                try:
                    callback(msg)
                except (ValueError, TypeError, IndexError, KeyError) as error:
                    self.reject(topic, type(error).__name__, str(error))
            return guarded

        def reject(self, topic, reason, detail=''):
            key = (topic, reason)
            if key not in self.rejected:
                self.get_logger().warning(f'{topic}: message dropped ({reason}: {detail}); '
                                          f'logged once per topic and reason')
            self.rejected[key] = self.rejected.get(key, 0) + 1

        def on_scenario(self, msg):
            scenario = self.scenario_from_dict(yaml.safe_load(msg.data), source='/uam/scenario')
            self.airspace = Airspace(scenario.airspace)
            self.separation_m = 2.0 * float(scenario.aircraft.orca.safety_radius_m)
            self.limits = validation.Limits.from_airspace(
                self.airspace, scenario.aircraft.orca.max_speed_mps, scenario.dt_s)
            if self.pending_paths is not None:
                pending, self.pending_paths = self.pending_paths, None
                self._guarded(contract.PATHS.name, self.on_paths)(pending)

        def on_airspace(self, msg):
            if self.airspace is not None:
                apply_airspace_status(self.airspace, msg)

        def on_traffic(self, msg):
            state = traffic_from_msg(msg)
            n = len(state.ids)
            if state.positions.shape != (n, 3) or state.velocities.shape != (n, 3) \
                    or len(state.regions) != n:
                raise ValueError(f'arrays of {n} aircraft have other lengths')
            if not (np.isfinite(state.positions).all() and np.isfinite(state.velocities).all()):
                raise ValueError('non-finite position or velocity')
            self.traffic = state
            self.traffic_new = True

        def on_paths(self, msg):
            if self.limits is None:
                self.pending_paths = msg        # checked once the scenario says what is plausible
                return
            try:
                checked = validation.check_paths(msg, self.limits)
            except validation.Rejected as rejection:
                self.reject(contract.PATHS.name, rejection.reason, rejection.detail)
                return
            self.paths.update({aircraft_id: waypoints
                               for aircraft_id, (waypoints, _regions) in checked.paths.items()})

        def on_metrics(self, msg):
            self.metrics_channel.log(metrics_record(msg))

        def publish_scene(self):
            if not self.traffic_new or self.traffic is None:
                return
            self.traffic_new = False
            state = self.traffic
            now_ns = time.time_ns()
            pairs = (live_scene.loss_pairs(state.positions, self.separation_m)
                     if self.separation_m else np.zeros((0, 2), dtype=int))
            self.channels['/live/aircraft'].log(live_scene.aircraft_update(
                state.step, state.ids, state.positions, state.velocities, now_ns,
                in_loss=np.unique(pairs), labels=self.labels), log_time=now_ns)
            self.channels['/live/separation'].log(
                live_scene.separation_update(state.positions, pairs, now_ns), log_time=now_ns)
            self.channels['/live/paths'].log(
                live_scene.paths_update(self.paths, state.ids, now_ns), log_time=now_ns)
            if self.airspace is not None:
                regions = np.asarray(state.regions)
                inside = regions[(regions >= 0) & (regions < self.airspace.n_regions)]
                counts = np.bincount(inside, minlength=self.airspace.n_regions)
                self.channels['/live/regions'].log(
                    live_scene.region_update(self.airspace, counts, now_ns), log_time=now_ns)
            self.scenes_sent += 1

        def close(self):
            self.server.stop()

    return LiveView


def main(args=None):
    """Run the live view until SIGINT/SIGTERM; returns the exit status."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    try:
        node = _node_class()()
    except (RuntimeError, OSError, ValueError) as error:       # e.g. the port is taken
        print(f'live view: cannot start: {error}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):     # stopped while starting
        rclpy.try_shutdown()
        return 0
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if node.context.ok():
            raise
    finally:
        rejected = ', '.join(f'{t} {r}: {n}' for (t, r), n in node.rejected.items())
        print(f'live view: {node.scenes_sent} scenes served'
              f'{f"; dropped {rejected}" if rejected else ""}', flush=True)
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
