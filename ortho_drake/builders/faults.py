"""Fault injection at the station's ports: what the surgeon, the sensors and the links can do
wrong, configured in the scenario's ``faults`` list (``FaultConfig``: kind, start, duration,
size, period).

Each fault is one system (:class:`PortFault`) spliced into the connections between the
station and the controller (or the participant and the station) for the ports it touches
(``FAULT_PORTS``), so the controller sees exactly what a misbehaving device would give it, in
simulation. Outside the fault's window [start, start + duration) every port passes unchanged.

- ``gaze_dropout``: the headset reports no eyes (``valid`` = 0), as in a long blink.
- ``gaze_loss``: no samples arrive: ``gaze.sample`` stays at the last one and
  ``gaze.status``'s age grows from the start of the loss.
- ``gaze_noise``: ``size`` deg RMS of extra angular noise on the gaze direction (drawn from
  the scenario's seed, a new value every 1 ms).
- ``gaze_bias``: the gaze direction turned ``size`` deg sideways (about the head's up axis).
- ``ft_spike``: ``size`` N on the sensor's z for one 1 ms sample, every ``period``.
- ``ft_drift``: a bias on the sensor's z growing at ``size`` N/s.
- ``ft_dropout``: the reading stays at the last one and ``ft.status``'s age grows.
- ``ft_nan``: the reading is NaN (a broken driver or cable: what a corrupt record gives).
- ``command_delay``: the arm executes the joint velocity command ``size`` s late.
- ``command_drop``: no commands reach the arm: it goes on at the last one until the control
  box's speedj timeout (``COMMAND_TIMEOUT``), then stops.
  Both report in ``ur5.status`` how long the executed command has differed from the one
  sent, as the driver does (``hardware/ur5_lcm.py``).
- ``hand_spike``: ``size`` N more on the handle down the drilling axis for 50 ms, every
  ``period``.
- ``hand_release``: the hand lets go (no force of the participant on the handle).
- ``far_cortex``: the bone's far cortex ends at depth ``size``, before the planned depth, with
  nothing behind it (a breach), in the layers or in a CT's profile; see :func:`world_scenario`.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem, OutputPort

from ortho_drake.config.scenario import BoneLayer, FaultConfig, Scenario
from ortho_drake.framework.ports import CONTRACT, GRID
from ortho_drake.patient.patient import bone_layers
from ortho_drake.systems.station.drill_bone import layer_tops

COMMAND_TIMEOUT = 0.1  # s: the control box stops an arm whose commands stopped (speedj's t)
# rad/s: an executed command this far from the sent one counts as not executed. (The real
# driver's rule, hardware/ur5_lcm.follows, is relative to the command's size and looks at the
# commands of the last few periods; the campaign's figures are this simpler one's.)
ACK_TOLERANCE = 1e-3
HAND_SPIKE_LENGTH = 0.05  # s
GAZE_NOISE_STREAM = 301

# The ports each fault kind touches, in the order of the system's ports.
FAULT_PORTS = {
    "gaze_dropout": ("gaze.sample",), "gaze_loss": ("gaze.sample", "gaze.status"),
    "gaze_noise": ("gaze.sample",), "gaze_bias": ("gaze.sample",),
    "ft_spike": ("ft.wrench_S",), "ft_drift": ("ft.wrench_S",),
    "ft_dropout": ("ft.wrench_S", "ft.status"), "ft_nan": ("ft.wrench_S",),
    "command_delay": ("ur5.v_cmd", "ur5.status"), "command_drop": ("ur5.v_cmd", "ur5.status"),
    "hand_spike": ("participant.f_hand_Th",), "hand_release": ("participant.f_hand_Th",),
    "far_cortex": (),
}
# The ports a fault can act on, their sizes and ends from the port contract.
FAULTED = ("gaze.sample", "gaze.status", "ft.wrench_S", "ft.status", "ur5.v_cmd", "ur5.status",
           "participant.f_hand_Th")
PORT_SIZES = {name: CONTRACT[name].size for name in FAULTED}
# Where each port comes from and goes to in a trial.
PORT_ENDS = {name: (CONTRACT[name].source, CONTRACT[name].sink) for name in FAULTED}


def entry_cortex(layers: list[BoneLayer]) -> tuple[float, float, float]:
    """The entry cortex of a bone profile: (depth where it ends, thickness, m; density,
    g/cm^3). It is the first run of layers named "cortical" (a CT's profile names its layers
    so, ``patient.py``; what lies before it is soft tissue), or the first layer if none is."""
    names = [layer.name for layer in layers]
    if "cortical" not in names:
        return layers[0].thickness, layers[0].thickness, layers[0].density
    first = last = names.index("cortical")
    while last + 1 < len(names) and names[last + 1] == "cortical":
        last += 1
    tops = layer_tops(layers)
    start = tops[first - 1] if first else 0.0
    return float(tops[last]), float(tops[last] - start), max(
        layer.density for layer in layers[first:last + 1])


def world_scenario(scenario: Scenario) -> Scenario:
    """The scenario the station's world is built from: with a ``far_cortex`` fault, the bone
    along the plan (the layers, or the CT's profile) as far as the far cortex, then a far
    cortex as thick and dense as the entry's (:func:`entry_cortex`) ending at the fault's
    depth, then nothing. The world then drills these layers (``patient.ct`` empty) while the
    scene keeps the CT's surface (the geometry is built from ``scenario``). Otherwise
    ``scenario`` itself."""
    cortices = [f for f in scenario.faults if f.kind == "far_cortex"]
    if not cortices:
        return scenario
    world = copy.deepcopy(scenario)
    bone = bone_layers(scenario.patient, scenario.protocol.target_depth)
    end, thickness, density = entry_cortex(bone)
    depth = min(f.size for f in cortices)
    far = min(thickness, depth - end)
    keep = depth - far  # m of the bone as it is
    layers, top = [], 0.0
    for layer in bone:
        if top >= keep:
            break
        layers.append(BoneLayer(layer.name, min(layer.thickness, keep - top), layer.density))
        top += layer.thickness
    layers.append(BoneLayer("far_cortical", far, density))
    world.patient.layers, world.patient.ct = layers, ""
    return world


def faulted_ports(scenario: Scenario) -> tuple[str, ...]:
    """The ports any of the scenario's faults touch."""
    return tuple(sorted({p for f in scenario.faults for p in FAULT_PORTS[f.kind]}))


class PortFault(LeafSystem):
    """One fault (module docstring) on its ports: for each name in ``FAULT_PORTS[kind]`` an
    input port (what the device or controller gives) and an output port of the same name
    (what the other side gets), feedthrough; the fault's memory (the held value, the delay
    line) is sampled every 1 ms."""

    def __init__(self, fault: FaultConfig, seed: int = 0):
        super().__init__()
        self.fault = fault
        self.ports = FAULT_PORTS[fault.kind]
        self.end = fault.start + fault.duration
        self._inputs = {}
        for name in self.ports:
            self._inputs[name] = self.DeclareVectorInputPort(name, PORT_SIZES[name])
        first = self.ports[0]
        n = PORT_SIZES[first]
        self._delay_steps = max(int(round(fault.size / GRID)), 1) \
            if fault.kind == "command_delay" else 1
        # State: [held value of the first port (n), unacknowledged since (1),
        #         delay line (steps x n), newest slot (1)].
        self._n = n
        self._state = self.DeclareDiscreteState(n + 2 + self._delay_steps * n)
        self.DeclarePeriodicDiscreteUpdateEvent(GRID, 0.0, self._update)
        if fault.kind == "gaze_noise":
            count = int(math.ceil(fault.duration / GRID)) + 2
            rng = np.random.default_rng([seed, GAZE_NOISE_STREAM])
            self._noise = rng.standard_normal((count, 2)) * math.radians(fault.size) / math.sqrt(2)
        for name in self.ports:
            self.DeclareVectorOutputPort(name, PORT_SIZES[name],
                                         lambda c, o, name=name: self._calc(c, o, name))

    def active(self, t: float) -> bool:
        return self.fault.start - 1e-9 <= t < self.end - 1e-9

    def _update(self, context, discrete_state):
        state = context.get_discrete_state_vector().value().copy()
        n, t = self._n, context.get_time()
        u = self._inputs[self.ports[0]].Eval(context)
        if not self.active(t):
            state[:n] = u  # the value a freeze holds: the last before the window
        if self.fault.kind in ("command_delay", "command_drop"):
            sent = self._executed(context, state)
            differs = np.max(np.abs(sent - u)) > ACK_TOLERANCE
            since = state[n]
            state[n] = (since if since >= 0.0 else t) if differs else -1.0
        if self.fault.kind == "command_delay":
            slot = int(state[-1])
            line = state[n + 1:-1].reshape(self._delay_steps, n)
            line[slot] = u
            state[n + 1:-1] = line.ravel()
            state[-1] = (slot + 1) % self._delay_steps
        discrete_state.get_mutable_vector().SetFromVector(state)

    def _executed(self, context, state) -> np.ndarray:
        """The command the arm executes now."""
        n, t = self._n, context.get_time()
        u = self._inputs["ur5.v_cmd"].Eval(context)
        if not self.active(t):
            return u
        if self.fault.kind == "command_drop":
            return state[:n] if t - self.fault.start < COMMAND_TIMEOUT else np.zeros(n)
        slot = int(state[-1])  # the oldest entry: the command sent delay_steps samples ago
        line = state[n + 1:-1].reshape(self._delay_steps, n)
        return line[slot].copy()

    def _calc(self, context, output: BasicVector, name: str):
        t = context.get_time()
        u = self._inputs[name].Eval(context).copy()
        kind, fault = self.fault.kind, self.fault
        state = context.get_discrete_state_vector().value()
        if name == "ur5.v_cmd":
            u = self._executed(context, state)
        elif name == "ur5.status":
            since = state[self._n]
            if since >= 0.0:  # the simulated driver: how long the arm has not executed it
                u[4] = max(u[4], t - since)
        elif self.active(t):
            elapsed = t - fault.start
            if name == "gaze.sample":
                if kind == "gaze_dropout":
                    u[1] = 0.0
                elif kind == "gaze_loss":
                    u = state[:self._n].copy()
                elif kind in ("gaze_noise", "gaze_bias"):
                    if kind == "gaze_noise":
                        a, b = self._noise[min(int(elapsed / GRID), len(self._noise) - 1)]
                    else:
                        a, b = math.radians(fault.size), 0.0
                    u[12:15] = _turned(u[12:15], a, b)
            elif name in ("gaze.status", "ft.status"):
                u[0] = max(u[0], elapsed)
            elif name == "ft.wrench_S":
                if kind == "ft_spike":
                    if (elapsed + 1e-9) % fault.period < GRID:
                        u[2] += fault.size
                elif kind == "ft_drift":
                    u[2] += fault.size * elapsed
                elif kind == "ft_nan":
                    u[:] = np.nan
                else:  # ft_dropout
                    u = state[:self._n].copy()
            elif name == "participant.f_hand_Th":
                if kind == "hand_spike":
                    if (elapsed + 1e-9) % fault.period < HAND_SPIKE_LENGTH:
                        u[2] += fault.size
                else:  # hand_release
                    u[:] = 0.0
        output.SetFromVector(u)


def _turned(d: np.ndarray, a: float, b: float) -> np.ndarray:
    """The direction d turned by the small angles a (about the head's up axis, sideways) and
    b (about the sideways axis), renormalised."""
    norm = np.linalg.norm(d)
    if not norm > 0.0:
        return d
    d = d / norm
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    side = np.cross(up, d)
    side /= np.linalg.norm(side)
    lift = np.cross(d, side)
    turned = d + math.tan(a) * side + math.tan(b) * lift
    return turned / np.linalg.norm(turned)


def add_faults(builder: DiagramBuilder, scenario: Scenario, parts: dict) -> list[PortFault]:
    """Splices one :class:`PortFault` per fault into the trial between ``parts`` (name ->
    Diagram: ``station``, ``controller``, ``participant``) on the ports it touches, in the
    scenario's order (two faults on one port act in series). The caller connects every other
    port (``trial.connect_by_name`` with ``skip=faulted_ports(scenario)``)."""
    current: dict[str, OutputPort] = {}
    systems = []
    for i, fault in enumerate(scenario.faults):
        if not FAULT_PORTS[fault.kind]:
            continue
        system = builder.AddNamedSystem(f"fault_{i}_{fault.kind}", PortFault(
            fault, scenario.seed))
        systems.append(system)
        for name in FAULT_PORTS[fault.kind]:
            source = current.get(name) or _source(parts, name)
            if source is None:
                raise ValueError(f"faults[{i}] ({fault.kind}): this trial has no {name} port")
            builder.Connect(source, system.GetInputPort(name))
            current[name] = system.GetOutputPort(name)
    for name, port in current.items():  # a port its sink does not read stays unconnected
        sink = parts[PORT_ENDS[name][1]]
        if sink.HasInputPort(name):
            builder.Connect(port, sink.GetInputPort(name))
    return systems


def _source(parts: dict, name: str) -> OutputPort | None:
    part = parts[PORT_ENDS[name][0]]
    return part.GetOutputPort(name) if part.HasOutputPort(name) else None
