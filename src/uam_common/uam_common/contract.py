"""The ROS graph contract of uam-atm: topic names, types and QoS, in one place.

Every node of this workspace, the recorder and the replay take their topics from here; a user's
own node (any language) honours the same table, which the README reproduces. Topic names are
absolute (``/uam/...``) because they are one shared world; per-aircraft agents are named
``/uam/aircraft/a<id>`` (see ``agent_name``).

QoS: data published once and valid until replaced (airspace, flight plans, paths, scenario,
participants) is RELIABLE + TRANSIENT_LOCAL + KEEP_LAST 1 on both ends, so a late joiner gets
the current snapshot; per-step streams are RELIABLE + VOLATILE. The commands topic keeps every
sample (KEEP_ALL: with one Node per aircraft a step brings one message per aircraft, more than
any fixed queue); the others keep 100, far more than lock-step ever has in flight (one traffic
and one status per step, which a receiver that lost one gets again: docs/distributed.md).
Guidance's status stream offers a liveliness lease of ``GUIDANCE_LEASE_S``: an avoidance host
sees within that time that guidance is gone and stops waiting for it.
"""

import dataclasses

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

FRAME_ID = 'airspace'

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
# For viewers (RViz, Foxglove, the recorder): reliable so that the bag holds every marker set; a
# viewer's best-effort subscription matches it too. Keep last 5: a slow viewer sees the newest.
VIEW = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                  reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
ALL_SAMPLES = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
# Guidance asserts its liveliness this often at least [s]; a subscriber that asks for a lease of
# GUIDANCE_LEASE_S (hosts do) is told within about that time when guidance is gone. A publisher
# offering no lease (infinite) does not match such a subscriber.
GUIDANCE_LEASE_S = 1.0
GUIDANCE_STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE,
                             liveliness=LivelinessPolicy.AUTOMATIC,
                             liveliness_lease_duration=Duration(seconds=GUIDANCE_LEASE_S))
GUIDANCE_WATCH = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE,
                            liveliness=LivelinessPolicy.AUTOMATIC,
                            liveliness_lease_duration=Duration(seconds=2 * GUIDANCE_LEASE_S))
# Subscribers of topics with many publishers, latched (participants) or not (diagnostics): one
# sample per publisher must not push out another's before the callback takes it.
WATCH_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)


@dataclasses.dataclass(frozen=True)
class Topic:
    """One topic of the contract."""

    name: str
    type_name: str          # 'pkg/msg/Type'
    qos: QoSProfile
    publisher: str          # who publishes it
    description: str
    watch_qos: QoSProfile | None = None     # subscribers' profile when not derived (below)

    @property
    def latched(self):
        return self.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL

    @property
    def subscription_qos(self):
        """The QoS to subscribe with: the publishers' profile, but a latched topic keeps one
        sample per publisher (``WATCH_LATCHED``), so that another publisher's message - a
        malformed one, say - never pushes out the good one before the callback takes it; a
        topic with a liveliness lease is watched with a longer one (``watch_qos``).
        """
        if self.watch_qos is not None:
            return self.watch_qos
        return WATCH_LATCHED if self.latched else self.qos


CLOCK_TOPIC = Topic('/clock', 'rosgraph_msgs/msg/Clock', CLOCK, 'sim',
                    'simulation time; every node runs with use_sim_time')
SCENARIO = Topic('/uam/scenario', 'std_msgs/msg/String', LATCHED, 'sim',
                 'the scenario the simulator runs, as YAML (for late joiners and reports)')
AIRSPACE = Topic('/uam/airspace', 'uam_interfaces/msg/Airspace', LATCHED, 'guidance',
                 'regions, layers, tubes, capacities, closed regions and sub-cells')
FLIGHT_PLANS = Topic('/uam/flight_plans', 'uam_interfaces/msg/FlightPlans', LATCHED, 'sim',
                     'every flight not yet arrived: id, origin, destination, departure time')
TRAFFIC = Topic('/uam/traffic', 'uam_interfaces/msg/Traffic', STREAM, 'sim',
                'per step: every active aircraft id, position, velocity, region')
HANDOVER = Topic('/uam/handover', 'uam_interfaces/msg/Handover', ALL_SAMPLES, 'avoidance',
                 'with the traffic split into sectors: per step and host, the agents that left '
                 'its sector (their remaining paths)')
PATHS = Topic('/uam/paths', 'uam_interfaces/msg/FlightPaths', LATCHED, 'guidance',
              'every current path (snapshot per replan): waypoints, region ids, revision')
GUIDANCE_STATUS = Topic('/uam/guidance_status', 'uam_interfaces/msg/GuidanceStatus',
                        GUIDANCE_STREAM, 'guidance', 'per traffic step: handled, latest paths '
                        'revision (lock-step synchronisation)', watch_qos=GUIDANCE_WATCH)
COMMANDS = Topic('/uam/commands', 'uam_interfaces/msg/VelocityCommands', ALL_SAMPLES,
                 'avoidance', 'per step and agent host: velocity commands of its aircraft')
PARTICIPANTS = Topic('/uam/participants', 'uam_interfaces/msg/Participant', LATCHED, 'any',
                     'each node of a run: role, ready for lock-step, aircraft it commands')
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DIAGNOSTICS_QOS,
                    'every node', 'per node: rejected messages per topic and reason (standard '
                    'ROS diagnostics)')
METRICS = Topic('/uam/metrics', 'uam_interfaces/msg/Metrics', STREAM, 'sim', 'live KPIs')
MARKERS = Topic('/uam/markers', 'visualization_msgs/msg/MarkerArray', VIEW, 'sim',
                'aircraft, regions coloured by accumulation, closed regions (RViz/Foxglove)')

# Published only when the traffic is split into sectors (``traffic_split: sectors``).
SPLIT_ONLY_TOPICS = (HANDOVER,)

TOPICS = (CLOCK_TOPIC, SCENARIO, AIRSPACE, FLIGHT_PLANS, TRAFFIC, PATHS, GUIDANCE_STATUS,
          COMMANDS, HANDOVER, METRICS, MARKERS, PARTICIPANTS, DIAGNOSTICS)


def sector_traffic(sector):
    """The traffic topic of one sector when the traffic is split (``uam_common.sectors``):
    ``/uam/traffic/sector_<k>``, the sector's aircraft and its halo, as /uam/traffic otherwise.
    Not recorded: /uam/traffic still carries the whole fleet.
    """
    return Topic(f'{TRAFFIC.name}/sector_{int(sector)}', TRAFFIC.type_name, TRAFFIC.qos, 'sim',
                 f'per step: the aircraft of sector {int(sector)} and its halo')



@dataclasses.dataclass(frozen=True)
class Service:
    """One service of the contract."""

    name: str
    type_name: str          # 'pkg/srv/Type'
    server: str             # who serves it
    description: str


SET_REGION_CLOSED = Service('/uam/guidance/set_region_closed',
                            'uam_interfaces/srv/SetRegionClosed', 'guidance',
                            'close or reopen regions or sub-cells (dynamic no-fly zones)')
SET_REGION_CAPACITY = Service('/uam/guidance/set_region_capacity',
                              'uam_interfaces/srv/SetRegionCapacity', 'guidance',
                              'set N_cr of regions')
REPLAN = Service('/uam/guidance/replan', 'uam_interfaces/srv/Replan', 'guidance',
                 'replan every active aircraft now; answers the revision published')
SUBMIT_FLIGHT = Service('/uam/sim/submit_flight', 'uam_interfaces/srv/SubmitFlight', 'sim',
                        'a new flight during the run')

SERVICES = (SET_REGION_CLOSED, SET_REGION_CAPACITY, REPLAN, SUBMIT_FLIGHT)


def agent_name(aircraft_id):
    """Name of one aircraft's avoidance agent, e.g. ``/uam/aircraft/a17``."""
    return f'/uam/aircraft/a{int(aircraft_id)}'


def message_class(type_name):
    """Import a message or service class from its ``'pkg/msg/Type'`` (``srv``) name."""
    import importlib
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def publisher(node, topic):
    """The node's publisher of a contract ``Topic``: its name, type and QoS."""
    return node.create_publisher(message_class(topic.type_name), topic.name, topic.qos)


def subscription(node, topic, callback, **kwargs):
    """The node's subscription to a contract ``Topic`` (``Topic.subscription_qos``)."""
    return node.create_subscription(message_class(topic.type_name), topic.name, callback,
                                    topic.subscription_qos, **kwargs)


def service(node, entry, callback):
    """The node's server of a contract ``Service``."""
    return node.create_service(message_class(entry.type_name), entry.name, callback)


def client(node, entry):
    """A client of a contract ``Service``."""
    return node.create_client(message_class(entry.type_name), entry.name)
