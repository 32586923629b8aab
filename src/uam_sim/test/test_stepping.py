"""The simulator node's stepping without ROS: start handshake, lock-step, re-sends, deadlines,
real-time pacing, what commands it refuses, the closure schedule, the publication cadence and the
run summary.
"""

import numpy as np
import pytest

from uam_common.validation import CONFLICT, FUTURE_STEP, Rejected, STALE_STEP, UNKNOWN_ID
from uam_guidance.manager import Closure
from uam_sim.stepping import (
    Announcement,
    ClosureSchedule,
    Integrate,
    is_due,
    LOCKSTEP,
    Readiness,
    REALTIME,
    Resend,
    ROLE_AVOIDANCE,
    ROLE_GUIDANCE,
    ROLE_RECORDER,
    run_summary,
    StepScheduler,
    summary_lines,
)


def host(index, ready=True, incarnation=1, senders=None):
    return Announcement(node=f'/avoidance_host_{index}', role=ROLE_AVOIDANCE,
                        incarnation=incarnation, ready=ready, host_index=index, host_count=2,
                        traffic_subscriptions=1,
                        command_senders=tuple(senders or [f'/uam/avoidance/h{index}']))


def test_readiness_waits_for_every_expected_participant_and_the_matching():
    readiness = Readiness(host_count=2, expect_guidance=True, expect_recorder=True)
    assert readiness.missing() == ['guidance (an announcement or its first paths)', 'recorder',
                                   'avoidance host 0', 'avoidance host 1']
    readiness.announce(host(0))
    readiness.announce(host(1, ready=False))
    readiness.announce(Announcement('/uam/guidance', ROLE_GUIDANCE, 7, True,
                                    traffic_subscriptions=1))
    readiness.announce(Announcement('/recorder', ROLE_RECORDER, 8, True,
                                    traffic_subscriptions=1))
    assert readiness.missing() == ['avoidance host 1']
    assert not readiness.complete(10, 10)
    readiness.announce(host(1))
    assert readiness.traffic_subscriptions == 4 and readiness.command_senders == 2
    assert not readiness.complete(3, 2)          # one traffic subscription not matched yet
    assert not readiness.complete(4, 1)          # one host's publisher not matched yet
    assert readiness.complete(4, 2)


def test_readiness_takes_a_guidance_that_does_not_announce_by_its_paths():
    readiness = Readiness(expect_guidance=True)
    assert readiness.missing()
    readiness.paths_seen = True
    assert readiness.complete(0, 0)


def test_readiness_tells_a_restart_from_a_repeated_announcement():
    readiness = Readiness(host_count=2)
    assert not readiness.announce(host(0))
    assert not readiness.announce(host(0))                       # same incarnation again
    assert readiness.announce(host(0, incarnation=2))            # a new process
    assert readiness.announce(Announcement('/other_name', ROLE_AVOIDANCE, 3, True, 0, 2))
    assert readiness.restarts == {'avoidance host': 2}
    assert list(readiness.by_node) == ['/other_name']


def lockstep(**kwargs):
    return StepScheduler(LOCKSTEP, command_deadline_s=5.0, resend_period_s=0.5, **kwargs)


def velocities(n, value=1.0):
    return np.full((n, 3), value)


def test_lockstep_integrates_when_every_command_is_in():
    scheduler = lockstep()
    assert scheduler.open(3, np.array([1, 2, 4]), now_s=10.0) == []
    assert scheduler.commands(3, np.array([4, 1]), velocities(2), np.array([4]), 10.1) == []
    [action] = scheduler.commands(3, np.array([2]), velocities(1, 2.0), np.array([]), 10.2)
    assert isinstance(action, Integrate)
    np.testing.assert_array_equal(action.ids, [1, 2, 4])          # the traffic's order
    np.testing.assert_array_equal(action.velocities[:, 0], [1.0, 2.0, 1.0])
    assert action.excluded_count == 1 and len(action.missing) == 0
    assert action.latency_s == pytest.approx(0.2)
    assert not scheduler.is_open


def test_lockstep_step_without_aircraft_is_integrated_at_once():
    [action] = lockstep().open(0, np.array([], dtype=int), 0.0)
    assert isinstance(action, Integrate) and len(action.ids) == 0


def test_lockstep_resends_until_the_deadline_then_integrates_without_the_missing():
    scheduler = lockstep()
    scheduler.open(8, np.array([1, 2]), now_s=0.0)
    scheduler.commands(8, np.array([1]), velocities(1), np.array([]), 0.1)
    assert scheduler.tick(0.4) == []
    [resend] = scheduler.tick(0.5)
    assert isinstance(resend, Resend) and resend.attempt == 1
    np.testing.assert_array_equal(resend.missing, [2])
    assert scheduler.tick(0.6) == []
    assert scheduler.tick(1.0)[0].attempt == 2
    [action] = scheduler.tick(5.0)
    assert isinstance(action, Integrate)
    np.testing.assert_array_equal(action.ids, [1])
    np.testing.assert_array_equal(action.missing, [2])
    assert action.latency_s is None
    assert scheduler.resends == 2 and scheduler.deadline_steps == 1


def test_commands_for_another_step_or_aircraft_or_with_other_values_are_refused():
    scheduler = lockstep()
    with pytest.raises(Rejected, match=FUTURE_STEP):
        scheduler.commands(0, np.array([1]), velocities(1), np.array([]), 0.0)  # nothing open
    scheduler.open(5, np.array([1, 2]), 0.0)
    with pytest.raises(Rejected, match=FUTURE_STEP):
        scheduler.commands(6, np.array([1]), velocities(1), np.array([]), 0.0)
    with pytest.raises(Rejected, match=STALE_STEP):
        scheduler.commands(4, np.array([1]), velocities(1), np.array([]), 0.0)
    with pytest.raises(Rejected, match=UNKNOWN_ID):
        scheduler.commands(5, np.array([1, 3]), velocities(2), np.array([]), 0.0)
    scheduler.commands(5, np.array([1]), velocities(1), np.array([]), 0.0)
    scheduler.commands(5, np.array([1]), velocities(1), np.array([]), 0.0)   # the same again
    with pytest.raises(Rejected, match=CONFLICT):
        scheduler.commands(5, np.array([1]), velocities(1, 3.0), np.array([]), 0.0)
    [action] = scheduler.commands(5, np.array([2]), velocities(1), np.array([]), 0.1)
    np.testing.assert_array_equal(action.velocities, velocities(2))     # the first values
    # a late answer to a re-send of step 5, identical: part of the protocol, ignored
    assert scheduler.commands(5, np.array([2]), velocities(1), np.array([]), 0.2) == []
    assert scheduler.duplicates == 1
    with pytest.raises(Rejected, match=CONFLICT):
        scheduler.commands(5, np.array([2]), velocities(1, 9.0), np.array([]), 0.2)
    with pytest.raises(Rejected, match=UNKNOWN_ID):
        scheduler.commands(5, np.array([7]), velocities(1), np.array([]), 0.2)
    scheduler.open(6, np.array([1]), 0.3)
    scheduler.commands(6, np.array([1]), velocities(1), np.array([]), 0.3)
    with pytest.raises(Rejected, match=STALE_STEP):
        scheduler.commands(5, np.array([2]), velocities(1), np.array([]), 0.4)
    scheduler.finish(7)                           # the final traffic: its answers are ignored
    assert scheduler.commands(7, np.array([1]), velocities(1), np.array([]), 0.5) == []


def test_realtime_paces_the_steps_by_the_wall_clock():
    scheduler = StepScheduler(REALTIME, step_period_s=0.5)
    scheduler.open(0, np.array([1, 2]), now_s=100.0)
    assert scheduler.commands(0, np.array([1, 2]), velocities(2), np.array([]), 100.1) == []
    assert scheduler.tick(100.4) == []
    [first] = scheduler.tick(100.5)
    assert len(first.ids) == 2 and first.latency_s == pytest.approx(0.1)
    scheduler.open(1, np.array([1, 2]), now_s=100.55)        # published a little late
    [second] = scheduler.tick(101.0)                           # still due at 100 + 2 x 0.5
    np.testing.assert_array_equal(second.missing, [1, 2])
    assert scheduler.resends == 0
    # Its commands after the end of the step are late, not a conflict with what was taken.
    with pytest.raises(Rejected, match=STALE_STEP) as late:
        scheduler.commands(1, np.array([1, 2]), velocities(2), np.array([]), 101.1)
    assert 'after it was integrated' in str(late.value)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match='mode'):
        StepScheduler('fast')
    with pytest.raises(ValueError, match='command_deadline_s'):
        StepScheduler(LOCKSTEP, command_deadline_s=0.0)
    with pytest.raises(ValueError, match='step_period_s'):
        StepScheduler(REALTIME, step_period_s=0.0)


def test_closures_are_sent_at_the_step_they_start_and_end_and_again_after_a_restart():
    schedule = ClosureSchedule([Closure(region_ids=(3, 4), start_s=10.0, end_s=20.0),
                                Closure(region_ids=(7,), start_s=15.0, end_s=40.0,
                                        subcells=(0, 2))])
    assert schedule.changes(0.0) == [] and not any(schedule.applied)
    (first,) = schedule.changes(10.0)
    assert (first.region_ids, first.closed, first.subcells, first.again) == ((3, 4), True, (),
                                                                             False)
    assert schedule.changes(11.0) == [] and any(schedule.applied)
    (second,) = schedule.changes(15.0)
    assert (second.region_ids, second.closed, second.subcells) == ((7,), True, (0, 2))
    schedule.resend_active()               # guidance restarted: both active ones, once
    again = schedule.changes(16.0)
    assert [(c.region_ids, c.closed, c.again) for c in again] == [((3, 4), True, True),
                                                                  ((7,), True, True)]
    assert schedule.changes(17.0) == []
    (lifted,) = schedule.changes(20.0)     # end_s is exclusive
    assert (lifted.region_ids, lifted.closed, lifted.again) == ((3, 4), False, False)
    schedule.resend_active()               # an opened closure is not sent again
    assert [c.region_ids for c in schedule.changes(21.0)] == [(7,)]
    (last,) = schedule.changes(40.0)
    assert not last.closed and not any(schedule.applied)


def test_a_closure_shorter_than_a_step_between_two_steps_is_never_sent():
    schedule = ClosureSchedule([Closure(region_ids=(1,), start_s=10.2, end_s=10.8)])
    assert schedule.changes(10.0) == [] and schedule.changes(11.0) == []


def test_publications_are_due_every_period_and_at_least_every_step():
    assert [k for k in range(7) if is_due(k, 3.0, 1.0)] == [0, 3, 6]
    assert all(is_due(k, 0.0, 1.0) for k in range(4))      # shorter than a step: every step
    assert [k for k in range(5) if is_due(k, 1.0, 0.5)] == [0, 2, 4]


def test_run_summary_adds_the_stepping_figures_and_the_rejections():
    scheduler = StepScheduler(LOCKSTEP, resend_period_s=0.5, command_deadline_s=2.0)
    scheduler.open(0, np.array([1, 2]), now_s=0.0)
    scheduler.tick(0.6)                                      # one re-send
    scheduler.commands(0, np.array([1, 2]), np.zeros((2, 3)), np.zeros(0), now_s=0.7)
    rows = [('/uam/sim', '/uam/commands', 'stale_step', 3),
            ('/uam/avoidance/h0', '/uam/traffic', 'bad_value', 1)]
    summary = run_summary({'flights': 2, 'average_travel_speed_mps': 10.0}, LOCKSTEP, 4,
                          [10.0, 20.0, 30.0], scheduler, {'/uam/guidance': 1}, rows)
    assert summary['flights'] == 2 and summary['mode'] == LOCKSTEP
    assert summary['deadline_misses'] == 4 and summary['traffic_resends'] == 1
    assert summary['steps_with_all_commands'] == 3
    assert summary['step_latency_p50_ms'] == 20.0 and summary['step_latency_max_ms'] == 30.0
    assert summary['participant_restarts'] == {'/uam/guidance': 1}
    assert summary['rejected_total'] == 4
    assert summary['rejected_messages'][1] == {'node': '/uam/avoidance/h0',
                                               'topic': '/uam/traffic', 'reason': 'bad_value',
                                               'count': 1}
    lines = summary_lines(summary)
    assert any(line.startswith('average_travel_speed_mps') and line.endswith(' 10')
               for line in lines)
    assert lines[-1] == '  rejected by /uam/avoidance/h0: /uam/traffic bad_value x1'
    empty = run_summary({}, LOCKSTEP, 0, [], scheduler, {}, [])
    assert np.isnan(empty['step_latency_p99_ms']) and empty['rejected_total'] == 0
