"""The station: the devices and the world, simulated, behind the ports their drivers give.

``make_station(scenario)`` returns a Diagram (named ``station``) in the shape of the manipulation
course's ``MakeHardwareStation`` and Drake's ``examples/hardware_sim``: each device behind the
ports its real driver has, prefixed by device, and nothing of the paper's control stack (that is
``make_controller``, ortho_drake/builders/controller.py). docs/architecture.md has the port table.

Device ports (a hardware driver provides exactly these):
  ``omega``  in ``omega.f_cmd_Th`` (3, N, handle force command in the haptic task frame, as the
             SDK's ``dhdSetForce`` takes it); out ``omega.x_Th`` (3, m), ``omega.xdot_Th``
             (3, m/s), ``omega.theta`` (3, rad), ``omega.force_saturated`` (1, the SDK's
             motor-saturation flag)
  ``ur5``    in ``ur5.v_cmd`` (6, rad/s, speedj); out ``ur5.q_measured`` (6, rad),
             ``ur5.v_measured`` (6, rad/s), as ``lcmt_ur_status`` carries them
  ``ft``     out ``ft.wrench_S`` (6: fx fy fz N, tx ty tz N*m, in the sensor frame S, as the
             Net F/T box streams it), ``ft.saturated`` (1, the box's range status bit)
  ``gaze``   out ``gaze.sample`` (15, the headset's sample, gaze/sample.py)
  status     out ``ur5.status`` (5), ``ft.status`` (6), ``gaze.status`` (5): each driver's
             report on its stream (below); a simulated device's says fresh and running
  operator   out ``operator.reset`` (1): the console's reset pulse (simulated: always 0)

With ``hardware: {ur5: !LcmUr5Driver {...}, ft: !NetFtDriver {...}}`` the arm and the sensor are
real (drake-ur-driver's LCM messages, ``hardware/ur5_lcm.py``; a Net F/T box's RDT stream,
``hardware/netft_rdt.py``) behind the same ports, plus ``ur5.status`` (5: status age s,
robot_mode, good and bad messages, s the commands have gone unexecuted) and ``ft.status`` (6:
reading age s, the box's status word, records, bad, gaps, late); the world is then real, so
there are no ``truth.*`` ports. With ``hardware.gaze: !LcmGazeDriver`` the gaze is the headset's
over LCM (``hardware/gaze_lcm.py``), with ``gaze.status`` (5: sample age s, good, bad,
uncalibrated, unlocated); with ``!Hl2ssGazeDriver`` the headset's own eye tracker through hl2ss
(``hardware/hl2ss_eet.py``); and no
``participant.eye`` input. With ``hardware.omega: !OmegaSdkDriver`` the omega.3 is the real one
(``hardware/omega_sdk.py``; its ``omega.theta`` is NaN) and there is no ``participant.f_hand_Th``
input. With any real device there is also ``operator.reset`` (1, a pulse per reset request from
the operator's console over LCM, ``hardware/operator_lcm.py``).

Simulation only:
  in  ``participant.f_hand_Th`` (3, N, the participant's hand on the handle, haptic task frame);
      ``participant.eye`` (12, the participant's true eye state, which the simulated headset
      measures; absent when the gaze is a replayed recording)
  out ``truth.*``: what no real device gives, for logs, metrics, the participant's own senses
      and drawing, never for the controller: ``truth.thrust`` (1, N), ``truth.depth`` (1, m,
      tip depth along the plan), ``truth.front`` (1, m, deepest cut), ``truth.layer`` (1,
      index, -1 outside the bone), ``truth.lateral_offset`` (1, m), ``truth.p_tip_T`` (3, m,
      the tip in the task frame), ``truth.body_poses`` and ``truth.query_object`` (the plant's)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.lcm import DrakeLcm
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPort, OutputPort
from pydrake.systems.lcm import LcmInterfaceSystem
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Saturation

from ortho_drake.config.scenario import (
    Hl2ssGazeDriver,
    LcmGazeDriver,
    LcmUr5Driver,
    NetFtDriver,
    OmegaSdkDriver,
    Scenario,
    SimFt,
    SimGaze,
    SimOmega,
    SimUr5,
)
from ortho_drake.config.tool import tool_parameters
from ortho_drake.hardware.clock import Clock, WallClock
from ortho_drake.hardware.gaze_lcm import GazeLcmReceiver
from ortho_drake.hardware.hl2ss_eet import Hl2ssEetLink, Hl2ssGazeReceiver
from ortho_drake.hardware.netft_rdt import NetFtReceiver
from ortho_drake.hardware.omega_sdk import ForceDimensionDevice, HapticDevice, OmegaDriver
from ortho_drake.hardware.operator_lcm import OperatorReceiver
from ortho_drake.hardware.raw_lcm import add_raw_receiver
from ortho_drake.hardware.ur5_lcm import add_ur5_lcm_driver
from ortho_drake.models.ur5 import EFFORT_LIMITS, add_ur5, kinematic_ur5
from ortho_drake.patient.geometry import TaskGeometry, task_geometry
from ortho_drake.patient.patient import bone_layers
from ortho_drake.systems.controller.safety import FRESH
from ortho_drake.systems.station.drill_bone import DrillBoneForce
from ortho_drake.systems.station.eye_tracker import EyeTracker
from ortho_drake.systems.station.ft_sensor import FtSensor
from ortho_drake.systems.station.gaze_replay import GazeReplaySource, load_gaze_csv
from ortho_drake.systems.station.haptic_plant import HapticPlant
from ortho_drake.systems.station.ur5_joint_controller import JointController
from ortho_drake.systems.station.ur5_speedj import SpeedjIntegrator

TRUTH_PORTS = ("thrust", "depth", "front", "layer", "lateral_offset", "p_tip_T")


@dataclass
class Station:
    """The built station Diagram and the parts a caller may need to reach into."""

    diagram: Diagram
    plant: MultibodyPlant | None  # None when the world is real (hardware.ur5)
    scene_graph: SceneGraph | None
    geometry: TaskGeometry
    lcms: tuple[DrakeLcm, ...] = ()  # the LCMs the drivers read, one per URL
    links: tuple = ()  # the drivers' client threads (the headset's), each with close()

    def close(self) -> None:
        """Ends the drivers' client threads (a trial calls it when its run ends)."""
        for link in self.links:
            link.close()

    def drain(self, seconds: float = 0.02) -> None:
        """Hands the drivers' subscribers the newest messages before a run starts: LCM keeps
        what waited while the trial was built and the arm checked (on udpm, measured, a status
        0.13 s old, which a subscriber's first wait takes and the stale rule then latches), so
        the LCMs are pumped for ``seconds`` (2.5 of the arm's status periods) to let fresh ones
        in."""
        end = time.monotonic() + seconds
        while self.lcms and time.monotonic() < end:
            for lcm in self.lcms:
                lcm.HandleSubscriptions(1)


@dataclass
class Ur5Hardware:
    """The simulated UR5 "hardware" inside a builder: speedj in, joint state out."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    instance: object
    speedj: SpeedjIntegrator
    q_port: OutputPort  # measured joint positions (6), as lcmt_ur_status carries them
    v_port: OutputPort  # measured joint velocities (6)


def add_ur5_plant(builder: DiagramBuilder, time_step: float) -> tuple[MultibodyPlant, SceneGraph]:
    """The discrete plant (with its SceneGraph) the UR5 is parsed into. Its step is a discrete
    update, as every other system's, not the sampled-output-port default's unrestricted one:
    the Simulator then copies no whole state and redetermines no witness functions each step
    (0.90x a trial's time, measured), and the systems stepping at the plant's instant read the
    arm's state at that instant, as a zero-order hold."""
    return AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step,
                                                  use_sampled_output_ports=False), builder)


def add_ur5_hardware(builder: DiagramBuilder, scenario: Scenario, q0: np.ndarray) -> Ur5Hardware:
    """The discrete UR5 plant (with SceneGraph) whose joints track speedj commands through
    a discrete inverse-dynamics PID (systems/station/ur5_joint_controller.py), as the CB3 control
    box does; starts at q0."""
    plant, scene_graph = add_ur5_plant(builder, scenario.robot.time_step)
    plant.set_name("ur5_plant")
    instance = add_ur5(plant)
    plant.Finalize()
    plant.SetDefaultPositions(instance, q0)
    omega = scenario.robot.tracking_bandwidth
    # PID with a triple closed-loop pole at -omega: the integral removes the steady tracking
    # error under the drilling load, as the CB3's velocity loop does.
    joint_ctrl = builder.AddSystem(JointController(
        kinematic_ur5(), 3.0 * omega**2, omega**3, 3.0 * omega, scenario.robot.time_step))
    effort = np.array(EFFORT_LIMITS)
    clip = builder.AddNamedSystem("ur5_effort_limits", Saturation(-effort, effort))
    speedj = builder.AddNamedSystem("ur5_speedj", SpeedjIntegrator(
        q0, scenario.robot.time_step, scenario.robot.speedj_acceleration))
    builder.Connect(plant.get_state_output_port(instance),
                    joint_ctrl.GetInputPort("estimated_state"))
    builder.Connect(speedj.GetOutputPort("x_des"), joint_ctrl.GetInputPort("desired_state"))
    builder.Connect(speedj.GetOutputPort("a_des"), joint_ctrl.GetInputPort("desired_acceleration"))
    builder.Connect(joint_ctrl.GetOutputPort("generalized_force"), clip.get_input_port())
    builder.Connect(clip.get_output_port(), plant.get_actuation_input_port(instance))
    state_split = builder.AddNamedSystem("ur5_state_split", Demultiplexer([6, 6]))
    builder.Connect(plant.get_state_output_port(instance), state_split.get_input_port())
    return Ur5Hardware(plant, scene_graph, instance, speedj, state_split.get_output_port(0),
                       state_split.get_output_port(1))


@dataclass
class StationParts:
    """What the device builders share while the station is built: the scenario, the task
    geometry, the drivers' clock and LCMs, the omega.3 device to drive; the simulated world's
    builder leaves its plant and SceneGraph here."""

    scenario: Scenario
    geometry: TaskGeometry
    clock: Clock
    lcms: _Lcms
    omega_device: HapticDevice | None = None
    plant: MultibodyPlant | None = None
    scene_graph: SceneGraph | None = None
    links: list = field(default_factory=list)  # client threads to close at the end


# A device builder adds one device (config: one kind of a hardware union) and returns its
# station ports by name, inputs and outputs.
DevicePorts = dict[str, InputPort | OutputPort]


def make_station(scenario: Scenario, geometry: TaskGeometry | None = None,
                 lcm: DrakeLcm | None = None, omega_device: HapticDevice | None = None,
                 clock: Clock | None = None) -> Station:
    """Builds the station for ``scenario``: each device of the ``hardware`` section by the
    builder of its kind (``DEVICE_BUILDERS``: the simulated device or a driver), and every port
    they return exported under its name. ``geometry`` defaults to ``task_geometry(scenario)``;
    ``lcm`` (for real devices on LCM) to a DrakeLcm per URL; ``omega_device`` (for
    ``hardware.omega: !OmegaSdkDriver``) to the Force Dimension device; ``clock``, which the
    drivers stamp and age their streams by, to the wall clock (``hardware/clock.py``)."""
    builder = DiagramBuilder()
    parts = StationParts(scenario, geometry or task_geometry(scenario), clock or WallClock(),
                         _Lcms(builder, lcm), omega_device)
    hardware = scenario.hardware
    ports: DevicePorts = {}
    for device in (hardware.omega, hardware.ur5, hardware.ft, hardware.gaze):
        ports.update(DEVICE_BUILDERS[type(device)](builder, device, parts))
    ports.update(_add_operator(builder, parts))
    for name, port in ports.items():
        if isinstance(port, InputPort):
            builder.ExportInput(port, name)
        else:
            builder.ExportOutput(port, name)
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram, parts.plant, parts.scene_graph, parts.geometry,
                   tuple(parts.lcms.by_url.values()), tuple(parts.links))


def _add_sim_omega(builder: DiagramBuilder, config: SimOmega,
                   parts: StationParts) -> DevicePorts:
    """The simulated omega.3: the participant's hand force goes in."""
    omega = builder.AddNamedSystem("omega", HapticPlant(parts.scenario.device))
    return {"participant.f_hand_Th": omega.GetInputPort("f_ext_Th"), **_omega_ports(omega)}


def _add_sdk_omega(builder: DiagramBuilder, config: OmegaSdkDriver,
                   parts: StationParts) -> DevicePorts:
    """The real omega.3: a real hand on a real handle, no simulated hand force."""
    omega = builder.AddNamedSystem("omega", OmegaDriver(
        parts.omega_device or ForceDimensionDevice(), parts.scenario.device, config))
    return _omega_ports(omega)


def _omega_ports(omega) -> DevicePorts:
    ports: DevicePorts = {"omega.f_cmd_Th": omega.GetInputPort("f_cmd_Th")}
    for name in ("x_Th", "xdot_Th", "theta", "force_saturated"):
        ports[f"omega.{name}"] = omega.GetOutputPort(name)
    return ports


def _add_sim_ur5(builder: DiagramBuilder, config: SimUr5, parts: StationParts) -> DevicePorts:
    """The simulated world: the arm, the bone and the Mini40 (``SimFt`` adds nothing more)."""
    world = add_simulated_world(builder, parts.scenario, parts.geometry)
    parts.plant, parts.scene_graph = world.ur5.plant, world.ur5.scene_graph
    ports: DevicePorts = {
        "ur5.status": _fresh_status(builder, "ur5.status"),
        "ft.status": _fresh_status(builder, "ft.status"),
        "ur5.v_cmd": world.ur5.speedj.GetInputPort("v_cmd"),
        "ur5.q_measured": world.ur5.q_port, "ur5.v_measured": world.ur5.v_port,
        "ft.wrench_S": world.ft_wrench, "ft.saturated": world.ft_saturated}
    ports.update({f"truth.{name}": port for name, port in world.truth.items()})
    return ports


def _add_sim_ft(builder: DiagramBuilder, config: SimFt, parts: StationParts) -> DevicePorts:
    return {}  # the simulated Mini40 is part of SimUr5's world (it reads the bone's wrench)


def _add_lcm_ur5(builder: DiagramBuilder, config: LcmUr5Driver,
                 parts: StationParts) -> DevicePorts:
    """The real UR5 through drake-ur-driver (hardware/ur5_lcm.py)."""
    return add_ur5_lcm_driver(builder, config, parts.lcms.get(config.lcm_url),
                              parts.scenario.robot.time_step, parts.clock)


def _add_netft(builder: DiagramBuilder, config: NetFtDriver,
               parts: StationParts) -> DevicePorts:
    """The real Mini40 through its Net F/T box (hardware/netft_rdt.py)."""
    ft = builder.AddNamedSystem("ft", NetFtReceiver(config, parts.scenario.robot.time_step,
                                                    parts.clock))
    return {f"ft.{name}": ft.GetOutputPort(name) for name in ("wrench_S", "saturated", "status")}


def _add_sim_gaze(builder: DiagramBuilder, config: SimGaze,
                  parts: StationParts) -> DevicePorts:
    """The simulated headset measuring the participant's eyes, or a recording played back."""
    scenario = parts.scenario
    ports: DevicePorts = {"gaze.status": _fresh_status(builder, "gaze.status")}
    if scenario.gaze_replay:
        tracker = builder.AddNamedSystem("gaze", GazeReplaySource(
            load_gaze_csv(scenario.gaze_replay)))
        return {"gaze.sample": tracker.GetOutputPort("sample"), **ports}
    tracker = builder.AddNamedSystem("gaze", EyeTracker(scenario.eye_tracker, scenario.seed))
    return {"participant.eye": tracker.GetInputPort("eye"),
            "gaze.sample": tracker.GetOutputPort("sample"), **ports}


def _add_lcm_gaze(builder: DiagramBuilder, config: LcmGazeDriver,
                  parts: StationParts) -> DevicePorts:
    """The real headset's samples over LCM (hardware/gaze_lcm.py)."""
    tracker = add_raw_receiver(builder, "gaze", config.channel, parts.lcms.get(config.lcm_url),
                               GazeLcmReceiver(parts.scenario.robot.time_step, parts.clock))
    return {"gaze.sample": tracker.GetOutputPort("sample"),
            "gaze.status": tracker.GetOutputPort("status")}


def _add_hl2ss_gaze(builder: DiagramBuilder, config: Hl2ssGazeDriver,
                    parts: StationParts) -> DevicePorts:
    """The HoloLens 2's own eye tracker through hl2ss (hardware/hl2ss_eet.py): a client thread
    connected from the build on, polled every step."""
    link = Hl2ssEetLink(config)
    parts.links.append(link)
    tracker = builder.AddNamedSystem("gaze", Hl2ssGazeReceiver(
        config, parts.scenario.robot.time_step, link))
    return {"gaze.sample": tracker.GetOutputPort("sample"),
            "gaze.status": tracker.GetOutputPort("status")}


def _add_operator(builder: DiagramBuilder, parts: StationParts) -> DevicePorts:
    """The operator's console of a run with real devices (the safety supervisor's reset).
    Polled every safety.period, in phase with the supervisor, so its one-poll pulse spans a
    supervisor tick: a 1 ms pulse would be missed by the 2 ms supervisor at every other ms."""
    scenario = parts.scenario
    if not scenario.hardware.any_real():  # no console: nothing resets the supervisor
        no_reset = builder.AddNamedSystem("no_reset", ConstantVectorSource(np.zeros(1)))
        return {"operator.reset": no_reset.get_output_port()}
    console = scenario.hardware.operator
    operator = add_raw_receiver(builder, "operator", console.channel,
                                parts.lcms.get(console.lcm_url),
                                OperatorReceiver(scenario.safety.period))
    return {"operator.reset": operator.GetOutputPort("reset")}


# The builder of each kind of device: a new driver kind is its config (a kind of its device's
# union in config/scenario.py), its builder (in its own module, returning its ports) and a line
# here.
DEVICE_BUILDERS = {
    SimOmega: _add_sim_omega, OmegaSdkDriver: _add_sdk_omega,
    SimUr5: _add_sim_ur5, LcmUr5Driver: _add_lcm_ur5,
    SimFt: _add_sim_ft, NetFtDriver: _add_netft,
    SimGaze: _add_sim_gaze, LcmGazeDriver: _add_lcm_gaze, Hl2ssGazeDriver: _add_hl2ss_gaze,
}


@dataclass
class SimulatedWorld:
    """The simulated arm, bone and Mini40 inside a builder, by port."""

    ur5: Ur5Hardware
    ft_wrench: OutputPort  # ft.wrench_S
    ft_saturated: OutputPort  # ft.saturated
    truth: dict  # name (without "truth.") -> OutputPort


def add_simulated_world(builder: DiagramBuilder, scenario: Scenario,
                        geometry: TaskGeometry) -> SimulatedWorld:
    """The simulated arm (at the entry pose, tracking speedj like the CB3 control box), the
    drill-bone interaction on its tool and the Mini40 between flange and drill."""
    ur5 = add_ur5_hardware(builder, scenario, geometry.q0)
    plant, instance = ur5.plant, ur5.instance
    # The bone: the drill-bone interaction on the tool (the world, so its state is truth).
    bone = builder.AddNamedSystem("drill_bone", DrillBoneForce(
        scenario.patient, geometry.X_WT, scenario.robot.time_step,
        # From this scenario, not the geometry's: a far_cortex fault rewrites the world's bone.
        bone_layers(scenario.patient, scenario.protocol.target_depth)))
    builder.Connect(plant.get_state_output_port(instance), bone.GetInputPort("x"))
    builder.Connect(bone.GetOutputPort("generalized_force"),
                    plant.get_applied_generalized_force_input_port())
    truth = {name: bone.GetOutputPort(name) for name in TRUTH_PORTS}
    truth["body_poses"] = plant.get_body_poses_output_port()
    truth["query_object"] = ur5.scene_graph.get_query_output_port()
    ft = builder.AddNamedSystem("ft", FtSensor(scenario.ft_sensor, scenario.seed,
                                               scenario.protocol.duration,
                                               tool_parameters(scenario.tool).R_FS))
    builder.Connect(bone.GetOutputPort("wrench_W"), ft.GetInputPort("bone_wrench_W"))
    builder.Connect(ur5.q_port, ft.GetInputPort("q"))
    return SimulatedWorld(ur5, ft.GetOutputPort("wrench_S"), ft.GetOutputPort("saturated"), truth)


def _fresh_status(builder: DiagramBuilder, name: str) -> OutputPort:
    """A simulated device's status, as its driver would report a healthy stream (fresh,
    running, messages good): constant, so only an injected fault (ortho_drake/builders/faults.py)
    can age it."""
    source = builder.AddNamedSystem(f"{name.split('.')[0]}_status", ConstantVectorSource(
        np.array(FRESH[name])))
    return source.get_output_port()


class _Lcms:
    """One DrakeLcm per URL (or the one given for all), each pumped by an LcmInterfaceSystem."""

    def __init__(self, builder: DiagramBuilder, given: DrakeLcm | None):
        self.builder, self.given, self.by_url = builder, given, {}

    def get(self, url: str) -> DrakeLcm:
        key = "given" if self.given is not None else url
        if key not in self.by_url:
            lcm = self.given or DrakeLcm(url)
            self.builder.AddNamedSystem(f"lcm_{len(self.by_url)}", LcmInterfaceSystem(lcm))
            self.by_url[key] = lcm
        return self.by_url[key]
