"""From gaze samples to the allocation weight: ray caster, segmenter, attention, weight.

``AttentionPipeline`` is a Diagram with inputs ``gaze.sample`` (15, from the headset, the
simulated surgeon or a replay) and ``x_Th`` (3, the handle, where the AR drill is), and outputs
``w`` (1), ``alpha`` (1, filtered), ``alpha_raw`` (1), ``gaze`` (9, the cast sample) and
``classified`` (4, the segmented sample).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ortho_drake.builders.logs import add_loggers, read_logs
from ortho_drake.builders.simulation import simulate
from ortho_drake.config.scenario import Scenario
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.patient.geometry import task_geometry
from ortho_drake.systems.controller.attention import AttentionEstimator, FixationSegmenter
from ortho_drake.systems.controller.gaze_ray_caster import GazeRayCaster
from ortho_drake.systems.controller.weight import AllocationWeight
from ortho_drake.systems.participant.distraction import DistractionSchedule
from ortho_drake.systems.participant.surgeon_gaze import SurgeonGaze
from ortho_drake.systems.station.eye_tracker import EyeTracker
from ortho_drake.systems.station.gaze_replay import GazeReplaySource


class AttentionPipeline(Diagram):
    """Gaze ray caster -> fixation segmenter -> attention estimator (eq. 1) -> weight (eq. 2);
    the ports are listed in the module docstring."""

    def __init__(self, scenario: Scenario, scene: GazeScene):
        super().__init__()
        builder = DiagramBuilder()
        caster = builder.AddNamedSystem("gaze_ray_caster", GazeRayCaster(
            scene, scenario.segmenter.poll_rate))
        # A run paced at real time keeps the GMM's refit off the loop (attention.py).
        segmenter = builder.AddNamedSystem("fixation_segmenter", FixationSegmenter(
            scenario.segmenter, scenario.seed, background=scenario.hardware.any_real()))
        estimator = builder.AddNamedSystem("attention_estimator", AttentionEstimator(
            scenario.attention, scenario.segmenter))
        weight = builder.AddNamedSystem("allocation_weight", AllocationWeight(scenario.attention))
        builder.Connect(caster.GetOutputPort("gaze"), segmenter.GetInputPort("gaze"))
        builder.Connect(segmenter.GetOutputPort("classified"),
                        estimator.GetInputPort("classified"))
        builder.Connect(estimator.GetOutputPort("alpha"), weight.GetInputPort("alpha"))
        builder.ExportInput(caster.GetInputPort("sample"), "gaze.sample")
        builder.ExportInput(caster.GetInputPort("x_Th"), "x_Th")
        builder.ExportOutput(weight.GetOutputPort("w"), "w")
        builder.ExportOutput(estimator.GetOutputPort("alpha"), "alpha")
        builder.ExportOutput(estimator.GetOutputPort("alpha_raw"), "alpha_raw")
        builder.ExportOutput(caster.GetOutputPort("gaze"), "gaze")
        builder.ExportOutput(segmenter.GetOutputPort("classified"), "classified")
        builder.BuildInto(self)
        self.segmenter = segmenter

    def close(self) -> None:
        """Ends the fixation pipeline's process, if it has one (a run paced at real time)."""
        self.segmenter.close()


def run_gaze_only(scenario: Scenario, duration: float, log_period: float | None = None,
                  samples=None) -> dict[str, np.ndarray]:
    """Simulates gaze -> attention -> w alone (the handle held at home): the participant's eyes
    (with the scenario's distraction schedule, by time: with no drilling a depth onset never
    comes) seen through the simulated headset, or ``samples`` (N x 15) replayed instead.
    Returns the logs: ``truth`` (simulated only), ``sample``, ``gaze``, ``classified``,
    ``alpha``, ``alpha_raw``, ``w``, each with its own ``t_<name>``; gaze-rate logs hold one
    row per sample (deduplicated by timestamp)."""
    # At the poll period the log sees every classified sample, also those the segmenter's
    # filters release together (one per poll).
    period = log_period or 1.0 / scenario.segmenter.poll_rate
    builder = DiagramBuilder()
    scene = GazeScene(scenario.scene, task_geometry(scenario))
    pipeline = builder.AddNamedSystem("attention", AttentionPipeline(scenario, scene))
    home = builder.AddNamedSystem("handle_home", ConstantVectorSource(np.zeros(3)))
    builder.Connect(home.get_output_port(), pipeline.GetInputPort("x_Th"))
    ports = {}
    if samples is None:
        schedule = builder.AddNamedSystem("distraction", DistractionSchedule(scenario.protocol))
        zero_depth = builder.AddNamedSystem("no_drilling", ConstantVectorSource(np.zeros(1)))
        builder.Connect(zero_depth.get_output_port(), schedule.GetInputPort("depth"))
        eyes = builder.AddNamedSystem("surgeon_gaze", SurgeonGaze(scenario, scene))
        builder.Connect(schedule.GetOutputPort("distracted"), eyes.GetInputPort("distracted"))
        builder.Connect(home.get_output_port(), eyes.GetInputPort("x_Th"))
        headset = builder.AddNamedSystem("gaze", EyeTracker(scenario.eye_tracker, scenario.seed))
        builder.Connect(eyes.GetOutputPort("eye"), headset.GetInputPort("eye"))
        sample_port = headset.GetOutputPort("sample")
        ports["truth"] = eyes.GetOutputPort("truth")
    else:
        sample_port = builder.AddNamedSystem("gaze", GazeReplaySource(samples)).GetOutputPort(
            "sample")
    builder.Connect(sample_port, pipeline.GetInputPort("gaze.sample"))
    ports["sample"] = sample_port
    for name in ("gaze", "classified", "alpha", "alpha_raw", "w"):
        ports[name] = pipeline.GetOutputPort(name)
    loggers = add_loggers(builder, ports, period)
    simulator = simulate(builder.Build(), scenario, duration)
    logs = {}
    logged = read_logs(loggers, simulator.get_context())
    for name in ports:
        data, t = logged[name], logged["t"]
        if name in ("truth", "gaze", "classified", "sample"):
            _, first = np.unique(data[:, 0], return_index=True)
            keep = first[data[first, 0] >= 0.0]  # drop the placeholders (stamped < 0)
            data, t = data[keep], t[keep]
        logs[name], logs[f"t_{name}"] = data, t
    return logs
