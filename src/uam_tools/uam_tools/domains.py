"""DDS domain ids for runs and tests that must not hear each other. No rclpy.

Two ``uam run`` on the default domain, or two test sessions on one machine, would otherwise
cross-talk: every participant on a ``ROS_DOMAIN_ID`` talks to every other. A domain is
*reserved* the way ROS's own ``domain_coordinator`` (used by launch_testing) does it, so the two
schemes exclude each other: by binding the TCP port ``32768 + domain`` for as long as the
reservation lasts (the kernel releases it when the holder exits, even on SIGKILL, so a crashed
run never leaks a domain). A domain is only *free* when, beyond that, no UDP socket of this
network namespace is bound in its RTPS port range (``7400 + 250 d`` .. ``7400 + 250 d + 249``,
the default port mapping of the DDS interoperability spec): that catches DDS participants that
did not reserve it, e.g. a user's own nodes started by hand with that ``ROS_DOMAIN_ID``.

Ids come from 1..100: inside the range ROS documents as safe on Linux (0-101; the ports of
larger ids reach the ephemeral range), and never 0, the default everyone else uses.
"""

import contextlib
import os
import socket

FIRST_DOMAIN = 1
LAST_DOMAIN = 100
# Same base as ros2/ament_cmake_ros domain_coordinator, so both schemes exclude each other.
RESERVATION_PORT_BASE = 32768
RTPS_PORT_BASE = 7400
RTPS_DOMAIN_GAIN = 250


class NoFreeDomain(RuntimeError):
    """Every domain id of FIRST_DOMAIN..LAST_DOMAIN is reserved or in use."""


def rtps_ports(domain_id: int) -> range:
    """UDP ports the participants of one domain bind (default RTPS port mapping)."""
    start = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * int(domain_id)
    return range(start, start + RTPS_DOMAIN_GAIN)


def bound_udp_ports() -> set[int]:
    """Local ports of every UDP socket of this network namespace (from /proc/net/udp{,6})."""
    ports = set()
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(table, encoding='ascii') as lines:
                next(lines, None)               # header
                for line in lines:
                    local = line.split()[1]     # 'ADDR:PORT' in hex
                    ports.add(int(local.rsplit(':', 1)[1], 16))
        except OSError:
            continue
    return ports


def domain_in_use(domain_id: int, bound: set[int] | None = None) -> bool:
    """Whether some DDS participant of this namespace uses ``domain_id`` (a port of its range
    is bound).
    """
    bound = bound_udp_ports() if bound is None else bound
    ports = rtps_ports(domain_id)
    return any(port in bound for port in ports)


def _try_reserve(domain_id: int) -> socket.socket | None:
    holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        holder.bind(('127.0.0.1', RESERVATION_PORT_BASE + domain_id))
    except OSError:
        holder.close()
        return None
    return holder


@contextlib.contextmanager
def reserved_domain(start: int | None = None):
    """Reserve a free domain id for the ``with`` block; yields the id.

    Args:
        start: the id to try first (the search wraps around FIRST_DOMAIN..LAST_DOMAIN); default
            spread by process id so concurrent callers rarely probe the same ids.

    Raises:
        NoFreeDomain: all ids are taken.
    """
    span = LAST_DOMAIN - FIRST_DOMAIN + 1
    first = (os.getpid() * 7 if start is None else int(start) - FIRST_DOMAIN) % span
    bound = bound_udp_ports()
    for offset in range(span):
        domain_id = FIRST_DOMAIN + (first + offset) % span
        if domain_in_use(domain_id, bound):
            continue
        holder = _try_reserve(domain_id)
        if holder is None:
            continue
        try:
            yield domain_id
        finally:
            holder.close()
        return
    raise NoFreeDomain(f'no free ROS domain id in {FIRST_DOMAIN}..{LAST_DOMAIN}: every one is '
                       'reserved by another run or test, or used by DDS participants')


class DomainReservation:
    """A reservation held until ``release()`` (for a launcher that holds it for a whole run)."""

    def __init__(self, start: int | None = None):
        self._context: contextlib.AbstractContextManager | None = reserved_domain(start)
        self.domain_id = self._context.__enter__()

    def release(self) -> None:
        if self._context is not None:
            self._context.__exit__(None, None, None)
            self._context = None
