"""Malformed messages of every kind the nodes receive, for the fault tests.

Every case builds a message (or service request) that is wrong whatever the state of the run -
wrong lengths, NaN/inf, speeds far above v_max, positions far outside the airspace, implausible
step numbers, commands for aircraft the named sender does not host, announcements in the name
of a node that does not exist - from a ``random.Random`` (hypothesis's ``st.randoms()`` in
process, a seeded one in the process-level test). ``CASES`` lists them as
(name, topic or service, kind, build(rng, context) -> message, reason).
"""

import array
import dataclasses

from geometry_msgs.msg import Point

from uam_common import validation as v
from uam_common.airspace import Airspace
from uam_common.conversions import (
    airspace_to_msg,
    flight_plans_to_msg,
    paths_to_msg,
    time_msg,
)
from uam_interfaces.msg import (
    FlightPlan,
    GuidanceStatus,
    Participant,
    Traffic,
    VelocityCommands,
)
from uam_interfaces.srv import SetRegionCapacity, SetRegionClosed, SubmitFlight

BAD = (float('nan'), float('inf'), -float('inf'))


@dataclasses.dataclass
class Context:
    """What a case may use: the run's airspace, the host count, a real host's sender name."""

    airspace: Airspace
    host_count: int = 2
    host0_sender: str = '/uam/avoidance/avoidance_host_0'


def _traffic(rng, n=3, step=None):
    msg = Traffic(step=rng.randrange(10**9, 2 * 10**9) if step is None else step, dt_s=1.0)
    msg.header.stamp = time_msg(float(msg.step))
    msg.aircraft_ids = array.array('I', sorted(rng.sample(range(1000), n)))
    msg.positions = array.array('d', [rng.uniform(-500, 500) if k % 3 < 2 else 500.0
                                      for k in range(3 * n)])
    msg.velocities = array.array('d', [rng.uniform(-5, 5) for _ in range(3 * n)])
    msg.region_ids = array.array('i', [0] * n)
    return msg


def traffic_short_positions(rng, ctx):
    msg = _traffic(rng, step=rng.randrange(10**9, 2 * 10**9))
    msg.positions = msg.positions[:-rng.randrange(1, 4)]
    return msg


def traffic_non_finite(rng, ctx):
    msg = _traffic(rng)
    values = list(msg.positions)
    values[rng.randrange(len(values))] = rng.choice(BAD)
    msg.positions = array.array('d', values)
    return msg


def traffic_too_fast(rng, ctx):
    msg = _traffic(rng)
    msg.velocities = array.array('d', [rng.choice([20.0 * 3, 1e6])] + list(msg.velocities)[1:])
    return msg


def traffic_far_away(rng, ctx):
    msg = _traffic(rng)
    msg.positions = array.array('d', [rng.choice([3.4e8, -1e6])] + list(msg.positions)[1:])
    return msg


def traffic_far_future(rng, ctx):
    return _traffic(rng)          # a plausible state at step 1e12


def traffic_stale(rng, ctx):
    return _traffic(rng, step=0)  # step 0 again, other aircraft: stale (or a conflict)


def _commands(rng, sender, ids, step):
    msg = VelocityCommands(step=step, sender=sender)
    msg.header.stamp = time_msg(float(step))
    msg.aircraft_ids = array.array('I', ids)
    msg.velocities = array.array('d', [rng.uniform(-5, 5) for _ in range(3 * len(ids))])
    return msg


def commands_length(rng, ctx):
    msg = _commands(rng, ctx.host0_sender, [0, 2], 3)
    msg.velocities = msg.velocities[:-1]
    return msg


def commands_non_finite(rng, ctx):
    msg = _commands(rng, ctx.host0_sender, [0], 3)
    msg.velocities = array.array('d', [rng.choice(BAD), 0.0, 0.0])
    return msg


def commands_too_fast(rng, ctx):
    msg = _commands(rng, ctx.host0_sender, [0], 3)
    msg.velocities = array.array('d', [rng.choice([40.0, 1e6]), 0.0, 0.0])
    return msg


def commands_unknown_sender(rng, ctx):
    return _commands(rng, '/intruder/host', [0, 1], rng.randrange(1, 50))


def commands_not_owner(rng, ctx):
    # host 0's real name, commanding aircraft of host 1 (odd ids with two hosts)
    return _commands(rng, ctx.host0_sender, [1 + 2 * rng.randrange(20)], rng.randrange(1, 50))


def plans_non_finite(rng, ctx):
    return flight_plans_to_msg(0.0, [rng.randrange(100)], [[rng.choice(BAD), 0.0, 500.0]],
                               [[100.0, 0.0, 500.0]], [0.0])


def plans_far_away(rng, ctx):
    return flight_plans_to_msg(0.0, [rng.randrange(100)], [[0.0, 0.0, 500.0]],
                               [[1e7, 0.0, 500.0]], [0.0])


def _paths(waypoints, region_ids=(), count=None):
    msg = paths_to_msg(0.0, 1, 0, 'injected', {0: ([[0.0, 0.0, 500.0], [1.0, 0.0, 500.0]], [])})
    msg.waypoint_counts = array.array('I', [len(waypoints) // 3 if count is None else count])
    msg.waypoints = array.array('d', waypoints)
    msg.region_ids = array.array('i', region_ids)
    return msg


def paths_one_waypoint(rng, ctx):
    return _paths([0.0, 0.0, 500.0])


def paths_non_finite(rng, ctx):
    return _paths([rng.choice(BAD), 0.0, 500.0, 100.0, 0.0, 500.0])


def paths_length(rng, ctx):
    return _paths([0.0] * rng.choice([4, 5, 7, 8]), count=2)


def status_far_future(rng, ctx):
    return GuidanceStatus(step=rng.randrange(10**9, 2 * 10**9), revision=1)


def status_absurd_revision(rng, ctx):
    return GuidanceStatus(step=rng.randrange(1, 50), revision=rng.randrange(10**8, 10**9))


def airspace_other_geometry(rng, ctx):
    msg = airspace_to_msg(ctx.airspace)
    msg.rings = int(msg.rings) + rng.randrange(1, 3)
    return msg


def airspace_non_finite(rng, ctx):
    msg = airspace_to_msg(ctx.airspace)
    msg.regions[rng.randrange(len(msg.regions))].critical_accumulation = rng.choice(BAD)
    return msg


def participant_bad_role(rng, ctx):
    return Participant(node='/uam/fake', role=rng.randrange(4, 256), ready=True)


def participant_bad_host(rng, ctx):
    return Participant(node='/uam/fake', role=Participant.ROLE_AVOIDANCE, ready=True,
                       host_index=ctx.host_count + rng.randrange(5), host_count=ctx.host_count)


def participant_not_in_graph(rng, ctx):
    return Participant(node=f'/no_such_node_{rng.randrange(10**6)}',
                       role=Participant.ROLE_AVOIDANCE, ready=True, incarnation=5, host_index=0,
                       host_count=ctx.host_count, command_senders=['/no_such_node/host'])


def closed_bad_region(rng, ctx):
    return SetRegionClosed.Request(region_ids=[ctx.airspace.n_regions + rng.randrange(100)],
                                   closed=True)


def capacity_bad_value(rng, ctx):
    return SetRegionCapacity.Request(region_ids=[0], critical_accumulation=rng.choice(
        [float('nan'), -1.0, 1e9]))


def submit_bad_flight(rng, ctx):
    far = rng.choice([True, False])
    return SubmitFlight.Request(plan=FlightPlan(
        origin=Point(x=0.0, y=0.0, z=500.0),
        destination=Point(x=9000.0 if far else float('nan'), y=0.0, z=500.0)))


# (name, topic or service, 'topic' | 'service', build, reason)
CASES = [
    ('traffic: short positions', '/uam/traffic', 'topic', traffic_short_positions,
     v.LENGTH_MISMATCH),
    ('traffic: NaN/inf', '/uam/traffic', 'topic', traffic_non_finite, v.NON_FINITE),
    ('traffic: too fast', '/uam/traffic', 'topic', traffic_too_fast, v.SPEED_ABOVE_MAX),
    ('traffic: far away', '/uam/traffic', 'topic', traffic_far_away, v.OUTSIDE_AIRSPACE),
    ('traffic: far future step', '/uam/traffic', 'topic', traffic_far_future, v.FUTURE_STEP),
    ('traffic: step 0 again', '/uam/traffic', 'topic', traffic_stale, v.STALE_STEP),
    ('commands: lengths', '/uam/commands', 'topic', commands_length, v.LENGTH_MISMATCH),
    ('commands: NaN/inf', '/uam/commands', 'topic', commands_non_finite, v.NON_FINITE),
    ('commands: too fast', '/uam/commands', 'topic', commands_too_fast, v.SPEED_ABOVE_MAX),
    ('commands: unknown sender', '/uam/commands', 'topic', commands_unknown_sender,
     v.UNKNOWN_SENDER),
    ('commands: not the owner', '/uam/commands', 'topic', commands_not_owner, v.NOT_OWNER),
    ('plans: NaN/inf', '/uam/flight_plans', 'topic', plans_non_finite, v.NON_FINITE),
    ('plans: far away', '/uam/flight_plans', 'topic', plans_far_away, v.OUTSIDE_AIRSPACE),
    ('paths: one waypoint', '/uam/paths', 'topic', paths_one_waypoint, v.TOO_FEW_WAYPOINTS),
    ('paths: NaN/inf', '/uam/paths', 'topic', paths_non_finite, v.NON_FINITE),
    ('paths: lengths', '/uam/paths', 'topic', paths_length, v.LENGTH_MISMATCH),
    ('status: far future', '/uam/guidance_status', 'topic', status_far_future, v.FUTURE_STEP),
    ('status: absurd revision', '/uam/guidance_status', 'topic', status_absurd_revision,
     v.BAD_VALUE),
    ('airspace: other geometry', '/uam/airspace', 'topic', airspace_other_geometry,
     v.GEOMETRY_MISMATCH),
    ('airspace: NaN/inf capacity', '/uam/airspace', 'topic', airspace_non_finite, v.NON_FINITE),
    ('participant: bad role', '/uam/participants', 'topic', participant_bad_role, v.BAD_VALUE),
    ('participant: bad host index', '/uam/participants', 'topic', participant_bad_host,
     v.BAD_VALUE),
    ('participant: not in the graph', '/uam/participants', 'topic', participant_not_in_graph,
     v.UNKNOWN_SENDER),
    ('set_region_closed: no such region', '/uam/guidance/set_region_closed', 'service',
     closed_bad_region, v.UNKNOWN_ID),
    ('set_region_capacity: bad value', '/uam/guidance/set_region_capacity', 'service',
     capacity_bad_value, None),
    ('submit_flight: bad point', '/uam/sim/submit_flight', 'service', submit_bad_flight, None),
]

SERVICE_TYPES = {'/uam/guidance/set_region_closed': SetRegionClosed,
                 '/uam/guidance/set_region_capacity': SetRegionCapacity,
                 '/uam/sim/submit_flight': SubmitFlight}


class Injector:
    """A node's publishers and clients for every case; ``inject`` sends one case's message.

    Args:
        node: an rclpy Node to create the endpoints on.
        ctx: the Context for the cases.
    """

    def __init__(self, node, ctx):
        from uam_common import contract
        self.node = node
        self.ctx = ctx
        by_name = {t.name: t for t in contract.TOPICS}
        self.publishers = {}
        for _name, topic, kind, _build, _reason in CASES:
            if kind == 'topic' and topic not in self.publishers:
                spec = by_name[topic]
                self.publishers[topic] = node.create_publisher(
                    contract.message_class(spec.type_name), topic, spec.qos)
        self.clients = {name: node.create_client(kind, name)
                        for name, kind in SERVICE_TYPES.items()}
        self.sent = []            # (case name, topic, reason)
        self.answers = []         # service responses

    def matched(self, nodes):
        """Every publisher is matched with every subscription the graph shows on its topic,
        and each of ``nodes`` (fully qualified names) subscribes to one of them: a message sent
        now reaches everyone (under load discovery can take longer than the run's start).
        """
        subscribers = set()
        for topic, publisher in self.publishers.items():
            infos = self.node.get_subscriptions_info_by_topic(topic)
            if publisher.get_subscription_count() < len(infos):
                return False
            subscribers |= {f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos}
        return set(nodes) <= subscribers

    def inject(self, case, rng):
        name, topic, kind, build, reason = case
        msg = build(rng, self.ctx)
        if kind == 'topic':
            self.publishers[topic].publish(msg)
        else:
            client = self.clients[topic]
            if not client.service_is_ready():
                return False
            future = client.call_async(msg)
            future.add_done_callback(lambda f: self.answers.append((name, f.result())))
        self.sent.append((name, topic, reason))
        return True
