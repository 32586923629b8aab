"""Sweeps: every run's outcome in order, a failed run named without losing the others, on
each kind of executor; dask is not imported unless a scheduler is given.
"""

import concurrent.futures
import subprocess
import sys

from uam_sim import sweep


def square(x):
    if x == 3:
        raise ValueError('three is not allowed')
    return x * x


def tasks():
    return [sweep.Task(f'run{x}', square, x) for x in range(5)]


def check(outcomes):
    assert [o.name for o in outcomes] == [f'run{x}' for x in range(5)]
    assert [o.value for o in outcomes] == [0, 1, 4, None, 16]
    assert [o.ok for o in outcomes] == [True, True, True, False, True]
    assert outcomes[3].error == 'ValueError: three is not allowed'


def test_in_this_process_a_failed_run_does_not_stop_the_others():
    seen = []
    with sweep.executor(jobs=1) as pool:
        assert pool.executor is None
        check(sweep.map_runs(tasks(), pool, on_done=seen.append))
    assert [o.name for o in seen] == [f'run{x}' for x in range(5)]


def test_on_an_executor_every_outcome_is_reported_once():
    seen = []
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        check(sweep.map_runs(tasks(), pool, on_done=seen.append))
    assert sorted(o.name for o in seen) == [f'run{x}' for x in range(5)]


def test_local_processes_give_the_same_outcomes():
    with sweep.executor(jobs=2) as pool:
        assert pool.workers == 2
        check(sweep.map_runs(tasks(), pool))


def test_a_failure_while_handling_a_result_is_that_runs_error():
    def handle(outcome):
        if outcome.name == 'run1':
            raise OSError('disk full')

    outcomes = sweep.map_runs(tasks(), None, on_done=handle)
    assert outcomes[1].error == 'OSError: disk full' and outcomes[1].value is None
    assert outcomes[2].value == 4


def test_the_batch_command_does_not_import_dask_without_a_scheduler():
    script = ('import sys, uam_sim.batch, uam_sim.sweep\n'
              'print(any(m.split(".")[0] in ("dask", "distributed") for m in sys.modules))\n')
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == 'False'
