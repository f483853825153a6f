"""Where a sweep's trials run: local processes by default, or an existing Dask cluster.

Work is a set of :class:`Job` s, each a picklable module-level function with its arguments;
a job may hand back follow-up jobs made from its result (train a map, then drive every
condition with it). Both backends are a ``concurrent.futures.Executor`` (Dask's through
``Client.get_executor``), so the same scheduling loop drives either, and since every job is
seeded by its arguments alone the results do not depend on where or in which order they ran.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import multiprocessing
from collections.abc import Callable, Hashable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

TrialProgress = Callable[[int, int], None]
"""Called with (trials done, trials in all) as jobs finish."""


class DaskUnavailable(RuntimeError):
    """``--dask`` was given but dask.distributed is not installed (the ``dask`` extra), or its
    scheduler cannot be reached."""


@dataclass(frozen=True)
class Job:
    """One unit of work: ``fn(*args)`` somewhere; ``trials`` it counts for on the progress."""

    key: Hashable
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    trials: int = 0
    then: Callable[[Any], list[Job]] | None = field(default=None, compare=False)
    """Follow-up jobs made (on the caller's side) from this job's result."""
    priority: float = 0.0
    """Which waiting job a free worker takes first (highest; ties in the order made): its
    estimated cost, so the longest start first and none is left running alone at the end,
    or more for a job that others wait on. It orders the work, never changes a result."""


def run_jobs(
    executor: Executor,
    jobs: list[Job],
    total_trials: int,
    progress: TrialProgress | None = None,
    *,
    slots: int | None = None,
) -> dict[Hashable, Any]:
    """Run ``jobs`` and their follow-ups on ``executor``: {job key: result}.

    With ``slots`` (the executor's workers) at most that many jobs are handed to it at a time,
    and each free slot takes the waiting job of highest ``priority``, follow-ups included;
    without, every job is handed over as soon as it exists, highest priority first. The first
    failing job's exception is raised as soon as it is seen (no further job is started).
    """
    results: dict[Hashable, Any] = {}
    pending: dict[Future, Job] = {}
    waiting: list[tuple[float, int, Job]] = []  # a heap: (-priority, order made, job)
    order = itertools.count()
    done_trials = 0

    def add(batch: list[Job]) -> None:
        for job in batch:
            heapq.heappush(waiting, (-job.priority, next(order), job))

    def start() -> None:
        while waiting and (slots is None or len(pending) < slots):
            job = heapq.heappop(waiting)[2]
            pending[executor.submit(job.fn, *job.args)] = job

    add(jobs)
    if progress:
        progress(0, total_trials)
    start()
    while pending:
        finished, _ = wait(list(pending), return_when=FIRST_COMPLETED)
        for future in finished:
            job = pending.pop(future)
            results[job.key] = future.result()
            done_trials += job.trials
            if job.then is not None:
                add(job.then(results[job.key]))
            if progress:
                progress(done_trials, total_trials)
        start()
    return results


class InlineExecutor(Executor):
    """Runs each job in this process as it is submitted: one worker needs no pool."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as e:
            future.set_exception(e)
        return future


@contextlib.contextmanager
def local_executor(workers: int) -> Iterator[Executor]:
    """``workers`` spawned processes, each with one OpenCV thread (the cores are shared
    already); one worker runs in this process."""
    if workers <= 1:
        yield InlineExecutor()
        return
    spawn = multiprocessing.get_context("spawn")  # no fork under OpenCV's threads
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=spawn, initializer=one_opencv_thread
    ) as pool:
        yield pool


DASK_CONNECT_TIMEOUT_S = 10.0
"""How long a scheduler that does not answer is retried before the sweep gives up."""


@contextlib.contextmanager
def dask_executor(address: Any, timeout_s: float | None = None) -> Iterator[Executor]:
    """The workers of the Dask scheduler at ``address`` (or a ``LocalCluster`` object)."""
    try:
        from distributed import Client
    except ImportError:
        raise DaskUnavailable(
            "--dask needs dask.distributed: pip install 'khepera-hil[dask]'"
        ) from None
    try:
        client = Client(address, timeout=timeout_s or DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as e:
        raise DaskUnavailable(f"cannot reach the Dask scheduler at {address}: {e}") from None
    with client:
        client.run(one_opencv_thread)
        yield client.get_executor()


def one_opencv_thread() -> None:
    """Worker processes already share the cores; OpenCV's own threads only contend."""
    import cv2

    cv2.setNumThreads(1)
