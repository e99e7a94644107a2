"""Trials in parallel worker processes: each worker builds its own Diagram, and every trial is
deterministic from its own scenario and seed, so the order in which they finish changes
nothing but the order of the results."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed

from threadpoolctl import threadpool_limits


def one_blas_thread() -> None:
    """A trial's linear algebra is on 3x3 to 6x6 matrices, which BLAS threads never speed up;
    their spinning takes the cores the other workers need (on 2 cores, 2 workers ran 1.37x one
    worker with them and 1.69x without)."""
    threadpool_limits(1)


def run_parallel(function: Callable, jobs: Iterable, workers: int,
                 done: Callable[[], None] | None = None) -> list:
    """``function(job)`` for every job, in this process with one worker (or one job), else in
    ``workers`` spawned processes; ``done()`` is called as each finishes. Returns the results
    in the order they finished."""
    jobs = list(jobs)
    results = []
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            results.append(function(job))
            if done is not None:
                done()
        return results
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context,
                             initializer=one_blas_thread) as ex:
        for future in as_completed([ex.submit(function, job) for job in jobs]):
            results.append(future.result())
            if done is not None:
                done()
    return results
