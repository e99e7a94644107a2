"""What a run paced at real time reports about keeping up (builders/simulation.py): the count of
overrunning chunks and when each ended, and when the run started on the wall clock."""

import time

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ortho_drake.builders.simulation import simulate
from ortho_drake.config.scenario import load_scenario

REAL = "{hardware: {ur5: !LcmUr5Driver {}, ft: !NetFtDriver {}}}"


def test_a_slow_chunk_is_reported_as_an_overrun_at_its_time():
    builder = DiagramBuilder()
    builder.AddSystem(ConstantVectorSource([1.0]))
    diagram = builder.Build()

    def check(context) -> bool:
        # The chunk ending at 0.05 s is held up three times its length: an overrun whatever
        # else the machine does.
        if abs(context.get_time() - 0.05) < 1e-9:
            time.sleep(0.03)
        return False

    report = {}
    before = time.time()
    simulate(diagram, load_scenario(scenario_text=REAL), 0.1, check=check, realtime=report)
    times = report["overrun_times"]
    # The check runs after its chunk: the slow one is the chunk after 0.05 s.
    assert 0.06 in np.round(times, 6)
    assert report["overruns"] == len(times) == len(report["overrun_lags_s"])
    # It ended late, later than the run's chunks did on the whole: 30 ms held up, less the
    # chunk's own 10 ms and the step the Simulator takes after it paces (this Diagram has no
    # events, so a chunk is one step).
    lag = report["overrun_lags_s"][list(np.round(times, 6)).index(0.06)]
    assert 0.005 < lag < 0.2 and lag > report["lag_p50_s"] + 0.005
    # Every time is a chunk's end (10 ms apart on the 1 ms grid) within the run.
    assert np.allclose(np.round(times / 0.01), times / 0.01) and np.all(times <= 0.1 + 1e-9)
    assert before <= report["run_start_unix"] <= time.time()
    assert report["realtime_rate"] == pytest.approx(1.0, abs=0.5)


def test_the_benchmark_counts_steal_only_in_the_window_around_an_overrun():
    """benchmarks/hardware_realtime.py puts an overrun down to the hypervisor when steal was
    counted from WINDOW[0] before the chunk ended to WINDOW[1] after."""
    from benchmarks.hardware_realtime import WINDOW, steal_in_windows

    t = np.arange(0.0, 10.0, 0.01)
    samples = np.column_stack([t, np.where(t >= 5.0 - 1e-9, 3.0, 0.0)])  # 3 jiffies at 5 s
    ends = np.array([5.0 - WINDOW[1] + 0.005, 5.0 + WINDOW[0] - 0.01,  # the step inside
                     5.0 - WINDOW[1] - 0.015, 5.0 + WINDOW[0] + 0.015])  # just outside
    assert steal_in_windows(samples, ends).tolist() == [3.0, 3.0, 0.0, 0.0]
