"""Two network namespaces joined by a link that can lose, delay and cut packets (test helper).

``NetnsLink`` makes namespaces ``uam<tag>a`` and ``uam<tag>b`` and joins them by a layer-2
link: a TAP device in each and a relay process (this file run as a script) that copies the
Ethernet frames between the two, dropping each with a probability, delaying each by a fixed
time, or dropping all of them (a cut). It is ``tc netem`` in user space: this machine's kernel
has no netem qdisc (``tc qdisc add ... netem`` answers "Specified qdisc kind is unknown"), and
TAP devices work everywhere ``/dev/net/tun`` does.

Every address lives inside the two namespaces (a private /24 of 10.0.0.0/8); nothing is added
to the namespace the tests run in. The namespaces are deleted on exit, also when the test
fails, and their devices with them.

DDS across the link: Fast DDS must use UDP (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: its
shared-memory transport would otherwise carry the data between processes of one machine
whatever the network does) and discover beyond localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE``
``SUBNET``); multicast discovery is routed onto the link.
"""

import contextlib
import fcntl
import heapq
import os
import random
import select
import shutil
import struct
import subprocess
import sys
import time

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000


def available():
    """Why namespaces cannot be made here ('' if they can)."""
    if os.geteuid() != 0:
        return 'needs root (ip netns)'
    if shutil.which('ip') is None:
        return 'needs iproute2 (ip)'
    if not os.path.exists('/dev/net/tun'):
        return 'needs /dev/net/tun'
    return ''


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], check=check, capture_output=True, text=True)


def dds_environment(env):
    """``env`` with DDS set up to cross the link (UDP only, discovery on the subnet)."""
    return dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', FASTDDS_BUILTIN_TRANSPORTS='UDPv4')


class NetnsLink:
    """Namespaces ``a`` and ``b`` joined by a lossy link; use as a context manager.

    Args:
        tag: a few characters making the names unique (e.g. the test's domain id).
        octet: the second octet of the link's subnet 10.<octet>.<third>.0/24.
    """

    def __init__(self, tag, octet=213):
        self.a = f'uam{tag}a'
        self.b = f'uam{tag}b'
        third = sum(map(ord, str(tag))) % 250 + 1
        self.address_a = f'10.{octet}.{third}.1'
        self.address_b = f'10.{octet}.{third}.2'
        self.relay = None

    def prefix(self, namespace):
        """Command prefix running a program in ``namespace`` ('a' or 'b')."""
        return ['ip', 'netns', 'exec', self.a if namespace == 'a' else self.b]

    def __enter__(self):
        for name in (self.a, self.b):
            _ip('netns', 'del', name, check=False)      # a leftover of a killed run
            _ip('netns', 'add', name)
            _ip('-n', name, 'link', 'set', 'lo', 'up')
        try:
            self.relay = subprocess.Popen(
                self.prefix('a') + [sys.executable, __file__, 'relay', self.b,
                                    self.address_a, self.address_b],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            ready = self.relay.stdout.readline().strip()
            if ready != 'ready':
                raise RuntimeError(f'link relay did not start: {ready!r}')
        except BaseException:
            self.__exit__()
            raise
        return self

    def set(self, loss=0.0, delay_s=0.0, cut=False):
        """Change the link: loss probability per frame, fixed delay [s], cut (drop all)."""
        self.relay.stdin.write(f'{float(loss)} {float(delay_s)} {int(bool(cut))}\n')
        self.relay.stdin.flush()
        answer = self.relay.stdout.readline().strip()
        if answer != 'ok':
            raise RuntimeError(f'link relay: {answer!r}')

    def counters(self):
        """Frames {'forwarded', 'dropped'} so far."""
        self.relay.stdin.write('?\n')
        self.relay.stdin.flush()
        forwarded, dropped = self.relay.stdout.readline().split()
        return {'forwarded': int(forwarded), 'dropped': int(dropped)}

    def __exit__(self, *exc):
        if self.relay is not None and self.relay.poll() is None:
            self.relay.terminate()
            try:
                self.relay.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.relay.kill()
                self.relay.wait()
        for name in (self.a, self.b):
            _ip('netns', 'del', name, check=False)
        return False


def _tap(name):
    fd = os.open('/dev/net/tun', os.O_RDWR)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack('16sH', name.encode(), IFF_TAP | IFF_NO_PI))
    os.set_blocking(fd, False)
    return fd


def relay_main(other_namespace, address_a, address_b):
    """The relay, run inside namespace a: makes tap devices a and b, moves b into the other
    namespace, configures both, then copies frames until stdin closes.
    """
    tap_a, tap_b = 'uamtapa', 'uamtapb'
    fd_a, fd_b = _tap(tap_a), _tap(tap_b)
    _ip('link', 'set', tap_b, 'netns', other_namespace)
    for namespace, tap, address in ((None, tap_a, address_a), (other_namespace, tap_b,
                                                                 address_b)):
        scope = [] if namespace is None else ['-n', namespace]
        _ip(*scope, 'addr', 'add', f'{address}/24', 'dev', tap)
        _ip(*scope, 'link', 'set', tap, 'up')
        _ip(*scope, 'route', 'add', '224.0.0.0/4', 'dev', tap)      # multicast discovery
    rng = random.Random(20240611)
    loss, delay_s, cut = 0.0, 0.0, False
    forwarded = dropped = 0
    queue = []      # (due monotonic, sequence, fd, frame)
    sequence = 0
    print('ready', flush=True)
    stdin = sys.stdin.fileno()
    peer = {fd_a: fd_b, fd_b: fd_a}
    while True:
        timeout = max(0.0, queue[0][0] - time.monotonic()) if queue else 1.0
        readable, _, _ = select.select([fd_a, fd_b, stdin], [], [], timeout)
        for fd in readable:
            if fd == stdin:
                line = sys.stdin.readline()
                if not line:
                    return 0
                if line.strip() == '?':
                    print(forwarded, dropped, flush=True)
                    continue
                loss_s, delay_text, cut_s = line.split()
                loss, delay_s, cut = float(loss_s), float(delay_text), cut_s == '1'
                print('ok', flush=True)
                continue
            for _ in range(64):
                try:
                    frame = os.read(fd, 65536)
                except BlockingIOError:
                    break
                if cut or (loss > 0 and rng.random() < loss):
                    dropped += 1
                    continue
                sequence += 1
                heapq.heappush(queue, (time.monotonic() + delay_s, sequence, peer[fd], frame))
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            _due, _seq, out, frame = heapq.heappop(queue)
            with contextlib.suppress(BlockingIOError, OSError):
                os.write(out, frame)
                forwarded += 1


if __name__ == '__main__':
    if len(sys.argv) == 5 and sys.argv[1] == 'relay':
        sys.exit(relay_main(*sys.argv[2:]))
    print(f'usage: {sys.argv[0]} relay OTHER_NAMESPACE ADDRESS_A ADDRESS_B', file=sys.stderr)
    sys.exit(2)
