"""One drilling trial: the participant, the station and the controller, connected by port name.

``build_trial(scenario)`` builds the three Diagrams (ortho_drake/builders/participant.py,
station.py, controller.py) on one ``TaskGeometry`` and one gaze scene, connects every input to the
output of the same name (controller <-> station device ports, participant <-> station
simulation-only ports), logs the signals in ``LOGGED`` and, with a Meshcat, draws the scene;
with the HoloLens 2's ``ar_overlay`` on, the headset draws it too (hardware/hl2ss_rus.py).
A built trial's ``close()`` ends its drivers' client threads and removes the overlay.
``simulate_trial`` runs it until the hole is finished (plus ``SETTLE`` s) or
``protocol.duration``; ``run_trial`` does both and returns the logs and their summary
(``metrics.trial_summary``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder

from ortho_drake.analysis.metrics import trial_summary
from ortho_drake.builders.controller import Controller, make_controller
from ortho_drake.builders.faults import add_faults, faulted_ports, world_scenario
from ortho_drake.builders.logs import Loggers, add_loggers, read_logs, write_npz
from ortho_drake.builders.participant import make_participant
from ortho_drake.builders.simulation import simulate
from ortho_drake.builders.station import Station, make_station
from ortho_drake.builders.w_source import piecewise_constant
from ortho_drake.config.scenario import (
    HardwareConfig,
    Hl2ssGazeDriver,
    Scenario,
    ScenarioError,
    is_simulated,
)
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.hardware.hl2ss_rus import ArOverlay, RusLink, overlay_scene
from ortho_drake.patient.geometry import task_geometry
from ortho_drake.visual.meshcat_controls import PERIOD, MeshcatPush, MeshcatReset
from ortho_drake.visual.visualization import add_meshcat

SETTLE = 2.0  # s simulated after the hole is finished

# Logged ports of each part. A log is named for its port without the stage or device that
# makes it (``omega.x_Th`` -> ``x_Th``), except the words that say nothing without it
# (``ur5.status`` -> ``ur5_status``, ``safety.mode`` -> ``safety_mode``).
LOGGED = {
    "station": ("omega.x_Th", "omega.xdot_Th", "omega.force_saturated", "ur5.q_measured",
                "ur5.v_measured", "ur5.status", "ft.wrench_S", "ft.saturated", "ft.status",
                "gaze.status",
                "truth.thrust", "truth.depth",
                "truth.front", "truth.layer", "truth.lateral_offset", "truth.p_tip_T"),
    "controller": ("omega.f_cmd_Th", "ur5.v_cmd", "impedance.f_add_Th", "impedance.fault",
                   "servo.velocity_limited", "servo.fault", "map.p_WD_des",
                   "estimate.depth_measured", "estimate.f_sensor_T", "safety.w",
                   "attention.alpha", "attention.alpha_raw", "attention.gaze",
                   "attention.classified", "meshcat.setting", "safety.mode",
                   "safety.reasons", "safety.d_limit"),
    "participant": ("participant.f_hand_Th", "hand_push", "attending", "gaze_truth"),
}
QUALIFIED = ("status", "saturated", "fault", "mode", "reasons")


def log_name(port: str) -> str:
    """The name of ``port``'s log (see ``LOGGED``)."""
    stage, _, name = port.rpartition(".")
    return f"{stage}_{name}" if stage and name in QUALIFIED else name


# Logged only when the controller uses attention (a shared or interactive run).
ATTENTION_LOGS = ("alpha", "alpha_raw", "gaze", "classified", "gaze_truth")


@dataclass
class Trial:
    """A built trial: its Diagram, the three parts inside it, and the loggers."""

    diagram: Diagram
    station: Station
    controller: Controller
    participant: Diagram
    loggers: Loggers | None = None
    overlay: RusLink | None = None  # the headset's AR overlay, when the scenario draws one

    def subsystem(self, name: str) -> Diagram:
        """The ``station``, ``controller`` or ``participant`` Diagram inside the trial."""
        return self.diagram.GetSubsystemByName(name)

    def close(self) -> None:
        """Ends the drivers' client threads and the fixation pipeline's process; the AR
        overlay removes what it drew."""
        if self.overlay is not None:
            self.overlay.close()
        self.station.close()
        controller = self.subsystem("controller")
        if controller.HasSubsystemNamed("attention"):
            controller.GetSubsystemByName("attention").close()


def connect_by_name(builder: DiagramBuilder, source: Diagram, sink: Diagram,
                    skip: tuple[str, ...] = ()) -> list[str]:
    """Connects every input of ``sink`` (but those in ``skip``) that ``source`` has an output
    of the same name for; returns the names connected."""
    connected = []
    for i in range(sink.num_input_ports()):
        name = sink.get_input_port(i).get_name()
        if source.HasOutputPort(name) and name not in skip:
            builder.Connect(source.GetOutputPort(name), sink.get_input_port(i))
            connected.append(name)
    return connected


def reset_pulse(scenario: Scenario) -> float:
    """How long (s) a scheduled reset holds ``operator.reset`` at 1: 10 ms, or two of the
    supervisor's periods if longer, so that a supervisor tick falls inside it whatever the
    reset's time."""
    return max(0.01, 2.0 * scenario.safety.period)


def build_trial(scenario: Scenario, push: tuple[list[float], list] | None = None,
                meshcat: Meshcat | None = None, interactive: bool = False,
                log: bool = True, resets: list[float] | None = None) -> Trial:
    """The trial Diagram. ``push`` = (times, forces): piecewise-constant extra force on the
    handle (N, task frame), none by default; ``resets``: times (s) at which an operator resets
    the safety supervisor (a pulse of ``reset_pulse(scenario)`` each, so more than that apart);
    ``log`` adds the loggers of ``LOGGED``. With a ``meshcat`` the scene is drawn there
    (ortho_drake/visual/visualization.py); with ``interactive`` too, the person at the browser is
    the surgeon (ortho_drake/visual/meshcat_controls.py): a slider pushes the handle instead of
    ``push``, buttons start and end the distraction instead of the protocol's schedule and switch
    the setting."""
    if interactive and meshcat is None:
        raise ValueError("build_trial: interactive = True needs a meshcat (the browser's "
                         "controls drive the trial)")
    resets, width = sorted(resets or []), reset_pulse(scenario)
    close = [(a, b) for a, b in zip(resets[:-1], resets[1:], strict=True) if b - a <= width]
    if close:
        raise ValueError(f"build_trial: resets at {close[0][0]!r} and {close[0][1]!r} s are "
                         f"not more than one reset pulse ({width} s) apart")
    real_world = not is_simulated(scenario.hardware.ur5)
    if real_world and meshcat is not None:
        raise ScenarioError(
            f"hardware.ur5 = !{type(scenario.hardware.ur5).__name__}: Meshcat draws the "
            "simulated world, and this trial's world is real")
    controls = meshcat if interactive else None
    geometry = task_geometry(scenario)
    scene = GazeScene(scenario.scene, geometry)
    builder = DiagramBuilder()
    participant = builder.AddNamedSystem("participant", make_participant(
        scenario, geometry, scene, controls))
    # The station's world: the scenario's, or the bone a far_cortex fault makes.
    station = make_station(world_scenario(scenario), geometry)
    builder.AddNamedSystem("station", station.diagram)
    controller = make_controller(scenario, geometry, scene, controls)
    builder.AddNamedSystem("controller", controller.diagram)
    parts = {"station": station.diagram, "controller": controller.diagram,
             "participant": participant}
    # Faulted ports go through the fault systems (ortho_drake/builders/faults.py); in an interactive
    # run the browser's button resets the supervisor.
    skip = faulted_ports(scenario) + (("operator.reset",) if interactive or resets else ())
    connect_by_name(builder, station.diagram, controller.diagram, skip)
    connect_by_name(builder, controller.diagram, station.diagram, skip)
    connect_by_name(builder, station.diagram, participant, skip)
    connect_by_name(builder, participant, station.diagram, skip)
    add_faults(builder, scenario, parts)
    if real_world:
        # No simulated world to tell the depth: the participant sees the measured one, as the
        # AR display would show it.
        builder.Connect(controller.diagram.GetOutputPort("estimate.depth_measured"),
                        participant.GetInputPort("truth.depth"))

    if resets and not interactive:
        pulses = piecewise_constant(
            builder, "operator_resets", [0.0, *[t + d for t in resets for d in (0.0, width)]],
            [[0.0, *[v for _ in resets for v in (1.0, 0.0)]]])
        builder.Connect(pulses.get_output_port(), controller.diagram.GetInputPort(
            "operator.reset"))
    if interactive:
        push_port = builder.AddNamedSystem("meshcat_push", MeshcatPush(meshcat)).get_output_port()
        reset = builder.AddNamedSystem("meshcat_reset", MeshcatReset(
            meshcat, max(PERIOD, scenario.safety.period)))
        builder.Connect(reset.get_output_port(), controller.diagram.GetInputPort(
            "operator.reset"))
    else:
        times, forces = push if push is not None else ([0.0], [[0.0, 0.0, 0.0]])
        push_port = piecewise_constant(builder, "push_schedule", times,
                                       np.asarray(forces).T).get_output_port()
    builder.Connect(push_port, participant.GetInputPort("f_push_Th"))

    ports = {log_name(port): parts[part].GetOutputPort(port)
             for part, names in LOGGED.items() for port in names
             if parts[part].HasOutputPort(port)}
    if not controller.diagram.HasOutputPort("attention.gaze"):  # no attention: no eyes logged
        ports = {name: port for name, port in ports.items() if name not in ATTENTION_LOGS}
    # Gaze-rate signals are logged at the scenario's log period too (10 ms < 1/90 s), so the
    # log holds every headset sample; the classified samples the segmenter's filters release
    # together (one per 4 ms poll) only partly: run_gaze_only logs each.
    loggers = add_loggers(builder, ports, scenario.log_period) if log else None
    if meshcat is not None:
        overlay = {"x_Th": ports["x_Th"], "front": ports["front"], "depth": ports["depth"]}
        overlay.update({k: ports[k] for k in ("w", "alpha", "gaze", "classified") if k in ports})
        add_meshcat(builder, overlay, meshcat, scenario, geometry,
                    station.diagram.GetOutputPort("truth.query_object"), scene)
    overlay_link = None
    gaze = scenario.hardware.gaze
    if isinstance(gaze, Hl2ssGazeDriver) and gaze.ar_overlay:
        # A display, like Meshcat: the handle from the station, the depth the controller
        # measures (what the surgeon sees on a real world).
        overlay_link = RusLink(gaze, overlay_scene(gaze, geometry))
        overlay = builder.AddNamedSystem("ar_overlay", ArOverlay(gaze, overlay_link))
        builder.Connect(station.diagram.GetOutputPort("omega.x_Th"),
                        overlay.GetInputPort("x_Th"))
        builder.Connect(controller.diagram.GetOutputPort("estimate.depth_measured"),
                        overlay.GetInputPort("depth"))
    diagram = builder.Build()
    diagram.set_name("trial")
    return Trial(diagram, station, controller, participant, loggers, overlay_link)


def simulate_trial(trial: Trial, scenario: Scenario, duration: float | None = None,
                   stop=None, progress=None) -> dict[str, np.ndarray]:
    """Simulates from the scenario's seed until the hole is done (+SETTLE) or ``duration``;
    ``stop()`` returning True (a Meshcat Stop button) ends it early; ``progress(t)`` is told
    the simulated time every second. Returns the logs, with ``completion_time`` (NaN if the
    hole was not finished)."""
    # The hole is done by the world's depth, or by the measured one when the world is real.
    st = trial.subsystem("station")
    if not st.HasOutputPort("truth.depth"):
        st = trial.subsystem("controller")
    depth_port = st.GetOutputPort("truth.depth" if st.HasOutputPort("truth.depth")
                                  else "estimate.depth_measured")
    target = scenario.protocol.target_depth - scenario.protocol.completion_tolerance
    done_at: list[float] = []
    contexts = []  # the station's context, looked up once (the Simulator keeps one context)

    def finished(ctx) -> bool:
        """Checked every 10 ms (``simulate``): the completion time is known to 10 ms."""
        if not contexts:
            contexts.append(st.GetMyContextFromRoot(ctx))
        if stop is not None and stop():
            return True
        if not done_at and depth_port.Eval(contexts[0])[0] >= target:
            done_at.append(ctx.get_time())
        return bool(done_at) and ctx.get_time() >= done_at[0] + SETTLE - 1e-9

    realtime = {} if scenario.hardware.any_real() else None
    # The drivers start from the newest messages: those that queued while the Diagram, its
    # context and the arm's check were made are handed over right before the run starts.
    simulator = simulate(trial.diagram, scenario,
                         scenario.protocol.duration if duration is None else duration,
                         finished, progress, realtime=realtime,
                         before_start=trial.station.drain)
    logs = read_logs(trial.loggers, simulator.get_context())
    logs["completion_time"] = np.array([done_at[0] if done_at else np.nan])
    for name, value in (realtime or {}).items():  # how a hardware run kept real time
        logs[name] = np.atleast_1d(value)
    return logs


def warm_up(scenario: Scenario) -> None:
    """Runs the scenario's trial, all simulated, for a few milliseconds and throws it away: a
    process's first steps load every compiled step and take ~100 ms, which a hardware trial
    must not spend once its commands are on the wire (it would stall, then catch up in a
    burst)."""
    simulated = dataclasses.replace(scenario, hardware=HardwareConfig(), faults=[])
    trial = build_trial(simulated, log=False)
    simulator = Simulator(trial.diagram)
    simulator.AdvanceTo(0.02)
    controller = trial.subsystem("controller")  # read on hardware only: the hole's depth
    controller.GetOutputPort("estimate.depth_measured").Eval(
        controller.GetMyContextFromRoot(simulator.get_context()))


def run_trial(scenario: Scenario, out_dir: Path | None = None, duration: float | None = None,
              push=None, progress=None, resets: list[float] | None = None,
              ) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Builds and simulates a trial; writes ``trial.npz`` into ``out_dir`` if given."""
    trial = build_trial(scenario, push, resets=resets)
    try:
        logs = simulate_trial(trial, scenario, duration, progress=progress)
    finally:
        trial.close()
    if out_dir is not None:
        write_npz(Path(out_dir) / "trial.npz", logs)
    return logs, trial_summary(logs)
