"""The simulator node's stepping, without ROS: who must be ready, when a step is integrated.

``SimNode`` is a thin adapter: it feeds events in (a participant announced itself, step k's
traffic went out, commands arrived, the wall clock ticked) and carries out the actions that
come back. Everything here is plain Python and numpy, tested without DDS.

``Readiness``: the start handshake. Every participant announces itself on ``/uam/participants``
(role, ready, the /uam/traffic subscriptions it holds, the nodes it sends commands from). Step 0
goes out when every expected participant is ready and the simulator's own endpoints are matched
with theirs: its traffic publisher sees at least the announced number of subscriptions, its
commands subscription at least the announced number of command senders.

``StepScheduler``: one open step at a time.

``ClosureSchedule``: which of the scenario's scheduled no-fly zones start or end at a step, to
be sent to guidance before that step's traffic (and every active one again for a guidance that
restarted or missed an answer). ``is_due`` and ``run_summary``: the publication cadence and the
run's summary.

- Lock-step: the step is integrated as soon as every active aircraft has a command; until then
  the traffic is sent again every ``resend_period_s`` (``Resend``: receivers answer a repeated
  step from what they computed, so a lost traffic, status or command message is recovered and
  nothing is computed twice); after ``command_deadline_s`` it is integrated without the missing
  aircraft (each a deadline miss, they keep their last command).
- Real-time: the wall clock paces the steps, step k ends at ``start + (k + 1) period``; whatever
  commands arrived by then are used.

Commands for another step than the open one, for aircraft not in its traffic, or conflicting
with commands already received for the same aircraft and step raise ``Rejected`` (the node
counts them). Two kinds of late messages are part of the protocol and ignored without a word:
an answer to a re-sent step that came after the step was integrated, identical to what was
taken (``duplicates`` counts them), and answers to the final traffic (the state after the last
step, which hosts cannot tell from a step).
"""

from collections.abc import Sequence
import dataclasses

import numpy as np

from uam_common.validation import CONFLICT, FUTURE_STEP, Rejected, STALE_STEP, UNKNOWN_ID

LOCKSTEP, REALTIME = 'lockstep', 'realtime'
MODES = (LOCKSTEP, REALTIME)

ROLE_GUIDANCE, ROLE_AVOIDANCE, ROLE_RECORDER = 1, 2, 3   # uam_interfaces/Participant.ROLE_*
ROLE_NAMES = {0: 'other', ROLE_GUIDANCE: 'guidance', ROLE_AVOIDANCE: 'avoidance host',
              ROLE_RECORDER: 'recorder'}


@dataclasses.dataclass(frozen=True)
class Announcement:
    """One participant's latest announcement (the fields of uam_interfaces/Participant)."""

    node: str
    role: int
    incarnation: int
    ready: bool
    host_index: int = 0
    host_count: int = 0
    traffic_subscriptions: int = 0
    command_senders: tuple = ()


class Readiness:
    """Who must be ready before step 0, and who restarted since.

    Args:
        host_count: avoidance hosts expected (host_index 0..host_count-1); 0 = none awaited.
        expect_guidance: wait for guidance: an announced ready guidance node, or - for a
            guidance that does not announce itself - its first /uam/paths message
            (``paths_seen``).
        expect_recorder: wait for a ready recorder.
    """

    def __init__(self, host_count: int = 0, expect_guidance: bool = False,
                 expect_recorder: bool = False):
        self.host_count = int(host_count)
        self.expect_guidance = bool(expect_guidance)
        self.expect_recorder = bool(expect_recorder)
        self.by_node: dict[str, Announcement] = {}
        self.paths_seen = False
        self.restarts: dict[str, int] = {}     # role name -> restarts seen

    def announce(self, announcement: Announcement) -> bool:
        """Take an announcement; returns True when it is a new incarnation of a participant
        already known in that role (a restart: of the same node, or of the same host index).
        """
        previous = self.by_node.get(announcement.node)
        if previous is None and announcement.role == ROLE_AVOIDANCE:
            previous = next((a for a in self.by_node.values() if a.role == ROLE_AVOIDANCE
                             and a.host_index == announcement.host_index), None)
        if previous is None and announcement.role == ROLE_GUIDANCE:
            previous = next((a for a in self.by_node.values() if a.role == ROLE_GUIDANCE), None)
        restarted = previous is not None and previous.incarnation != announcement.incarnation
        if previous is not None and previous.node != announcement.node:
            del self.by_node[previous.node]
        self.by_node[announcement.node] = announcement
        if restarted:
            role = ROLE_NAMES.get(announcement.role, 'other')
            self.restarts[role] = self.restarts.get(role, 0) + 1
        return restarted

    def _ready(self, role: int) -> list[Announcement]:
        return [a for a in self.by_node.values() if a.role == role and a.ready]

    def missing(self) -> list[str]:
        """What is still awaited, in words (empty when every expected participant is ready)."""
        out = []
        if self.expect_guidance and not self._ready(ROLE_GUIDANCE) and not self.paths_seen:
            out.append('guidance (an announcement or its first paths)')
        if self.expect_recorder and not self._ready(ROLE_RECORDER):
            out.append('recorder')
        hosts = {a.host_index for a in self._ready(ROLE_AVOIDANCE)}
        out += [f'avoidance host {i}' for i in range(self.host_count) if i not in hosts]
        return out

    @property
    def traffic_subscriptions(self) -> int:
        """/uam/traffic subscriptions the ready participants hold."""
        return sum(a.traffic_subscriptions for a in self.by_node.values() if a.ready)

    @property
    def command_senders(self) -> int:
        """Command-sending nodes the ready avoidance hosts announced."""
        return sum(len(a.command_senders) for a in self._ready(ROLE_AVOIDANCE))

    def complete(self, traffic_subscription_count: int, command_publisher_count: int) -> bool:
        """Every expected participant ready, and our endpoints matched with theirs.

        Args:
            traffic_subscription_count: subscriptions our traffic publisher is matched with.
            command_publisher_count: publishers our commands subscription is matched with.
        """
        return (not self.missing()
                and traffic_subscription_count >= self.traffic_subscriptions
                and command_publisher_count >= self.command_senders)


@dataclasses.dataclass(frozen=True)
class Integrate:
    """Integrate the open step with these commands.

    Attributes:
        step: the step.
        ids: (M,) int64 commanded aircraft, in the traffic's order.
        velocities: (M, 3) their commands [m/s].
        excluded_count: aircraft the senders could not command (bad state).
        missing: (K,) int64 active aircraft without a command (deadline misses).
        latency_s: wall time from the traffic to the last command, when every command came.
    """

    step: int
    ids: np.ndarray
    velocities: np.ndarray
    excluded_count: int
    missing: np.ndarray
    latency_s: float | None


@dataclasses.dataclass(frozen=True)
class Resend:
    """Publish the open step's traffic again (its commands are late).

    Attributes:
        step: the step.
        attempt: 1 for the first re-send, 2 for the second, ...
        missing: (K,) int64 aircraft whose commands have not come.
    """

    step: int
    attempt: int
    missing: np.ndarray


Action = Integrate | Resend


class StepScheduler:
    """One open step at a time: collects its commands and says when to integrate.

    Args:
        mode: LOCKSTEP or REALTIME.
        command_deadline_s: lock-step: integrate without the missing aircraft after this long
            [s, wall].
        resend_period_s: lock-step: send the traffic again this often while commands are
            missing [s, wall]; 0 = never.
        step_period_s: real-time: wall seconds per step (dt / rate).
    """

    def __init__(self, mode: str, command_deadline_s: float = 10.0,
                 resend_period_s: float = 0.5, step_period_s: float = 1.0):
        if mode not in MODES:
            raise ValueError(f"mode: expected 'lockstep' or 'realtime', got {mode!r}")
        if not command_deadline_s > 0:
            raise ValueError(f'command_deadline_s must be > 0, got {command_deadline_s!r}')
        if not resend_period_s >= 0:
            raise ValueError(f'resend_period_s must be >= 0, got {resend_period_s!r}')
        if mode == REALTIME and not step_period_s > 0:
            raise ValueError(f'step_period_s must be > 0, got {step_period_s!r}')
        self.mode = mode
        self.command_deadline_s = float(command_deadline_s)
        self.resend_period_s = float(resend_period_s)
        self.step_period_s = float(step_period_s)
        self.step: int | None = None          # the open step
        self.last_closed: int | None = None
        self.ids = np.zeros(0, dtype=np.int64)
        self._position: dict[int, int] = {}   # aircraft id -> row in ids
        self._velocity: np.ndarray = np.zeros((0, 3))
        self._have = np.zeros(0, dtype=bool)
        self._excluded: set = set()
        self.opened_s = 0.0
        self._due_s: float | None = None      # real-time: end of the open step
        self._next_resend_s = 0.0
        self._attempt = 0
        self._latency_s: float | None = None
        self.resends = 0
        self.deadline_steps = 0
        self.duplicates = 0
        self.final_step: int | None = None
        self._closed: tuple = (None, {}, np.zeros((0, 3)), np.zeros(0, dtype=bool))

    @property
    def is_open(self) -> bool:
        return self.step is not None

    def open(self, step: int, ids: np.ndarray, now_s: float) -> list[Action]:
        """Step ``step``'s traffic (active aircraft ``ids``) went out at ``now_s``.

        Returns:
            Actions due at once (lock-step with no active aircraft: integrate).
        """
        if self.step is not None:
            raise RuntimeError(f'step {step} opened while step {self.step} is open')
        self.step = int(step)
        self.ids = np.asarray(ids, dtype=np.int64).reshape(-1).copy()
        self._position = {int(i): r for r, i in enumerate(self.ids.tolist())}
        self._velocity = np.zeros((len(self.ids), 3))
        self._have = np.zeros(len(self.ids), dtype=bool)
        self._excluded = set()
        self.opened_s = float(now_s)
        self._attempt = 0
        self._next_resend_s = now_s + self.resend_period_s
        self._latency_s = None
        if self.mode == REALTIME:
            self._due_s = (now_s if self._due_s is None else self._due_s) + self.step_period_s
        if self.mode == LOCKSTEP and len(self.ids) == 0:
            return [self._close()]
        return []

    def commands(self, step: int, ids: np.ndarray, velocities: np.ndarray,
                 excluded: np.ndarray, now_s: float) -> list[Action]:
        """Commands of one (checked) message arrived.

        Raises:
            Rejected: STALE_STEP / FUTURE_STEP (not the open step), UNKNOWN_ID (an aircraft
                not in the open step's traffic), CONFLICT (other values than already received
                for an aircraft of this step). Nothing of a rejected message is taken.
        """
        step = int(step)
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
        if step == self.final_step and self.step is None:
            return []
        if step == self._closed[0] and step != self.step:
            self._duplicate(step, ids, velocities)
            return []
        if self.step is None or step != self.step:
            reference = self.step if self.step is not None else self.last_closed
            if reference is None or step > reference:
                raise Rejected(FUTURE_STEP, f'commands for step {step}, the open step is '
                                            f'{self.step}')
            raise Rejected(STALE_STEP, f'commands for step {step}, the open step is {self.step}')
        rows = np.array([self._position.get(int(i), -1) for i in ids.tolist()], dtype=np.int64)
        if (rows < 0).any():
            raise Rejected(UNKNOWN_ID, f'commands for aircraft {ids[rows < 0][:5].tolist()} not '
                                       f'active in step {step}')
        again = self._have[rows]
        if again.any() and not np.array_equal(self._velocity[rows[again]], velocities[again]):
            raise Rejected(CONFLICT, f'other commands for aircraft {ids[again][:5].tolist()} '
                                     f'of step {step} than received before')
        self._velocity[rows] = velocities
        self._have[rows] = True
        self._excluded.update(int(i) for i in np.asarray(excluded, dtype=np.int64).tolist())
        if self._latency_s is None and self._have.all():
            self._latency_s = now_s - self.opened_s
            if self.mode == LOCKSTEP:
                return [self._close()]
        return []

    def _duplicate(self, step: int, ids: np.ndarray, velocities: np.ndarray) -> None:
        """A message for the step integrated last: fine only if it repeats what was taken."""
        _step, position, taken, have = self._closed
        rows = np.array([position.get(int(i), -1) for i in ids.tolist()], dtype=np.int64)
        if (rows < 0).any():
            raise Rejected(UNKNOWN_ID, f'commands for aircraft {ids[rows < 0][:5].tolist()} not '
                                       f'active in step {step}')
        if not have[rows].all():
            # Real time (or a lock-step deadline): the step was integrated without them.
            raise Rejected(STALE_STEP, f'commands for step {step} came after it was integrated '
                                       f'without them (aircraft {ids[~have[rows]][:5].tolist()})')
        if not np.array_equal(taken[rows], velocities):
            raise Rejected(CONFLICT, f'commands for step {step} (integrated) differ from those '
                                     'taken')
        self.duplicates += 1

    def finish(self, final_step: int) -> None:
        """The run is over; ``final_step`` is the final traffic's (answers to it are ignored)."""
        self.final_step = int(final_step)

    def tick(self, now_s: float) -> list[Action]:
        """The wall clock moved: resend, deadline (lock-step) or end of step (real-time)."""
        if self.step is None:
            return []
        if self.mode == REALTIME:
            if self._due_s is not None and now_s >= self._due_s:
                return [self._close()]
            return []
        if now_s - self.opened_s >= self.command_deadline_s:
            self.deadline_steps += 1
            return [self._close()]
        if self.resend_period_s > 0 and now_s >= self._next_resend_s:
            self._attempt += 1
            self.resends += 1
            self._next_resend_s = now_s + self.resend_period_s
            return [Resend(self.step, self._attempt, self.ids[~self._have])]
        return []

    def missing(self) -> np.ndarray:
        """Aircraft of the open step whose commands have not come."""
        return self.ids[~self._have]

    def _close(self) -> Integrate:
        assert self.step is not None
        have = self._have
        action = Integrate(step=self.step, ids=self.ids[have],
                           velocities=self._velocity[have], excluded_count=len(self._excluded),
                           missing=self.ids[~have], latency_s=self._latency_s)
        self.last_closed = self.step
        self._closed = (self.step, self._position, self._velocity, self._have)
        self.step = None
        return action


@dataclasses.dataclass(frozen=True)
class ClosureChange:
    """Close (``closed``) or open the regions of one scheduled closure at a step.

    Attributes:
        region_ids: the regions.
        closed: True to close them, False to open them.
        subcells: sub-cells of a partial closure (empty = the whole regions).
        again: the closure is unchanged and is sent again (for a restarted guidance).
    """

    region_ids: tuple
    closed: bool
    subcells: tuple
    again: bool


class ClosureSchedule:
    """The scenario's scheduled closures, applied at the step they start and end.

    Args:
        closures: ``scenario.Closure``-like objects (``start_s``, ``end_s``, ``region_ids``,
            ``subcells``): active for ``start_s <= t < end_s`` [s].
    """

    def __init__(self, closures: Sequence) -> None:
        self.closures = tuple(closures)
        self.applied = [False] * len(self.closures)
        self.reapply = False

    def resend_active(self) -> None:
        """Send every active closure again with the next changes (guidance restarted, or it did
        not answer in time).
        """
        self.reapply = True

    def changes(self, time_s: float) -> list[ClosureChange]:
        """What to send before the step at ``time_s`` [s]; marks it applied."""
        changes = []
        for index, closure in enumerate(self.closures):
            active = closure.start_s <= time_s < closure.end_s
            changed = active != self.applied[index]
            if not changed and not (active and self.reapply):
                continue
            self.applied[index] = active
            changes.append(ClosureChange(tuple(int(r) for r in closure.region_ids), active,
                                         tuple(closure.subcells or ()), not changed))
        self.reapply = False
        return changes


def is_due(step_index: int, period_s: float, dt_s: float) -> bool:
    """Whether something published every ``period_s`` [s] is due after ``step_index`` steps of
    ``dt_s`` [s] (at least every step).
    """
    steps = max(1, int(round(float(period_s) / dt_s)))
    return step_index % steps == 0


def run_summary(summary: dict, mode: str, deadline_misses: int,
                step_latencies_ms: Sequence[float], scheduler: StepScheduler,
                restarts: dict, rejection_rows: Sequence[tuple]) -> dict:
    """The simulator node's summary of a run: the simulation's ``summary`` plus the stepping's
    figures (latencies from the traffic to a step's last command [ms], re-sends, duplicates,
    steps closed at the deadline, participant restarts) and the rejected messages
    [(node, topic, reason, count)].
    """
    latencies = np.asarray(step_latencies_ms, dtype=np.float64)
    nan = float('nan')
    out = dict(summary)
    out.update({
        'mode': mode, 'deadline_misses': int(deadline_misses),
        'source': 'sim_node', 'steps_with_all_commands': int(len(latencies)),
        'step_latency_p50_ms': float(np.percentile(latencies, 50)) if len(latencies) else nan,
        'step_latency_p99_ms': float(np.percentile(latencies, 99)) if len(latencies) else nan,
        'step_latency_max_ms': float(latencies.max()) if len(latencies) else nan,
        'traffic_resends': int(scheduler.resends),
        'duplicate_commands': int(scheduler.duplicates),
        'steps_at_deadline': int(scheduler.deadline_steps),
        'participant_restarts': dict(restarts),
        'rejected_total': int(sum(r[3] for r in rejection_rows)),
        'rejected_messages': [{'node': n, 'topic': t, 'reason': r, 'count': int(c)}
                              for n, t, r, c in rejection_rows]})
    return out


def summary_lines(summary: dict) -> list[str]:
    """The summary as aligned text lines, one per figure, then one per rejection row."""
    lines = [f'{k:32s} {v:.6g}' if isinstance(v, float) else f'{k:32s} {v}'
             for k, v in summary.items() if k != 'rejected_messages']
    lines += [f"  rejected by {r['node']}: {r['topic']} {r['reason']} x{r['count']}"
              for r in summary.get('rejected_messages', ())]
    return lines
