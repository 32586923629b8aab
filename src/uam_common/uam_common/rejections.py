"""The ROS side of message validation: count a rejected message, log it once, report it.

Every node of the workspace owns one ``RejectionReporter``. Its callbacks run the checks of
``uam_common.validation``; on ``Rejected`` they call ``reporter.reject(topic, rejection)``, which
counts it per (topic, reason), logs the first one of each kind as a warning (later ones are
only counted), and publishes the node's counts on ``/diagnostics`` (standard
``diagnostic_msgs/DiagnosticArray``, one status named ``'<node>: message validation'``): at
once when a new kind appears, else at most every ``min_interval_s``, and every ``period_s`` as a
heartbeat. Timers run on the steady wall clock (the nodes use simulation time).
"""

import time

from rclpy.clock import Clock, ClockType

from uam_common import contract
from uam_common.conversions import rejections_to_diagnostics
from uam_common.validation import Rejected, RejectionCounts


class RejectionReporter:
    """Counts, logs and publishes one node's rejected messages.

    Args:
        node: the rclpy Node (its name labels the counts).
        period_s: heartbeat period of the /diagnostics message [s, wall].
        min_interval_s: at most one message per this interval while counts change [s, wall].
    """

    def __init__(self, node, period_s=1.0, min_interval_s=0.2):
        self.node = node
        self.name = node.get_fully_qualified_name()
        self.counts = RejectionCounts()
        self.min_interval_s = float(min_interval_s)
        self._published_s = -1e9
        self._dirty = False
        self.publisher = contract.publisher(node, contract.DIAGNOSTICS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = node.create_timer(period_s, self.publish, clock=steady)
        self.flush_timer = node.create_timer(self.min_interval_s, self._flush, clock=steady)

    def reject(self, topic, rejection):
        """Count a rejected message on ``topic`` (a topic or service name); never raises."""
        if not isinstance(rejection, Rejected):
            rejection = Rejected('bad_value', str(rejection))
        if self.counts.add(topic, rejection.reason):
            self.node.get_logger().warning(
                f'rejected a message on {topic}: {rejection} (first of its kind: later ones '
                'are counted on /diagnostics, not logged)')
        self._dirty = True
        if time.monotonic() - self._published_s >= self.min_interval_s:
            self.publish()

    def _flush(self):
        if self._dirty:
            self.publish()

    def publish(self):
        """Publish the counts now (also the heartbeat)."""
        self._dirty = False
        self._published_s = time.monotonic()
        try:
            self.publisher.publish(rejections_to_diagnostics(self.name, self.counts.items()))
        except Exception:    # noqa: BLE001 - a context shut down under us: nothing to report to
            if self.node.context.ok():
                raise
