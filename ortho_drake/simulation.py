"""Simulating a built Diagram the way every run of the project does.

One function so that a trial, the haptic demo and the gaze-only run start alike: Drake's
Simulator configured by the scenario's ``SimulatorConfig`` (``ApplySimulatorConfig``), any
Drake random element sampled from the scenario's seed (``Diagram.SetRandomContext``; the
project's own noise is drawn from the seed when the Diagram is built, ``systems/noise.py``),
an optional monitor, then ``AdvanceTo``. With ``progress`` the run advances in
``interval``-second chunks and reports the simulated time after each (every state is discrete
and the chunk ends are on the 1 ms grid, so the chunks change no simulated value;
tests/test_cli.py checks it).
"""

from __future__ import annotations

from collections.abc import Callable

from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorStatus
from pydrake.systems.framework import Context, Diagram, EventStatus

from ortho_drake.scenario import Scenario


def simulate(diagram: Diagram, scenario: Scenario, duration: float,
             monitor: Callable[[Context], EventStatus] | None = None,
             progress: Callable[[float], None] | None = None,
             interval: float = 1.0) -> Simulator:
    """Simulates ``diagram`` from the scenario's seed until ``duration`` (s) or until
    ``monitor`` returns a termination, calling ``progress(t)`` every ``interval`` s of
    simulated time if given; returns the Simulator (its context holds the logs)."""
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    if monitor is not None:
        simulator.set_monitor(monitor)
    simulator.Initialize()
    if progress is None:
        simulator.AdvanceTo(duration)
        return simulator
    t = 0.0
    while t < duration:
        t = min(t + interval, duration)
        status = simulator.AdvanceTo(t)
        progress(simulator.get_context().get_time())
        if status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
            break
    return simulator
