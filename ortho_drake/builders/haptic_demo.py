"""The haptic side on its own: the omega.3 model, the shared impedance law, the participant, and
a stand-in drilling force instead of the robot and the bone.

``build_haptic_demo`` wires the station's omega.3 model (``HapticPlant``), the controller's law
(``SharedImpedanceController``), the simulated participant (``make_participant``, without
eyes: w follows the scenario's fixed setting) and ``StandInThrust``; ``run_haptic_demo``
simulates it, writes the logged signals and returns a summary. Nothing in the library imports
this module: it is a small user of the core, for trying the impedance law by itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from ortho_drake.analysis.metrics import hand_impulse
from ortho_drake.builders.logs import Loggers, add_loggers, read_logs, write_npz
from ortho_drake.builders.participant import make_participant
from ortho_drake.builders.simulation import simulate
from ortho_drake.builders.w_source import piecewise_constant, uses_attention, w_schedule
from ortho_drake.config.scenario import Scenario, ScenarioError
from ortho_drake.systems.controller.shared_impedance import SharedImpedanceController
from ortho_drake.systems.station.haptic_plant import HapticPlant


class StandInThrust(LeafSystem):
    """A stand-in for the drill-bone force when there is no robot.

    A stand-in drill z_d follows the handle through a first-order lag of ``lag`` s (the robot's
    servo lag between handle and drill). The cutting front is the deepest z_d past the entry
    point (z = 0) reached so far and v_cut its rate of advance. The output is
    ``f_sensor_T`` = (0, 0, -thrust * clip(v_cut / 1 mm/s, 0, 1)): a constant resistance to
    cutting, faded to zero at rest (a regularised Coulomb law); no thrust while the drill backs
    off or moves inside the hole already cut.
    """

    def __init__(self, thrust: float, period: float = 0.001, lag: float = 0.05):
        super().__init__()
        self.thrust = thrust
        self.period = period
        self._x = self.DeclareVectorInputPort("x_Th", 3)
        self._state = self.DeclareDiscreteState(3)  # z_d, z_front, v_cut
        self._alpha = min(period / lag, 1.0)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("f_sensor_T", 3, self._calc, {self.xd_ticket()})

    def _update(self, context, discrete_state):
        z_d, z_front, _ = context.get_discrete_state(self._state).value()
        z_d += self._alpha * (self._x.Eval(context)[2] - z_d)
        advance = max(z_d - z_front, 0.0)
        discrete_state.set_value(self._state, [z_d, z_front + advance, advance / self.period])

    def _calc(self, context, output):
        v_cut = context.get_discrete_state(self._state).value()[2]
        output.SetFromVector([0.0, 0.0, -self.thrust * float(np.clip(v_cut / 1e-3, 0.0, 1.0))])


LOGGED = {"x_Th": ("omega", "x_Th"), "xdot_Th": ("omega", "xdot_Th"),
          "force_saturated": ("omega", "force_saturated"),
          "f_cmd_Th": ("controller", "f_cmd_Th"), "f_add_Th": ("controller", "f_add_Th"),
          "fault": ("controller", "fault"), "f_hand_Th": ("participant", "participant.f_hand_Th"),
          "hand_push": ("participant", "hand_push"), "attending": ("participant", "attending"),
          "f_sensor_T": ("thrust", "f_sensor_T")}


@dataclass
class DemoRun:
    """A built demo: the Diagram and its loggers."""

    diagram: Diagram
    loggers: Loggers


def build_haptic_demo(scenario: Scenario) -> DemoRun:
    """The demo Diagram: device + law + participant + w schedule + stand-in thrust + logs."""
    if uses_attention(scenario):
        raise ScenarioError("setting = 'shared': the haptic demo has no gaze; use robot, "
                            "human or schedule")
    builder = DiagramBuilder()
    # No eyes: w follows a fixed schedule here.
    participant = builder.AddNamedSystem("participant", make_participant(scenario, eyes=False))
    parts = {"participant": participant,
             "omega": builder.AddNamedSystem("omega", HapticPlant(scenario.device)),
             "controller": builder.AddNamedSystem("controller", SharedImpedanceController(
                 scenario.haptic, z_stop=scenario.map.k_scale * scenario.protocol.target_depth)),
             "w": piecewise_constant(builder, "w", *w_schedule(scenario)),
             "thrust": builder.AddNamedSystem("thrust", StandInThrust(scenario.demo.thrust))}
    omega, ctrl, thrust = parts["omega"], parts["controller"], parts["thrust"]
    for name in ("x_Th", "xdot_Th"):
        builder.Connect(omega.GetOutputPort(name), ctrl.GetInputPort(name))
        builder.Connect(omega.GetOutputPort(name), participant.GetInputPort(f"omega.{name}"))
    builder.Connect(ctrl.GetOutputPort("f_cmd_Th"), omega.GetInputPort("f_cmd_Th"))
    builder.Connect(participant.GetOutputPort("participant.f_hand_Th"),
                    omega.GetInputPort("f_ext_Th"))
    builder.Connect(parts["w"].get_output_port(), ctrl.GetInputPort("w"))
    builder.Connect(omega.GetOutputPort("x_Th"), thrust.GetInputPort("x_Th"))
    builder.Connect(thrust.get_output_port(), ctrl.GetInputPort("f_sensor_T"))
    # The participant sees the drill depth: handle depth over the AR scale.
    depth = builder.AddNamedSystem("displayed_depth", MatrixGain(
        np.array([[0.0, 0.0, 1.0 / scenario.map.k_scale]])))
    builder.Connect(omega.GetOutputPort("x_Th"), depth.get_input_port())
    builder.Connect(depth.get_output_port(), participant.GetInputPort("truth.depth"))
    no_push = builder.AddNamedSystem("no_push", ConstantVectorSource(np.zeros(3)))
    builder.Connect(no_push.get_output_port(), participant.GetInputPort("f_push_Th"))
    ports = {name: parts[part].GetOutputPort(port) for name, (part, port) in LOGGED.items()}
    ports["w"] = parts["w"].get_output_port()
    loggers = add_loggers(builder, ports, scenario.log_period)
    diagram = builder.Build()
    diagram.set_name("haptic_demo")
    return DemoRun(diagram, loggers)


def summarize(logs: dict[str, np.ndarray], scenario: Scenario) -> dict[str, float]:
    """Headline figures of a haptic run (handle travel, speed, forces)."""
    t, z = logs["t"], logs["x_Th"][:, 2]
    return {
        "duration_s": float(t[-1]),
        "handle_travel_m": float(z[-1] - z[0]),
        "drill_depth_m": float(z[-1] / scenario.map.k_scale),
        "mean_handle_speed_mps": float((z[-1] - z[0]) / max(t[-1] - t[0], 1e-12)),
        "max_lateral_m": float(np.max(np.linalg.norm(logs["x_Th"][:, :2], axis=1))),
        "impulse_Ns": hand_impulse(t, logs["f_hand_Th"]),
        "peak_command_N": float(np.max(np.linalg.norm(logs["f_cmd_Th"], axis=1))),
        "saturated_fraction": float(np.mean(logs["force_saturated"])),
    }


def simulate_demo(run: DemoRun, scenario: Scenario, duration: float) -> dict[str, np.ndarray]:
    """Simulates a built demo from the scenario's seed; returns the logs as arrays by name."""
    simulator = simulate(run.diagram, scenario, duration)
    return read_logs(run.loggers, simulator.get_context())


def run_haptic_demo(scenario: Scenario, out_dir: Path | None = None) -> dict[str, float]:
    """Builds, simulates ``scenario.demo.duration`` s, writes ``haptic_demo.npz``; returns the
    summary."""
    logs = simulate_demo(build_haptic_demo(scenario), scenario, scenario.demo.duration)
    if out_dir is not None:
        write_npz(Path(out_dir) / "haptic_demo.npz", logs)
    return summarize(logs, scenario)
