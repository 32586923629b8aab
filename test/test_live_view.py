"""The Foxglove live view: scenes from numpy, the saved layout, and a real WebSocket client.

The client speaks the Foxglove WebSocket protocol as the Foxglove app does (subprotocol
``foxglove.sdk.v1``): JSON ``serverInfo`` and ``advertise`` (channels with their encodings and
schemas, protobuf schemas as a base64 FileDescriptorSet), a JSON ``subscribe``, then binary
message frames (opcode 1, uint32 subscription id, uint64 log time, the message), decoded with
protobuf from the advertised schema alone.
"""

import base64
import json
import pathlib
import re
import struct
import subprocess
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
import yaml

from uam_common import contract
from uam_common.airspace import Airspace
from uam_common.conversions import airspace_to_msg, paths_to_msg, traffic_to_msg
from uam_sim.scenario import load_scenario
from uam_tools import live_scene, live_view
from uam_tools.bag_writer import BagTopic, BagWriter
from uam_tools.executables import executable_path

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'
SUBPROTOCOL = 'foxglove.sdk.v1'


def test_saved_layout_is_the_one_the_code_generates():
    saved = (ROOT / 'config' / 'foxglove' / 'uam-live.json').read_text()
    assert saved == live_view.layout_json(), 'regenerate config/foxglove/uam-live.json'
    layout = json.loads(saved)
    text = json.dumps(layout)
    for channel in live_view.SCENE_CHANNELS:
        assert f'"{channel}"' in text
    plotted = set(re.findall(r'/live/metrics\.(\w+)', text))
    assert plotted <= {name for name, _ in live_view.METRIC_FIELDS}
    assert {'n_active', 'avg_travel_speed_mps', 'min_separation_m', 'los_events'} <= plotted


def test_an_arrow_points_along_the_velocity():
    velocities = np.array([[10.0, 0.0, 0.0], [0.0, -5.0, 0.0], [3.0, 4.0, 5.0]])
    update = live_scene.aircraft_update(7, [1, 2, 3], np.zeros((3, 3)), velocities, 0)
    entity = live_scene_entity(update)
    assert entity['metadata'] == {'step': '7', 'aircraft': '3'}
    for arrow, v in zip(entity['arrows'], velocities):
        q = arrow['orientation']
        assert rotate_x(q) == pytest.approx(v / np.linalg.norm(v), abs=1e-9)


def live_scene_entity(update):
    """The first entity of a SceneUpdate as plain data (decoded from its own encoding)."""
    message = live_scene.decoded(update)
    entity = message.entities[0]
    return {
        'metadata': {kv.key: kv.value for kv in entity.metadata},
        'arrows': [{'orientation': (a.pose.orientation.x, a.pose.orientation.y,
                                    a.pose.orientation.z, a.pose.orientation.w)}
                   for a in entity.arrows]}


def rotate_x(q):
    """The unit x axis rotated by quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])


def test_loss_pairs_are_the_pairs_closer_than_the_separation():
    rng = np.random.default_rng(3)
    positions = rng.uniform(0, 400, size=(60, 3))
    pairs = {tuple(p) for p in live_scene.loss_pairs(positions, 100.0).tolist()}
    brute = {(i, j) for i in range(60) for j in range(i + 1, 60)
             if np.linalg.norm(positions[i] - positions[j]) < 100.0}
    assert pairs == brute and pairs


def test_regions_are_coloured_by_accumulation_and_closure():
    airspace = Airspace(load_scenario(str(SCENARIO)).airspace)
    airspace.set_region_closed([3])
    counts = np.zeros(airspace.n_regions)
    counts[5] = 1e9                                           # far above N_cr
    update = live_scene.region_update(airspace, counts, 0)
    message = live_scene.decoded(update)
    (layer,) = message.entities
    assert len(layer.triangles) == airspace.n_regions
    colour = [(t.colors[0].r, t.colors[0].g, t.colors[0].b) for t in layer.triangles]
    assert colour[3] == pytest.approx((0.55, 0.05, 0.05), abs=1e-6)       # closed
    assert colour[5] == pytest.approx((1.0, 0.0, 0.1), abs=1e-6)          # full: red
    assert colour[0][1] > colour[0][0]                                    # empty: green


# ------------------------------------------------------------------- a real client, a replay

def message_class(schema_or_channel):
    """A protobuf class from a Foxglove schema object or an advertised channel."""
    if isinstance(schema_or_channel, dict):
        name, data = schema_or_channel['schemaName'], base64.b64decode(
            schema_or_channel['schema'])
    else:
        name, data = schema_or_channel.name, schema_or_channel.data
    files = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def make_bag(directory, steps=30):
    """A recording to replay: scenario, airspace (R0 closed), paths, metrics, and traffic whose
    aircraft count changes every step, with aircraft 0 and 1 always 60 m apart (one loss of
    separation: 2 r_s = 100 m in the default scenario).
    """
    scenario = load_scenario(str(SCENARIO))
    airspace = Airspace(scenario.airspace)
    airspace.set_region_closed([0])
    counts = {}
    topics = [BagTopic(t.name, t.type_name, t.qos) for t in contract.TOPICS]
    metrics_type = contract.message_class(contract.METRICS.type_name)
    scenario_msg = contract.message_class(contract.SCENARIO.type_name)(
        data=yaml.safe_dump(scenario.to_dict()))
    with BagWriter(directory, topics) as bag:
        t0 = time.time_ns()
        bag.write('/uam/scenario', serialize_message(scenario_msg), t0)
        bag.write('/uam/airspace', serialize_message(airspace_to_msg(airspace)), t0)
        paths = {i: (np.array([[-800.0, 100.0 * i, 500.0], [0.0, 0.0, 500.0],
                               [800.0, 100.0 * i, 500.0]]), np.array([0])) for i in range(12)}
        bag.write('/uam/paths', serialize_message(
            paths_to_msg(0.0, 1, 0, 'test', paths)), t0)
        for step in range(steps):
            n = 2 + step % 9
            positions = np.array([[-600.0 + 20 * step + 60.0 * (i == 1) + 150.0 * (i > 1),
                                   150.0 * i * (i > 1), 500.0] for i in range(n)])
            velocities = np.tile([20.0, 0.0, 0.0], (n, 1))
            regions = airspace.region_of(positions)
            msg = traffic_to_msg(step, float(step), 1.0, np.arange(n), positions, velocities,
                                 regions)
            log_ns = t0 + int((step + 1) * 0.15e9)
            bag.write('/uam/traffic', serialize_message(msg), log_ns)
            metrics = metrics_type(step=step, n_active=n, avg_travel_speed_mps=20.0,
                                   min_separation_m=60.0)
            bag.write('/uam/metrics', serialize_message(metrics), log_ns)
            counts[step] = n
    return counts


@pytest.mark.system
def test_replay_with_foxglove_serves_scenes_a_websocket_client_decodes(ros_env, tmp_path):
    counts = make_bag(tmp_path / 'bag')
    replay = subprocess.Popen(
        [executable_path('uam_tools', 'replay'), str(tmp_path / 'bag'), '--foxglove', '0',
         '--start-delay', '4', '--wait-subscribers', '5'], env=ros_env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        url = None
        for line in replay.stdout:
            lines.append(line)
            match = re.search(r'(ws://[\d.]+:\d+)', line)
            if match:
                url = match.group(1)
                break
        assert url, ''.join(lines)
        scenes = receive(url, timeout_s=60)
        output, _ = replay.communicate(timeout=60)
    finally:
        if replay.poll() is None:
            replay.kill()
            replay.wait()
    assert replay.returncode == 0, ''.join(lines) + output
    channels, messages = scenes
    assert {c['topic']: (c['encoding'], c['schemaName']) for c in channels.values()} == {
        '/live/regions': ('protobuf', 'foxglove.SceneUpdate'),
        '/live/aircraft': ('protobuf', 'foxglove.SceneUpdate'),
        '/live/paths': ('protobuf', 'foxglove.SceneUpdate'),
        '/live/separation': ('protobuf', 'foxglove.SceneUpdate'),
        '/live/metrics': ('json', 'uam_atm.LiveMetrics')}
    aircraft = messages['/live/aircraft']
    assert len(aircraft) >= 3, f'{len(aircraft)} aircraft scenes'
    for update in aircraft:
        (entity,) = update.entities
        meta = {kv.key: kv.value for kv in entity.metadata}
        step = int(meta['step'])
        assert len(entity.arrows) == counts[step] == int(meta['aircraft'])
        assert len(entity.texts) == counts[step]
        assert entity.frame_id == 'airspace'
    for update in messages['/live/separation']:
        (entity,) = update.entities
        assert {kv.key: kv.value for kv in entity.metadata} == {'pairs': '1'}
        assert len(entity.lines) == 1 and len(entity.lines[0].points) == 2
    (regions,) = messages['/live/regions'][-1].entities
    assert len(regions.triangles) == 19
    assert regions.triangles[0].colors[0].r == pytest.approx(0.55)         # R0 closed
    assert all(len(u.entities[0].lines) >= 2 for u in messages['/live/paths'])
    metrics = messages['/live/metrics']
    assert metrics and all(m['avg_travel_speed_mps'] == 20.0 for m in metrics)
    assert all(m['min_separation_m'] == 60.0 for m in metrics)
    assert [m['step'] for m in metrics] == sorted(m['step'] for m in metrics)


def receive(url, timeout_s):
    """Connect, subscribe to every advertised channel, decode what arrives until the server
    closes, or the stream has been quiet for 3 s after the first messages, or the timeout.

    Returns:
        (channels by id, topic -> list of decoded messages).
    """
    messages = {}
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=20) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels = {}
        info = None
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(channels) < 5:
            frame = json.loads(ws.recv(timeout=20))
            if frame['op'] == 'serverInfo':
                info = frame
            elif frame['op'] == 'advertise':
                channels.update({c['id']: c for c in frame['channels']})
        assert info is not None and 'uam-atm' in info['name']
        decoders = {}
        subscriptions = []
        for index, (channel_id, channel) in enumerate(sorted(channels.items()), start=1):
            subscriptions.append({'id': index, 'channelId': channel_id})
            if channel['encoding'] == 'json':
                decoders[index] = (channel['topic'], json.loads)
            else:
                decoders[index] = (channel['topic'], message_class(channel).FromString)
        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))
        deadline = time.monotonic() + timeout_s
        quiet_until = None
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=1.0)
            except ConnectionClosed:               # the replay ended and its live view with it
                break
            except TimeoutError:
                if quiet_until is not None and time.monotonic() > quiet_until:
                    break
                continue
            if isinstance(frame, bytes) and frame[0] == 1:
                subscription, _log_time_ns = struct.unpack_from('<IQ', frame, 1)
                topic, decode = decoders[subscription]
                messages.setdefault(topic, []).append(decode(frame[13:]))
                quiet_until = time.monotonic() + 3.0
    return channels, messages
