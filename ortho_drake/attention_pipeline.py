"""From gaze samples to the allocation weight: ray caster, segmenter, attention, weight.

``AttentionPipeline`` is a Diagram with inputs ``gaze_sample`` (15, from the headset, the
simulated surgeon or a replay) and ``x_T`` (3, the handle, where the AR drill is), and outputs
``w`` (1), ``alpha`` (1, filtered), ``alpha_raw`` (1), ``gaze`` (9, the cast sample) and
``classified`` (4, the segmented sample).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ortho_drake.logs import add_loggers
from ortho_drake.scenario import Scenario
from ortho_drake.scene import GazeScene
from ortho_drake.systems.attention import AttentionEstimator, FixationSegmenter
from ortho_drake.systems.gaze import GazeRayCaster
from ortho_drake.systems.weight import AllocationWeight


class AttentionPipeline(Diagram):
    def __init__(self, scenario: Scenario, scene: GazeScene):
        super().__init__()
        builder = DiagramBuilder()
        caster = builder.AddNamedSystem("gaze_ray_caster", GazeRayCaster(scene))
        segmenter = builder.AddNamedSystem("fixation_segmenter", FixationSegmenter(
            scenario.segmenter, scenario.seed))
        estimator = builder.AddNamedSystem("attention_estimator", AttentionEstimator(
            scenario.attention, scenario.segmenter))
        weight = builder.AddNamedSystem("allocation_weight", AllocationWeight(scenario.attention))
        builder.Connect(caster.GetOutputPort("gaze"), segmenter.GetInputPort("gaze"))
        builder.Connect(segmenter.GetOutputPort("classified"),
                        estimator.GetInputPort("classified"))
        builder.Connect(estimator.GetOutputPort("alpha"), weight.GetInputPort("alpha"))
        builder.ExportInput(caster.GetInputPort("gaze_sample"), "gaze_sample")
        builder.ExportInput(caster.GetInputPort("x_T"), "x_T")
        builder.ExportOutput(weight.GetOutputPort("w"), "w")
        builder.ExportOutput(estimator.GetOutputPort("alpha"), "alpha")
        builder.ExportOutput(estimator.GetOutputPort("alpha_raw"), "alpha_raw")
        builder.ExportOutput(caster.GetOutputPort("gaze"), "gaze")
        builder.ExportOutput(segmenter.GetOutputPort("classified"), "classified")
        builder.BuildInto(self)


def run_gaze_only(scenario: Scenario, duration: float, log_period: float | None = None,
                  samples=None) -> dict[str, np.ndarray]:
    """Simulates gaze -> attention -> w alone (the handle held at home), with the scenario's
    distraction schedule (by time: with no drilling a depth onset never comes); replays
    ``samples`` (N x 15) instead of the simulated surgeon if given. Returns the logs:
    ``truth`` (simulated only), ``sample``, ``gaze``, ``classified``, ``alpha``, ``alpha_raw``,
    ``w``, each with its own ``t_<name>``; gaze-rate logs hold one row per sample
    (deduplicated by timestamp)."""
    from ortho_drake.systems.distraction import DistractionSchedule
    from ortho_drake.systems.gaze_replay import GazeReplaySource
    from ortho_drake.systems.surgeon_gaze import SurgeonGaze

    period = log_period or 0.5 / scenario.eye_tracker.rate
    builder = DiagramBuilder()
    scene = GazeScene(scenario)
    pipeline = builder.AddNamedSystem("attention", AttentionPipeline(scenario, scene))
    home = builder.AddNamedSystem("handle_home", ConstantVectorSource(np.zeros(3)))
    builder.Connect(home.get_output_port(), pipeline.GetInputPort("x_T"))
    ports = {}
    if samples is None:
        schedule = builder.AddNamedSystem("distraction", DistractionSchedule(scenario.protocol))
        zero_depth = builder.AddNamedSystem("no_drilling", ConstantVectorSource(np.zeros(1)))
        builder.Connect(zero_depth.get_output_port(), schedule.GetInputPort("depth"))
        source = builder.AddNamedSystem("surgeon_gaze", SurgeonGaze(scenario, scene))
        builder.Connect(schedule.GetOutputPort("distracted"), source.GetInputPort("distracted"))
        builder.Connect(home.get_output_port(), source.GetInputPort("x_T"))
        ports["truth"] = source.GetOutputPort("truth")
    else:
        source = builder.AddNamedSystem("gaze_replay", GazeReplaySource(samples))
    builder.Connect(source.GetOutputPort("gaze_sample"), pipeline.GetInputPort("gaze_sample"))
    ports["sample"] = source.GetOutputPort("gaze_sample")
    for name in ("gaze", "classified", "alpha", "alpha_raw", "w"):
        ports[name] = pipeline.GetOutputPort(name)
    sinks = add_loggers(builder, ports, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    logs = {}
    for name, sink in sinks.items():
        log = sink.FindLog(simulator.get_context())
        data, t = log.data().T, log.sample_times()
        if name in ("truth", "gaze", "classified", "sample"):
            _, first = np.unique(data[:, 0], return_index=True)
            keep = first[data[first, 0] >= 0.0]  # drop the -1 s placeholder
            data, t = data[keep], t[keep]
        logs[name], logs[f"t_{name}"] = data, t
    return logs
