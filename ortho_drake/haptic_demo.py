"""The haptic side of the loop on its own: omega.3, shared impedance controller, simulated hand.

``make_haptic_loop`` returns a Diagram with ``w``, ``f_sensor_T`` and the hand's cues on
exported input ports (the robot-side station later feeds them); ``run_haptic_demo`` wires a w
schedule, a stand-in drilling force and the distraction schedule to it, simulates, prints a
summary and writes the logged signals.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    MatrixGain,
    Multiplexer,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial

from ortho_drake.logs import add_loggers, read_logs
from ortho_drake.scenario import Scenario
from ortho_drake.systems.distraction import DistractionSchedule
from ortho_drake.systems.haptic_plant import HapticPlant
from ortho_drake.systems.shared_impedance import SharedImpedanceController
from ortho_drake.systems.surgeon_hand import SurgeonHand


def make_haptic_loop(scenario: Scenario) -> Diagram:
    """HapticPlant + SharedImpedanceController + SurgeonHand, closed.

    Exported inputs: ``w`` (1), ``f_sensor_T`` (3, N), ``attending`` (1), ``depth`` (1, m),
    ``f_push_T`` (3, N: any further force a person or a test puts on the handle).
    Exported outputs: ``x_T``, ``xdot_T``, ``theta``, ``f_cmd_T``, ``f_add_T``, ``f_hand_T``
    (all force on the handle from outside: the hand plus ``f_push_T``), ``hand_push``,
    ``force_saturated``, ``fault``. With ``hand.present`` false there is no simulated hand;
    ``attending`` and ``depth`` are then accepted and unused.
    """
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("haptic_plant", HapticPlant(scenario.device))
    ctrl = builder.AddNamedSystem("shared_impedance", SharedImpedanceController(
        scenario.haptic, z_stop=scenario.map.k_scale * scenario.protocol.target_depth))
    external = builder.AddNamedSystem("external_force", Adder(2, 3))
    for name in ("x_T", "xdot_T"):
        builder.Connect(plant.GetOutputPort(name), ctrl.GetInputPort(name))
    builder.Connect(ctrl.GetOutputPort("f_cmd_T"), plant.GetInputPort("f_cmd_T"))
    builder.Connect(external.get_output_port(), plant.GetInputPort("f_ext_T"))
    builder.ExportInput(ctrl.GetInputPort("w"), "w")
    builder.ExportInput(ctrl.GetInputPort("f_sensor_T"), "f_sensor_T")
    builder.ExportInput(external.get_input_port(1), "f_push_T")
    if scenario.hand.present:
        hand = builder.AddNamedSystem("surgeon_hand", SurgeonHand(
            scenario.hand, scenario.protocol.target_depth))
        for name in ("x_T", "xdot_T"):
            builder.Connect(plant.GetOutputPort(name), hand.GetInputPort(name))
        builder.Connect(hand.GetOutputPort("f_ext_T"), external.get_input_port(0))
        builder.ExportInput(hand.GetInputPort("attending"), "attending")
        builder.ExportInput(hand.GetInputPort("depth"), "depth")
        builder.ExportOutput(hand.GetOutputPort("push"), "hand_push")
    else:
        no_hand = builder.AddNamedSystem("no_hand", ConstantVectorSource(np.zeros(3)))
        builder.Connect(no_hand.get_output_port(), external.get_input_port(0))
        cues = builder.AddNamedSystem("unused_cues", Multiplexer([1, 1]))
        builder.ExportInput(cues.get_input_port(0), "attending")
        builder.ExportInput(cues.get_input_port(1), "depth")
        builder.ExportOutput(builder.AddNamedSystem("no_push", ConstantVectorSource(
            np.zeros(1))).get_output_port(), "hand_push")
    for name in ("x_T", "xdot_T", "theta", "force_saturated"):
        builder.ExportOutput(plant.GetOutputPort(name), name)
    for name in ("f_cmd_T", "f_add_T", "fault"):
        builder.ExportOutput(ctrl.GetOutputPort(name), name)
    builder.ExportOutput(external.get_output_port(), "f_hand_T")
    diagram = builder.Build()
    diagram.set_name("haptic_loop")
    return diagram


class StandInThrust(LeafSystem):
    """A stand-in for the drill-bone force until the robot side exists.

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
        self._x = self.DeclareVectorInputPort("x_T", 3)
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
    """The w breakpoints of the scenario's setting."""
    if scenario.setting == "robot":
        return [0.0], [1.0]
    if scenario.setting == "human":
        return [0.0], [0.0]
    if scenario.setting == "schedule":
        return list(scenario.demo.w_times), list(scenario.demo.w_values)
    raise ValueError(f"setting {scenario.setting!r} has no fixed w schedule (w comes from gaze)")


LOGGED = ("x_T", "xdot_T", "f_cmd_T", "f_add_T", "f_hand_T", "hand_push", "force_saturated",
          "fault")


@dataclass
class DemoRun:
    """A built demo: the Diagram, its loggers by signal name."""

    diagram: Diagram
    loggers: dict


def build_haptic_demo(scenario: Scenario) -> DemoRun:
    """The top-level demo Diagram: haptic loop + w schedule + stand-in thrust + cues + logs."""
    builder = DiagramBuilder()
    loop = builder.AddNamedSystem("haptic_loop", make_haptic_loop(scenario))
    w = piecewise_constant(builder, "w_schedule", *w_schedule(scenario))
    builder.Connect(w.get_output_port(), loop.GetInputPort("w"))
    no_push = builder.AddNamedSystem("no_push", ConstantVectorSource(np.zeros(3)))
    builder.Connect(no_push.get_output_port(), loop.GetInputPort("f_push_T"))
    thrust = builder.AddNamedSystem("stand_in_thrust", StandInThrust(scenario.demo.thrust))
    builder.Connect(loop.GetOutputPort("x_T"), thrust.GetInputPort("x_T"))
    builder.Connect(thrust.get_output_port(), loop.GetInputPort("f_sensor_T"))
    # The participant sees the drill depth: handle depth over the AR scale.
    depth = builder.AddNamedSystem("displayed_depth", MatrixGain(
        np.array([[0.0, 0.0, 1.0 / scenario.map.k_scale]])))
    builder.Connect(loop.GetOutputPort("x_T"), depth.get_input_port())
    builder.Connect(depth.get_output_port(), loop.GetInputPort("depth"))
    schedule = builder.AddNamedSystem("distraction", DistractionSchedule(scenario.protocol))
    builder.Connect(depth.get_output_port(), schedule.GetInputPort("depth"))
    builder.Connect(schedule.GetOutputPort("attending"), loop.GetInputPort("attending"))
    ports = {name: loop.GetOutputPort(name) for name in LOGGED}
    ports.update(w=w.get_output_port(), f_sensor_T=thrust.get_output_port())
    loggers = add_loggers(builder, ports, scenario.log_period)
    diagram = builder.Build()
    diagram.set_name("haptic_demo")
    return DemoRun(diagram, loggers)


def simulate(run: DemoRun, scenario: Scenario, duration: float) -> dict[str, np.ndarray]:
    """Simulates a built run from the scenario's seed; returns the logs as arrays by name."""
    simulator = Simulator(run.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    run.diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    return read_logs(run.loggers, context)


def summarize(logs: dict[str, np.ndarray], scenario: Scenario) -> dict[str, float]:
    """Headline figures of a haptic run (handle travel, speed, forces)."""
    t, z = logs["t"], logs["x_T"][:, 2]
    dt = np.diff(t, prepend=t[0])
    f_hand = np.linalg.norm(logs["f_hand_T"], axis=1)
    return {
        "duration_s": float(t[-1]),
        "handle_travel_m": float(z[-1] - z[0]),
        "drill_depth_m": float(z[-1] / scenario.map.k_scale),
        "mean_handle_speed_mps": float((z[-1] - z[0]) / max(t[-1] - t[0], 1e-12)),
        "max_lateral_m": float(np.max(np.linalg.norm(logs["x_T"][:, :2], axis=1))),
        "hand_impulse_Ns": float(np.sum(f_hand * dt)),
        "peak_command_N": float(np.max(np.linalg.norm(logs["f_cmd_T"], axis=1))),
        "saturated_fraction": float(np.mean(logs["force_saturated"])),
    }


def run_haptic_demo(scenario: Scenario, out_dir: Path | None = None) -> dict[str, float]:
    """Builds, simulates ``scenario.demo.duration`` s, writes ``haptic_demo.npz``; returns the
    summary."""
    run = build_haptic_demo(scenario)
    logs = simulate(run, scenario, scenario.demo.duration)
    summary = summarize(logs, scenario)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        np.savez(out_dir / "haptic_demo.npz", **logs)
    return summary
