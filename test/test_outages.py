"""What a recording says about an outage: the steps open during it, the steps a recorder
outage left out of the bag (also when the run ended before the restarted recorder heard any).
"""

import numpy as np

from uam_tools.outages import _recorder_gap, _window, Heard


def heard(steps, step_period_ns=100, recorder_extra_ns=()):
    """A recording whose traffic step k went out at k * step_period_ns, for the given steps."""
    traffic = {int(k): int(k) * step_period_ns for k in steps}
    times = sorted(list(traffic.values()) + list(recorder_extra_ns))
    return Heard(traffic, {'recorder': np.array(times, dtype=np.int64)},
                 max(times) if times else 0)


def test_a_gap_in_the_middle_is_found_without_the_final_step():
    h = heard(list(range(0, 10)) + list(range(15, 21)))
    gap = _recorder_gap(h, died_ns=950, restarted_ns=1000)
    assert (gap['first_step'], gap['last_step'], gap['missed_steps']) == (10, 14, 5)


def test_steps_lost_at_the_end_of_the_run_count_when_the_final_step_is_known():
    # The restarted recorder heard only non-traffic messages: traffic stops at step 9, the
    # simulator went on to step 40.
    h = heard(range(10), recorder_extra_ns=(5000,))
    assert h.unrecorded() == []
    assert h.unrecorded(final_step=40) == list(range(10, 41))
    gap = _recorder_gap(h, died_ns=950, restarted_ns=1000, final_step=40)
    assert (gap['first_step'], gap['last_step'], gap['missed_steps']) == (10, 40, 31)
    # Without the final step the trailing loss is invisible: the reason the launcher passes it.
    assert _recorder_gap(h, died_ns=950, restarted_ns=1000)['missed_steps'] == 0


def test_a_second_gap_after_the_first_is_not_this_outage():
    h = heard([0, 1, 2, 5, 6, 8, 9])
    gap = _recorder_gap(h, died_ns=250, restarted_ns=300, final_step=9)
    assert (gap['first_step'], gap['missed_steps']) == (3, 2)


def test_open_steps_of_a_window():
    h = heard(range(6))
    # Step k is open from its traffic (k * 100) until step k+1's; the last is the final state.
    assert h.open_steps(150, 330) == [1, 2, 3]
    # The window lasts until the process is next heard: here at 400 ns, with step 4's traffic.
    window = _window(h, 'recorder', 150, 330)
    assert (window['first_step'], window['last_step'], window['steps']) == (1, 4, 4)
