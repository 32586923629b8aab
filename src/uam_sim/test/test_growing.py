"""GrowingArrays: rows appended together, views of the filled part, capacity doubling."""

import numpy as np
import pytest

from uam_sim.growing import GrowingArrays


def test_appends_keep_every_row_in_order_along_each_arrays_axis():
    store = GrowingArrays()
    store.add('ids', np.arange(3))
    store.add('xyz', np.zeros((3, 3)))
    store.add('by_model', np.ones((2, 3)), axis=1)
    expected_ids = list(range(3))
    for start in range(3, 500, 7):
        rows = np.arange(start, start + 7)
        views = store.append(ids=rows, xyz=np.repeat(rows[:, None], 3, axis=1).astype(float),
                             by_model=np.vstack([rows, -rows]).astype(float))
        expected_ids += rows.tolist()
        assert views['ids'].tolist() == expected_ids
    assert store.length == len(expected_ids)
    np.testing.assert_array_equal(store.view('xyz')[3:, 0], expected_ids[3:])
    np.testing.assert_array_equal(store.view('by_model')[1, 3:], -np.array(expected_ids[3:]))
    assert store.view('by_model').shape == (2, len(expected_ids))


def test_capacity_doubles_so_buffers_are_replaced_only_log_n_times():
    store = GrowingArrays()
    store.add('ids', np.zeros(0, dtype=np.int64))
    replaced = 0
    buffer = None
    for k in range(10_000):
        store.append(ids=np.array([k]))
        current = store.view('ids').base
        if current is not buffer:
            replaced += 1
            buffer = current
    assert store.capacity('ids') >= 10_000
    assert replaced <= 10, replaced      # 64, 128, ..., 16 384: 9 buffers


def test_views_write_through_to_the_store():
    store = GrowingArrays()
    view = store.add('speeds', np.zeros(4))
    view[2] = 7.0
    assert store.view('speeds')[2] == 7.0


def test_mismatched_rows_and_names_are_refused():
    store = GrowingArrays()
    store.add('a', np.zeros(3))
    with pytest.raises(ValueError, match='rows along axis'):
        store.add('b', np.zeros(4))
    store.add('b', np.zeros(3))
    with pytest.raises(ValueError, match='exactly'):
        store.append(a=np.zeros(1))
    with pytest.raises(ValueError, match='row counts differ'):
        store.append(a=np.zeros(1), b=np.zeros(2))
    assert store.length == 3
