"""Grid updates (ortho_drake/framework/grid_event.py): their instants are the 1 ms systems'
instants to the bit, so the Simulator takes one step per millisecond."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from ortho_drake.framework.grid_event import declare_grid_update, grid_tick_ms


class _Clock(LeafSystem):
    """Records the times of its updates: every 1 ms, or through ``declare_grid_update``."""

    def __init__(self, period_ms: int, offset_ms: int, grid: bool):
        super().__init__()
        self.times = []
        self.DeclareDiscreteState(1)
        if grid:
            declare_grid_update(self, period_ms, offset_ms, self._update)
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(period_ms / 1000.0, offset_ms / 1000.0,
                                                    self._update)

    def _update(self, context, discrete_state):
        self.times.append(context.get_time())


def _run(period_ms: int, offset_ms: int, grid: bool, seconds: float = 3.0):
    builder = DiagramBuilder()
    plant_clock = builder.AddSystem(_Clock(1, 0, grid=False))
    clock = builder.AddSystem(_Clock(period_ms, offset_ms, grid))
    simulator = Simulator(builder.Build())
    steps = []
    simulator.set_monitor(lambda context: steps.append(context.get_time())
                          or EventStatus.Succeeded())
    simulator.AdvanceTo(seconds)
    return np.array(steps), np.array(plant_clock.times), np.array(clock.times)


@pytest.mark.parametrize("period_ms, offset_ms", [(4, 2), (33, 0), (12, 6), (8, 0)])
def test_grid_updates_fall_on_the_1ms_ticks_to_the_bit(period_ms, offset_ms):
    steps, ticks, times = _run(period_ms, offset_ms, grid=True)
    # The monitor at the start, then one step a millisecond: none a few ulps off a tick.
    assert len(steps) == 1 + 3000
    assert set(times) <= set(ticks)
    expected = [k for k in range(3000) if k % period_ms == offset_ms]
    np.testing.assert_array_equal(np.round(times * 1000.0), expected)


def test_plain_offset_events_are_off_the_ticks_by_ulps():
    """Why the grid update exists: Drake's instant o + k P for P = 4 ms, o = 2 ms is not
    always bitwise the 1 ms system's tick of the same millisecond, and each such instant costs
    an extra step."""
    steps, ticks, times = _run(4, 2, grid=False)
    assert len(steps) > 1 + 3000 and not set(times) <= set(ticks)


def test_grid_tick_is_the_largest_common_power_of_two():
    assert [grid_tick_ms(*a) for a in ((4, 2), (33, 0), (12, 4), (8, 0), (1, 0))] == \
        [2, 1, 4, 8, 1]
    for bad in ((0, 0), (4, 4), (4, -1)):
        with pytest.raises(ValueError, match=f"period {bad[0]} ms and offset {bad[1]} ms"):
            grid_tick_ms(*bad)
