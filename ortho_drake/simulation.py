"""Simulating a built Diagram the way every run of the project does.

One function so that a trial, the haptic demo and the gaze-only run start alike: Drake's
Simulator configured by the scenario's ``SimulatorConfig`` (``ApplySimulatorConfig``), the
random elements sampled from the scenario's seed (``Diagram.SetRandomContext``), an optional
monitor, then ``AdvanceTo``.
"""

from __future__ import annotations

from collections.abc import Callable

from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, EventStatus

from ortho_drake.scenario import Scenario


def simulate(diagram: Diagram, scenario: Scenario, duration: float,
             monitor: Callable[[Context], EventStatus] | None = None) -> Simulator:
    """Simulates ``diagram`` from the scenario's seed until ``duration`` (s) or until
    ``monitor`` returns a termination; returns the Simulator (its context holds the logs)."""
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    if monitor is not None:
        simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    return simulator
