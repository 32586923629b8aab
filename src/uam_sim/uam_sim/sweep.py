"""Sweeps: many independent runs mapped over an executor, the one place ``uam batch`` and
``uam reproduce`` run them.

Three executors, the same runs and results on each (a run depends only on its definition):

- none: one after another in this process (``--jobs 1``);
- a local process pool (``--jobs N``, the default of both commands);
- a Dask distributed cluster (``--scheduler tcp://HOST:PORT`` of a running ``dask scheduler``,
  or of a dask-jobqueue ``SLURMCluster`` / ``PBSCluster``, whose workers are batch jobs).

Workers only compute: each run returns its result to this process, which writes the files, so
the workers of a cluster need the workspace (``source scripts/env.sh``) but not this
process's working directory or file system. Dask is imported only when a scheduler is given,
so the commands start as fast without it.

    with sweep.executor(jobs=2, scheduler=None) as pool:
        outcomes = sweep.map_runs([sweep.Task(name, fn, arg), ...], pool, on_done=print)
"""

from collections.abc import Callable, Iterator, Sequence
import concurrent.futures
import contextlib
from dataclasses import dataclass
import multiprocessing
from typing import Any


@dataclass(frozen=True)
class Task:
    """One run: ``fn(arg)`` on a worker. ``fn`` must be a module-level function (it is pickled
    by reference, so the worker imports its module).
    """

    name: str                      # shown in the progress and in the run's error
    fn: Callable[[Any], Any]
    arg: Any


@dataclass
class Outcome:
    """What one run gave: its value, or the error that stopped it (then value is None)."""

    name: str
    value: Any = None
    error: str = ''                # 'ExceptionType: message', '' when the run succeeded

    @property
    def ok(self) -> bool:
        return not self.error


@dataclass
class Pool:
    """An open executor: ``executor`` None runs in this process; ``workers`` is how many runs
    go at once (for estimates); ``where`` says what it is, for the log.
    """

    executor: concurrent.futures.Executor | None
    workers: int
    where: str


def _error(error: BaseException) -> str:
    return f'{type(error).__name__}: {error}'


@contextlib.contextmanager
def executor(jobs: int = 1, scheduler: str | None = None) -> Iterator[Pool]:
    """Open the executor of a sweep; closed (local workers stopped, cluster disconnected, the
    cluster itself left running) on exit.

    Args:
        jobs: local worker processes (1 = in this process); ignored with ``scheduler``.
        scheduler: address of a Dask scheduler (``tcp://host:port``); None = local. How long
            to wait for it is Dask's ``distributed.comm.timeouts.connect`` (30 s; environment
            DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT).

    Raises:
        OSError: the scheduler cannot be reached.
    """
    if scheduler:
        from distributed import Client  # only here: dask takes seconds to import
        client = Client(scheduler, set_as_default=False)
        try:
            workers = sum(client.nthreads().values())
            # pure=False: every task runs, even two with equal arguments (no deduplication).
            yield Pool(client.get_executor(pure=False), max(1, workers),
                       f'Dask scheduler {scheduler} ({workers} worker threads)')
        finally:
            client.close()
        return
    if jobs <= 1:
        yield Pool(None, 1, 'this process')
        return
    # spawn: workers start clean (no forked ROS or numba state), as on a cluster.
    with concurrent.futures.ProcessPoolExecutor(
            jobs, mp_context=multiprocessing.get_context('spawn')) as pool:
        yield Pool(pool, jobs, f'{jobs} local processes')


def map_runs(tasks: Sequence[Task], pool: Pool | concurrent.futures.Executor | None = None,
             on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Run every task on the executor; a failed run is reported with its name and does not
    stop the others.

    Args:
        tasks: the runs, submitted in this order (put the longest first).
        pool: a Pool of ``executor()``, a concurrent.futures executor, or None (this process).
        on_done: called in this process with each outcome as its run finishes (completion
            order), e.g. to write its files and print progress. An exception it raises is
            the run's error.

    Returns:
        The outcomes in the order of ``tasks``.
    """
    ex = pool.executor if isinstance(pool, Pool) else pool
    outcomes: list[Outcome | None] = [None] * len(tasks)

    def finish(index: int, outcome: Outcome) -> None:
        if on_done is not None:
            try:
                on_done(outcome)
            except Exception as error:   # e.g. writing the run's files failed
                outcome = Outcome(outcome.name, error=_error(error))
        outcomes[index] = outcome

    if ex is None:
        for index, task in enumerate(tasks):
            try:
                outcome = Outcome(task.name, task.fn(task.arg))
            except Exception as error:
                outcome = Outcome(task.name, error=_error(error))
            finish(index, outcome)
    else:
        futures = {}
        for index, task in enumerate(tasks):
            try:
                futures[ex.submit(task.fn, task.arg)] = index
            except Exception as error:   # e.g. an argument that cannot be pickled
                finish(index, Outcome(task.name, error=_error(error)))
        pending = set(futures)
        while pending:
            # wait, not as_completed: a handled future is dropped here, so its result (a
            # run's time series) is freed at once, not at the end of a long sweep.
            done, pending = concurrent.futures.wait(
                pending, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                index = futures.pop(future)
                try:
                    outcome = Outcome(tasks[index].name, future.result())
                except Exception as error:     # raised by the run, or its worker died
                    outcome = Outcome(tasks[index].name, error=_error(error))
                finish(index, outcome)
            del done
    return [o for o in outcomes if o is not None]
