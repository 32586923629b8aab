"""A node's shutdown that does not finish says where it is stuck.

A node stops on SIGINT/SIGTERM by leaving its executor, destroying its entities and shutting
rclpy down; the DDS participant goes with the interpreter. If any of that blocks (a DDS call
waiting on a peer that is gone, say), the launcher escalates to SIGTERM and SIGKILL after its
grace period and the log would say nothing about why. ``report_if_stuck`` arms faulthandler's
watchdog, a C thread that needs no GIL: past ``after_s`` it writes every thread's Python stack
to stderr (the node's log), and the node goes on exiting.
"""

import faulthandler
import sys

# Below the launcher's grace between SIGINT and SIGTERM (10 s for a host).
STUCK_SHUTDOWN_REPORT_S = 6.0


def report_if_stuck(after_s: float = STUCK_SHUTDOWN_REPORT_S) -> None:
    """From now on, a process still alive after ``after_s`` [s] prints its threads' stacks once.

    Call it when the shutdown begins; it stays armed through the interpreter's finalization.
    """
    faulthandler.dump_traceback_later(after_s, repeat=False, file=sys.stderr, exit=False)
