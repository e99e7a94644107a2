"""Where trials run: in this process, on a Dask ``LocalCluster`` sized to the machine, or on
any running Dask scheduler (``dask scheduler`` + ``dask worker``, or a SLURM/PBS cluster from
``dask-jobqueue``).

Each job is one task; every trial is deterministic from its own scenario and seed, so where and
in which order tasks run changes nothing but the order in which their results arrive. Dask's
nanny starts each worker process with one BLAS/OpenMP thread (its default
``distributed.nanny.pre-spawn-environ``), which is what trials want: their linear algebra is on
3x3 to 6x6 matrices, and idle BLAS threads spinning took the other worker's core (on 2 cores, 2
workers ran 1.37x one worker with them and 1.69x without). If a worker dies, the scheduler runs
its task again on another (up to ``distributed.scheduler.allowed-failures`` times).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
from collections.abc import Callable, Iterable, Iterator

import dask

# How long to try reaching a named scheduler before saying it cannot be reached, s.
CONNECT_TIMEOUT = 10.0
# How long an interrupted LocalCluster has to shut down, s (its workers are already killed).
CLOSE_TIMEOUT = 3.0


class SchedulerError(RuntimeError):
    """The Dask scheduler named by ``--scheduler`` (or DASK_SCHEDULER_ADDRESS) cannot be
    reached; the message says which address and why."""


# The comm schemes of distributed's schedulers (distributed.comm: tcp, tls, inproc, ucx, ws,
# wss); an address without one is tcp.
SCHEDULER_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def scheduler_address(scheduler: str | None) -> str | None:
    """The scheduler to use: ``scheduler`` if given, else Dask's ``scheduler-address`` setting
    (the environment's ``DASK_SCHEDULER_ADDRESS``), else None (a LocalCluster). SchedulerError,
    naming where the address came from, if its scheme is not a scheduler's."""
    address = scheduler or dask.config.get("scheduler-address", None) or None
    if address is not None and "://" in address:
        scheme = address.split("://", 1)[0]
        if scheme not in SCHEDULER_SCHEMES:
            hint = (" (that is the dashboard's web page; the scheduler listens on tcp://, by "
                    "default port 8786)" if scheme in ("http", "https") else "")
            raise SchedulerError(f"{_source(scheduler)} {address!r}: not a Dask scheduler "
                                 f"address: the scheme must be one of "
                                 f"{[s + '://' for s in SCHEDULER_SCHEMES]}{hint}")
    return address


def _source(scheduler: str | None) -> str:
    """Where the scheduler's address came from, as a user would name it."""
    return "--scheduler" if scheduler else "DASK_SCHEDULER_ADDRESS"


def run_tasks(function: Callable, jobs: Iterable, workers: int | None = None,
              scheduler: str | None = None, timeout: float | None = None) -> Iterator:
    """Yields ``function(job)`` for every job as each finishes.

    On the scheduler at ``scheduler`` (see :func:`scheduler_address`) if there is one; else in
    this process for ``workers`` = 1 or a single job; else on a LocalCluster of ``workers``
    processes (default: one per core) with one thread each. ``function`` must be importable by
    the workers (a module-level function of an installed package). Closing the generator (or an
    exception in the caller's loop) cancels what is still queued and shuts a LocalCluster
    down."""
    jobs = list(jobs)
    if not jobs:  # nothing to run (a resumed batch that is complete): no cluster to reach
        return
    address = scheduler_address(scheduler)
    if workers is None:
        workers = os.cpu_count() or 1
    if address is None and (workers == 1 or len(jobs) <= 1):
        for job in jobs:
            yield function(job)
        return

    # distributed (and its tornado loop) only when the trials run on a cluster
    from distributed import Client, LocalCluster, as_completed

    if address is None:
        # Without the statistical profiler: it samples the task thread's stack every 10 ms
        # under the GIL, for a dashboard a local run does not show.
        # The worker processes ignore Ctrl-C (a disposition a child keeps across exec, and
        # Python keeps an ignored SIGINT ignored): the terminal sends it to the whole process
        # group, and each worker would print its own KeyboardInterrupt. This process takes it
        # and shuts the cluster down.
        with dask.config.set({"distributed.worker.profile.enabled": False}), _sigint_ignored():
            cluster = LocalCluster(n_workers=min(workers, len(jobs)), threads_per_worker=1,
                                   processes=True, dashboard_address="127.0.0.1:0")
        client = Client(cluster)
    else:
        cluster = None
        try:
            client = Client(address, timeout=timeout or CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as e:
            raise SchedulerError(f"{_source(scheduler)} {address!r}: cannot connect to a Dask "
                                 f"scheduler there ({e})") from None
    interrupted = False
    try:
        # pure=False: every job is its own task even if two are equal (the caller keys them).
        futures = [client.submit(function, job, pure=False) for job in jobs]
        for future in as_completed(futures):
            yield future.result()
            future.release()
    except (KeyboardInterrupt, GeneratorExit):
        interrupted = True
        raise
    finally:
        if interrupted and cluster is not None:
            _kill_workers(cluster)
        # Stopped midway: what distributed then reports (tasks cancelled, a close that times
        # out) is the shutdown the user asked for, not news.
        with _quiet(interrupted):
            client.close()
            if cluster is not None:
                cluster.close(timeout=CLOSE_TIMEOUT if interrupted else None)

@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in this process (and so in the processes it starts) while inside."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _kill_workers(cluster) -> None:
    """Ends a LocalCluster's worker processes at once (their trials are lost anyway): a
    graceful close would cancel each running task in its worker, which logs a warning per task
    and waits up to its timeout for the trial's current Drake step. The nannies are told first
    not to start new ones."""
    for nanny in list(cluster.workers.values()):
        pid = getattr(nanny, "pid", None)
        if pid:
            nanny.close_gracefully()
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@contextlib.contextmanager
def _quiet(on: bool) -> Iterator[None]:
    """If ``on``: distributed's log silenced, and a close that times out is not an error."""
    logger = logging.getLogger("distributed")
    level = logger.level
    if on:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    except TimeoutError:
        if not on:
            raise
    finally:
        logger.setLevel(level)
