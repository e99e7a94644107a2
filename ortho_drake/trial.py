"""One drilling trial: the station driven by a setting's w and the distraction schedule.

``run_trial(scenario)`` builds the station, feeds ``w`` (1 for ``robot``, 0 for ``human``, the
demo schedule for ``schedule``) and the participant's ``attending`` flag, simulates until the
hole is finished (plus ``SETTLE`` s) or ``protocol.duration``, and returns the logs and a
summary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from ortho_drake.attention_pipeline import AttentionPipeline
from ortho_drake.haptic_demo import piecewise_constant, w_schedule
from ortho_drake.logs import add_loggers, read_logs
from ortho_drake.scenario import Scenario
from ortho_drake.scene import GazeScene
from ortho_drake.station import Station, make_station
from ortho_drake.systems.distraction import DistractionSchedule
from ortho_drake.systems.gaze_replay import GazeReplaySource, load_gaze_csv
from ortho_drake.systems.surgeon_gaze import SurgeonGaze

SETTLE = 2.0  # s simulated after the hole is finished
LOGGED = ("x_T", "xdot_T", "f_hand_T", "hand_push", "f_cmd_T", "f_add_T", "fault",
          "force_saturated", "ur5_state", "v_cmd", "velocity_limited", "p_WD_des", "wrench_S",
          "ft_saturated", "f_sensor_T", "thrust", "depth", "front", "layer", "lateral_offset",
          "p_tip_T")


@dataclass
class Trial:
    """A built trial Diagram with its station and loggers."""

    station: Station
    diagram: object
    loggers: dict = field(default_factory=dict)


def _add_attention(builder: DiagramBuilder, scenario: Scenario, st, schedule) -> dict:
    """The shared setting: gaze (simulated surgeon or replay) -> attention -> w."""
    scene = GazeScene(scenario)
    pipeline = builder.AddNamedSystem("attention", AttentionPipeline(scenario, scene))
    if scenario.gaze_replay:
        source = builder.AddNamedSystem("gaze_replay", GazeReplaySource(
            load_gaze_csv(scenario.gaze_replay)))
        truth = None
    else:
        source = builder.AddNamedSystem("surgeon_gaze", SurgeonGaze(scenario, scene))
        # The gaze follows the same distraction schedule as the hand.
        builder.Connect(schedule.GetOutputPort("distracted"), source.GetInputPort("distracted"))
        builder.Connect(st.GetOutputPort("x_T"), source.GetInputPort("x_T"))
        truth = source.GetOutputPort("truth")
    builder.Connect(source.GetOutputPort("gaze_sample"), pipeline.GetInputPort("gaze_sample"))
    builder.Connect(st.GetOutputPort("x_T"), pipeline.GetInputPort("x_T"))
    ports = {name: pipeline.GetOutputPort(name)
             for name in ("w", "alpha", "alpha_raw", "classified", "gaze")}
    if truth is not None:
        ports["gaze_truth"] = truth
    return ports


def _add_setting_buttons(builder: DiagramBuilder, scenario: Scenario, meshcat, w_shared):
    """Interactive runs: Meshcat buttons choose w among robot (1), human (0), shared (the
    attention pipeline's) and, for the ``schedule`` setting, the demo schedule."""
    from pydrake.systems.primitives import ConstantVectorSource

    from ortho_drake.meshcat_controls import MeshcatSetting

    sources = {"robot": builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(),
               "human": builder.AddSystem(ConstantVectorSource([0.0])).get_output_port(),
               "shared": w_shared}
    if scenario.setting == "schedule":
        sources["schedule"] = piecewise_constant(builder, "w_source",
                                                 *w_schedule(scenario)).get_output_port()
    selector = builder.AddNamedSystem("setting", MeshcatSetting(meshcat, list(sources),
                                                                scenario.setting))
    for name, port in sources.items():
        builder.Connect(port, selector.GetInputPort(f"w_{name}"))
    return selector


def build_trial(scenario: Scenario, push: tuple[list[float], list] | None = None,
                meshcat=None, interactive: bool = False) -> Trial:
    """The station with its inputs driven: w by the setting (from gaze attention in the shared
    setting), attending by the distraction schedule, and ``f_push_T`` by ``push`` = (times,
    forces): piecewise-constant extra force on the handle (N, task frame), none by default.
    With a ``meshcat`` the scene is drawn there (ortho_drake/visualization.py); with
    ``interactive`` too, the person at the browser is the surgeon (ortho_drake/meshcat_controls.py):
    a slider pushes the handle instead of ``push``, buttons start and end the distraction
    instead of the protocol's schedule and switch the setting (the attention pipeline is then
    always built, so "shared" can be chosen from any setting)."""
    if interactive and meshcat is None:
        raise ValueError("build_trial: interactive = True needs a meshcat (the browser's "
                         "controls drive the trial)")
    builder = DiagramBuilder()
    station = make_station(scenario)
    st = builder.AddNamedSystem("station", station.diagram)
    if interactive:
        from ortho_drake.meshcat_controls import MeshcatDistraction, MeshcatPush

        schedule = builder.AddNamedSystem("distraction", MeshcatDistraction(meshcat))
    else:
        schedule = builder.AddNamedSystem("distraction", DistractionSchedule(scenario.protocol))
        builder.Connect(st.GetOutputPort("depth"), schedule.GetInputPort("depth"))
    builder.Connect(schedule.GetOutputPort("attending"), st.GetInputPort("attending"))
    extra = {}
    if scenario.setting == "shared" or interactive:
        extra = _add_attention(builder, scenario, st, schedule)
    if interactive:
        selector = _add_setting_buttons(builder, scenario, meshcat, extra["w"])
        extra["w"], extra["setting"] = selector.GetOutputPort("w"), selector.GetOutputPort(
            "setting")
    elif scenario.setting != "shared":
        w = piecewise_constant(builder, "w_source", *w_schedule(scenario))
        extra = {"w": w.get_output_port()}
    builder.Connect(extra["w"], st.GetInputPort("w"))
    if interactive:
        push_port = builder.AddNamedSystem("meshcat_push", MeshcatPush(meshcat)).get_output_port()
    else:
        times, forces = push if push is not None else ([0.0], [[0.0, 0.0, 0.0]])
        push_port = piecewise_constant(builder, "push_schedule", times,
                                       np.asarray(forces).T).get_output_port()
    builder.Connect(push_port, st.GetInputPort("f_push_T"))
    extra["attending"] = schedule.GetOutputPort("attending")
    # Gaze-rate signals are logged at the scenario's log period too (10 ms < 1/90 s).
    ports = {name: st.GetOutputPort(name) for name in LOGGED} | extra
    loggers = add_loggers(builder, ports, scenario.log_period)
    if meshcat is not None:
        from ortho_drake.visualization import add_meshcat

        ports = {name: st.GetOutputPort(name) for name in ("x_T", "front", "depth")}
        ports.update({k: extra[k] for k in ("w", "alpha", "gaze", "classified") if k in extra})
        add_meshcat(builder, ports, meshcat, scenario, st.GetOutputPort("query_object"))
    diagram = builder.Build()
    diagram.set_name("trial")
    return Trial(station, diagram, loggers)


def simulate_trial(trial: Trial, scenario: Scenario, duration: float | None = None,
                   stop=None) -> dict[str, np.ndarray]:
    """Simulates from the scenario's seed until the hole is done (+SETTLE) or ``duration``;
    ``stop()`` returning True (a Meshcat Stop button) ends it early."""
    simulator = Simulator(trial.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    trial.diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    st = trial.diagram.GetSubsystemByName("station")
    depth_port = st.GetOutputPort("depth")
    target = scenario.protocol.target_depth - scenario.protocol.completion_tolerance
    done_at: list[float] = []

    # The monitor runs at every step: look the station's context up once (the Simulator keeps
    # this one context for the whole run).
    st_context = st.GetMyContextFromRoot(context)

    def monitor(ctx):
        if stop is not None and stop():
            return EventStatus.ReachedTermination(st, "stopped by the user")
        if not done_at and depth_port.Eval(st_context)[0] >= target:
            done_at.append(ctx.get_time())
        if done_at and ctx.get_time() >= done_at[0] + SETTLE:
            return EventStatus.ReachedTermination(st, "hole finished")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.protocol.duration if duration is None else duration)
    logs = read_logs(trial.loggers, context)
    logs["completion_time"] = np.array([done_at[0] if done_at else np.nan])
    return logs


def summarize_trial(logs: dict[str, np.ndarray]) -> dict[str, float]:
    """Depth reached, completion time, peak thrust, hand impulse, lateral deviation."""
    t = logs["t"]
    dt = np.diff(t, append=t[-1])
    return {
        "depth_reached_m": float(np.max(logs["front"])),
        "completion_time_s": float(logs["completion_time"][0]),
        "simulated_s": float(t[-1]),
        "peak_thrust_N": float(np.max(logs["thrust"])),
        "hand_impulse_Ns": float(np.sum(np.linalg.norm(logs["f_hand_T"], axis=1) * dt)),
        "max_lateral_offset_m": float(np.max(logs["lateral_offset"])),
        "peak_handle_force_command_N": float(np.max(np.linalg.norm(logs["f_cmd_T"], axis=1))),
    }


def run_trial(scenario: Scenario, out_dir: Path | None = None, duration: float | None = None,
              push=None) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Builds and simulates a trial; writes ``trial.npz`` into ``out_dir`` if given."""
    logs = simulate_trial(build_trial(scenario, push), scenario, duration)
    summary = summarize_trial(logs)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        np.savez(out_dir / "trial.npz", **logs)
    return logs, summary
