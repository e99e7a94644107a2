"""Simulating a built Diagram the way every run of the project does.

One function so that a trial, the haptic demo and the gaze-only run start alike: Drake's
Simulator configured by the scenario's ``SimulatorConfig`` (``ApplySimulatorConfig``), any
Drake random element sampled from the scenario's seed (``Diagram.SetRandomContext``; the
project's own noise is drawn from the seed when the Diagram is built, ``framework/noise.py``),
then ``AdvanceTo``. With real devices (``hardware``) the run is paced at real time, its thread
under SCHED_FIFO when ``hardware.realtime_priority`` asks for it
(``framework/realtime_scheduling.py``), and a ``realtime`` dict, if given, receives how well it
kept up: ``realtime_rate`` (simulated over
wall time), ``overruns`` (chunks that took more than 1.5 times their simulated time of wall
time), the run's lag behind the wall clock at the end of each chunk (10 ms):
``lag_p50_s``, ``lag_p99_s`` and ``max_lag_s``, ``overrun_times`` (s, the simulated time at
the end of each chunk that overran: when to look in the logs) with ``overrun_lags_s`` (the lag
then), ``run_start_unix`` (the wall clock when the run started, s since the epoch: a chunk
ended at ``run_start_unix`` + its time + its lag, to line up with what else the machine
recorded), and ``cpu_load``, the CPU time of the run's
process (all its threads) over the run's wall time: the share of a core the loop takes, the
figure the lags depend on (a chunk late by half is a chunk whose work grew by half) and far
steadier than they are from one run to the next on a shared machine.

A run that must watch itself (a trial ends when its hole is finished; a browser's Stop button)
gives a ``check``: the run advances in chunks of ``check_every`` s and calls it after each, in
place of a Python monitor called at every simulator step. A run that reports ``progress``
advances in chunks too and reports every ``progress_every`` s. Every state is discrete and the
chunk ends lie on the 1 ms event grid (computed as whole multiples of it, as Drake computes the
event times), so the chunks change no simulated value (tests/test_cli.py checks it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram

from ortho_drake.config.scenario import Scenario
from ortho_drake.framework.ports import GRID
from ortho_drake.framework.realtime_scheduling import realtime_priority


def simulate(diagram: Diagram, scenario: Scenario, duration: float,
             check: Callable[[Context], bool] | None = None,
             progress: Callable[[float], None] | None = None,
             check_every: float = 0.01, progress_every: float = 1.0,
             realtime: dict | None = None,
             before_start: Callable[[], None] | None = None) -> Simulator:
    """Simulates ``diagram`` from the scenario's seed until ``duration`` (s; ``math.inf``: until
    interrupted), or until ``check(context)`` (called every ``check_every`` s) returns True,
    calling ``progress(t)`` every ``progress_every`` s and at the end if given, and
    ``before_start()`` right before the Simulator initializes; returns the Simulator (its
    context holds the logs)."""
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    priority = 0
    if scenario.hardware.any_real():
        simulator.set_target_realtime_rate(1.0)  # real devices: the loop runs at their time
        priority = scenario.hardware.realtime_priority
    with realtime_priority(priority):  # the run's thread, for the run (0: as it is)
        context = simulator.get_mutable_context()
        diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
        if before_start is not None:  # last thing before the run's clock starts
            before_start()
        simulator.Initialize()
        if scenario.hardware.any_real():
            # Pace from here: the time Initialize took is not owed to the devices (the Simulator
            # would catch it up in a burst of commands).
            simulator.ResetStatistics()
        if check is None and progress is None and realtime is None:
            simulator.AdvanceTo(duration)
            return simulator
        chunk = check_every if check is not None or realtime is not None else progress_every
        ticks = max(round(chunk / GRID), 1)
        report = max(round(progress_every / GRID), 1)
        end = math.inf if math.isinf(duration) else round(duration / GRID)
        k, overrun_times, lags = 0, [], []  # overruns: (time, lag)
        start_unix = time.time()
        wall0 = last = time.perf_counter()
        cpu0 = time.process_time()
        while k < end:
            k = min(k + ticks, end)
            t_before = context.get_time()
            simulator.AdvanceTo(duration if k == end else k * GRID)
            now = time.perf_counter()
            lags.append((now - wall0) - context.get_time())
            if (now - last) > 1.5 * (context.get_time() - t_before):
                overrun_times.append((context.get_time(), lags[-1]))
            last = now
            if progress is not None and (k % report == 0 or k == end):
                progress(context.get_time())
            if check is not None and check(context):
                break
        if realtime is not None:
            lags = np.array(lags or [0.0])
            wall = max(time.perf_counter() - wall0, 1e-9)
            realtime.update(realtime_rate=context.get_time() / wall,
                            overruns=float(len(overrun_times)),
                            overrun_times=np.array([t for t, _ in overrun_times]),
                            overrun_lags_s=np.array([lag for _, lag in overrun_times]),
                            run_start_unix=start_unix,
                            lag_p50_s=float(np.percentile(lags, 50)),
                            lag_p99_s=float(np.percentile(lags, 99)), max_lag_s=float(lags.max()),
                            cpu_load=(time.process_time() - cpu0) / wall)
        return simulator
