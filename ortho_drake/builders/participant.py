"""The simulated participant: the surgeon's hand on the handle, their eyes, and the distraction.

``make_participant(scenario)`` returns a Diagram (named ``participant``) that exists only in
simulation; on hardware a person stands where it stands. It senses the world through the
station's outputs (the handle it holds, and the drill depth the AR display shows it) and acts
on the station's simulation-only inputs.

Inputs: ``omega.x_Th`` (3, m) and ``omega.xdot_Th`` (3, m/s), the handle; ``truth.depth`` (1, m,
the drill depth the participant sees); ``f_push_Th`` (3, N, any further force on the handle: a
person at the browser, a test).
Outputs: ``participant.f_hand_Th`` (3, N, all force on the handle from outside: the hand plus
``f_push_Th``) and, unless the gaze is a replayed recording, ``participant.eye`` (12, the true
eye state the headset measures), both to the station; ``hand_push`` (1, N, the intent part of
the axial hand force), ``attending`` (1) and ``distracted`` (1) of the distraction schedule,
and ``gaze_truth`` (4: timestamp, class, target label, target is a surgery object).

With ``hand.present`` false nobody holds the handle (only ``f_push_Th`` acts on it). The
distraction follows the protocol (``DistractionSchedule``) or, in an interactive run, the
browser's buttons (``MeshcatDistraction``); the hand lets go and the eyes look away alike.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource

from ortho_drake.config.scenario import Scenario
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.patient.geometry import TaskGeometry, task_geometry
from ortho_drake.systems.participant.distraction import DistractionSchedule
from ortho_drake.systems.participant.surgeon_gaze import SurgeonGaze
from ortho_drake.systems.participant.surgeon_hand import SurgeonHand
from ortho_drake.visual.meshcat_controls import MeshcatDistraction


def make_participant(scenario: Scenario, geometry: TaskGeometry | None = None,
                     scene: GazeScene | None = None, meshcat: Meshcat | None = None,
                     eyes: bool | None = None) -> Diagram:
    """Builds the participant for ``scenario``; ``scene`` (what the eyes can look at) defaults
    to ``GazeScene(scenario.scene, geometry)``; with a ``meshcat`` the browser's buttons start
    and end the distraction. ``eyes`` (default: unless the scenario replays a recording) builds
    the eyes."""
    builder = DiagramBuilder()

    # The distraction: by the protocol, or by the browser.
    if meshcat is None:
        schedule = builder.AddNamedSystem("distraction", DistractionSchedule(scenario.protocol))
        builder.ExportInput(schedule.GetInputPort("depth"), "truth.depth")
    else:
        schedule = builder.AddNamedSystem("distraction", MeshcatDistraction(meshcat))
    builder.ExportOutput(schedule.GetOutputPort("attending"), "attending")
    builder.ExportOutput(schedule.GetOutputPort("distracted"), "distracted")

    # The hand, and any further push on the handle.
    external = builder.AddNamedSystem("external_force", Adder(2, 3))
    builder.ExportInput(external.get_input_port(1), "f_push_Th")
    builder.ExportOutput(external.get_output_port(), "participant.f_hand_Th")
    if scenario.hand.present:
        hand = builder.AddNamedSystem("surgeon_hand", SurgeonHand(
            scenario.hand, scenario.protocol.target_depth, scenario.seed,
            max(scenario.protocol.duration, scenario.demo.duration)))
        builder.ExportInput(hand.GetInputPort("x_Th"), "omega.x_Th")
        builder.ExportInput(hand.GetInputPort("xdot_Th"), "omega.xdot_Th")
        if meshcat is None:
            builder.ConnectInput("truth.depth", hand.GetInputPort("depth"))
        else:
            builder.ExportInput(hand.GetInputPort("depth"), "truth.depth")
        builder.Connect(schedule.GetOutputPort("attending"), hand.GetInputPort("attending"))
        builder.Connect(hand.GetOutputPort("f_ext_Th"), external.get_input_port(0))
        builder.ExportOutput(hand.GetOutputPort("push"), "hand_push")
    else:
        no_hand = builder.AddNamedSystem("no_hand", ConstantVectorSource(np.zeros(3)))
        builder.Connect(no_hand.get_output_port(), external.get_input_port(0))
        builder.ExportOutput(builder.AddNamedSystem("no_push", ConstantVectorSource(
            np.zeros(1))).get_output_port(), "hand_push")

    # The eyes (a replayed recording stands in for the headset instead).
    if not scenario.gaze_replay if eyes is None else eyes:
        geometry = geometry or task_geometry(scenario)
        eyes = builder.AddNamedSystem("surgeon_gaze", SurgeonGaze(
            scenario, scene or GazeScene(scenario.scene, geometry)))
        builder.Connect(schedule.GetOutputPort("distracted"), eyes.GetInputPort("distracted"))
        if scenario.hand.present:
            builder.ConnectInput("omega.x_Th", eyes.GetInputPort("x_Th"))
        else:
            builder.ExportInput(eyes.GetInputPort("x_Th"), "omega.x_Th")
        builder.ExportOutput(eyes.GetOutputPort("eye"), "participant.eye")
        builder.ExportOutput(eyes.GetOutputPort("truth"), "gaze_truth")

    diagram = builder.Build()
    diagram.set_name("participant")
    return diagram
