"""The one place that decides where the allocation weight w comes from.

Settings (``Scenario.setting``): ``robot`` (w = 1), ``human`` (w = 0), ``schedule`` (w held
piecewise constant on the ``demo.w_times`` / ``demo.w_values`` breakpoints) and ``shared`` (w
from the surgeon's attention: ``AttentionPipeline``, eqs. 1-2). In an interactive run the
browser chooses: its "setting: ..." buttons (``MeshcatSetting``) switch among robot, human,
shared and, for the ``schedule`` setting, the schedule, starting from the scenario's setting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ortho_drake.builders.attention_pipeline import AttentionPipeline
from ortho_drake.config.scenario import Scenario
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.visual.meshcat_controls import MeshcatSetting


def uses_attention(scenario: Scenario) -> bool:
    """Whether the scenario's setting takes w from the gaze."""
    return scenario.setting == "shared"


def piecewise_constant(builder: DiagramBuilder, name: str, times, values) -> TrajectorySource:
    """A TrajectorySource holding values[i] from times[i] on (the last value forever)."""
    # ZeroOrderHold holds sample i on [t_i, t_i+1) and ignores the last sample, so repeat the
    # last value one second on: from then on the trajectory holds it.
    t = np.asarray(times, dtype=float)
    v = np.atleast_2d(np.asarray(values, dtype=float))
    t = np.r_[t, t[-1] + 1.0]
    v = np.hstack([v, v[:, -1:]])
    return builder.AddNamedSystem(name, TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, v)))


def w_schedule(scenario: Scenario) -> tuple[list[float], list[float]]:
    """The w breakpoints of a fixed setting (robot, human or schedule)."""
    if scenario.setting == "robot":
        return [0.0], [1.0]
    if scenario.setting == "human":
        return [0.0], [0.0]
    if scenario.setting == "schedule":
        return list(scenario.demo.w_times), list(scenario.demo.w_values)
    raise ValueError(f"setting {scenario.setting!r} has no fixed w schedule (w comes from gaze)")


@dataclass
class WSource:
    """What ``add_w_source`` built: the ``w`` port, the attention pipeline (or None), the
    ``setting`` port of the browser's choice (or None) and the names it chooses among."""

    w: OutputPort
    pipeline: AttentionPipeline | None
    setting: OutputPort | None
    names: tuple[str, ...]


def add_w_source(builder: DiagramBuilder, scenario: Scenario, scene: GazeScene | None,
                 meshcat: Meshcat | None = None) -> WSource:
    """Adds w's source for the scenario's setting; ``scene`` (needed for ``shared`` and for
    interactive runs) builds the attention pipeline, whose ``gaze.sample`` and ``x_Th`` inputs
    the caller connects; with a ``meshcat`` the browser chooses the setting."""
    pipeline = None
    if scene is not None:
        pipeline = builder.AddNamedSystem("attention", AttentionPipeline(scenario, scene))
    elif uses_attention(scenario) or meshcat is not None:
        raise ValueError(f"add_w_source: setting {scenario.setting!r} (or an interactive run) "
                         "needs the gaze scene for attention")
    if meshcat is None:
        if uses_attention(scenario):
            return WSource(pipeline.GetOutputPort("w"), pipeline, None, ("shared",))
        w = piecewise_constant(builder, "w_source", *w_schedule(scenario))
        return WSource(w.get_output_port(), pipeline, None, (scenario.setting,))

    sources = {"robot": builder.AddNamedSystem("w_robot", ConstantVectorSource([1.0])),
               "human": builder.AddNamedSystem("w_human", ConstantVectorSource([0.0]))}
    ports = {name: system.get_output_port() for name, system in sources.items()}
    ports["shared"] = pipeline.GetOutputPort("w")
    if scenario.setting == "schedule":
        ports["schedule"] = piecewise_constant(builder, "w_schedule",
                                               *w_schedule(scenario)).get_output_port()
    selector = builder.AddNamedSystem("setting", MeshcatSetting(meshcat, list(ports),
                                                                scenario.setting))
    for name, port in ports.items():
        builder.Connect(port, selector.GetInputPort(f"w_{name}"))
    return WSource(selector.GetOutputPort("w"), pipeline, selector.GetOutputPort("setting"),
                   tuple(ports))
