"""Periodic updates whose instants are bitwise the 1 ms systems' instants.

Drake puts a periodic event of period P and offset o at o + k P. The 1 kHz systems' ticks are
k × 0.001; an event every 33 ms (the 30 Hz headset) or offset by 2 ms (the attention estimator)
is on that grid in exact arithmetic but not always in floating point: 0.002 + 505 × 0.004 is
2.022 while 2022 × 0.001 is 2.0220000000000002. The Simulator then takes two steps a few ulps
apart, and which of the two runs first, so whether the 1 kHz systems see the update in the same
millisecond or the next, depends on the rounding. A tick of 2^n ms at offset 0 is exact
(k × 2^n × 0.001 rounds as (k 2^n) × 0.001 does: scaling by a power of two is exact), so the
update is declared as such a tick that acts only at its own instants. The attention estimator
(4 ms, offset 2 ms: a 2 ms tick) uses it; the eyes' 33 ms update does not, since a 1 ms tick
would rewrite their state every millisecond and so invalidate the headset's sample for the
250 Hz ray caster to recompute (1.5x the trial's time, measured).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pydrake.systems.framework import Context, DiscreteValues, LeafSystem


def grid_tick_ms(period_ms: int, offset_ms: int = 0) -> int:
    """The tick (ms) of an update every ``period_ms`` from ``offset_ms`` on: the largest power
    of two that divides both."""
    if period_ms < 1 or not 0 <= offset_ms < period_ms:
        raise ValueError(f"grid update: period {period_ms} ms and offset {offset_ms} ms must "
                         "be whole milliseconds with 0 <= offset < period")
    common = math.gcd(period_ms, offset_ms)
    return common & -common


def declare_grid_update(system: LeafSystem, period_ms: int, offset_ms: int,
                        update: Callable[[Context, DiscreteValues], None]) -> None:
    """Declares on ``system`` a discrete update that calls ``update`` at offset_ms + k period_ms
    milliseconds, at instants bitwise equal to the 1 ms systems' (module docstring)."""
    tick = grid_tick_ms(period_ms, offset_ms)
    if tick == period_ms:
        system.DeclarePeriodicDiscreteUpdateEvent(period_ms / 1000.0, 0.0, update)
        return

    def on_tick(context: Context, discrete_state: DiscreteValues) -> None:
        if round(context.get_time() * 1000.0) % period_ms == offset_ms:
            update(context, discrete_state)

    system.DeclarePeriodicDiscreteUpdateEvent(tick / 1000.0, 0.0, on_tick)
