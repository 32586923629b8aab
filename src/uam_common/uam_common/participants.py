"""Announcing a node on ``/uam/participants``: the lock-step start handshake and ownership.

Every node that takes part in a run (guidance, each avoidance host, the recorder) owns one
``Announcer``. It publishes a latched ``uam_interfaces/Participant`` whenever a field changes:
the role, whether the node is ready (subscribed, warmed up, its own subscriptions matched), the
/uam/traffic subscriptions it holds, and for an avoidance host the aircraft it owns
(``id % host_count == host_index``) and the node names its commands come from. ``incarnation``
is random per process, so the simulator tells a restarted node from the one before.
"""

import secrets

from uam_common import contract
from uam_interfaces.msg import Participant

ROLE_OTHER = Participant.ROLE_OTHER
ROLE_GUIDANCE = Participant.ROLE_GUIDANCE
ROLE_AVOIDANCE = Participant.ROLE_AVOIDANCE
ROLE_RECORDER = Participant.ROLE_RECORDER


class Announcer:
    """Publishes one node's Participant announcement when it changes.

    Args:
        node: the announcing rclpy Node (its fully qualified name is announced).
        role: ROLE_*.
    """

    def __init__(self, node, role):
        self.node = node
        self.publisher = contract.publisher(node, contract.PARTICIPANTS)
        self.msg = Participant(node=node.get_fully_qualified_name(), role=int(role),
                               incarnation=secrets.randbits(63), ready=False)
        self._sent = None

    @property
    def incarnation(self):
        return int(self.msg.incarnation)

    def announce(self, **fields):
        """Set fields of the announcement (e.g. ``ready=True``) and publish if any changed."""
        for name, value in fields.items():
            if name == 'command_senders':
                value = sorted(str(v) for v in value)
            setattr(self.msg, name, value)
        key = (self.msg.ready, self.msg.host_index, self.msg.host_count,
               tuple(self.msg.command_senders), self.msg.traffic_subscriptions,
               self.msg.paths_revision)
        if key == self._sent:
            return
        self._sent = key
        self.msg.header.stamp = self.node.get_clock().now().to_msg()
        try:
            self.publisher.publish(self.msg)
        except Exception:    # noqa: BLE001 - a context shut down under us: nobody to tell
            if self.node.context.ok():
                raise
