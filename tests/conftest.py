"""Shared helpers for the tests: small Diagrams around the device and short simulations."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from ortho_drake.config.scenario import Scenario, load_scenario
from ortho_drake.systems.controller.shared_impedance import SharedImpedanceController
from ortho_drake.systems.station.haptic_plant import HapticPlant

# A short study for the reproducibility checks: a 6 mm hole, fast feeds, a 3 s distraction.
SHORT = ("{haptic: {v_drill: 0.003}, protocol: {target_depth: 0.006, distraction_depth: 0.002, "
         "distraction_duration: 3.0}, population: {preferred_speed: {mean: 0.0045, sd: 0.0005, "
         "lo: 0.003, hi: 0.006}}}")


@pytest.fixture(scope="session")
def short_serial(tmp_path_factory) -> Path:
    """The short study of one participant, run serially in this process: the reference the
    parallel, killed-worker and resumed runs are compared with."""
    from ortho_drake.study.study import run_study

    out = tmp_path_factory.mktemp("short_serial")
    run_study(load_scenario(scenario_text=SHORT), 1, out, workers=1)
    return out


@pytest.fixture
def quiet() -> Scenario:
    """Default scenario without tremor, for tests that measure sub-millimetre motion."""
    return load_scenario(scenario_text="{hand: {tremor_rms: 0.0}}")


def run_device_loop(scenario: Scenario, w: float, f_ext, f_sensor, duration: float,
                    log_period: float = 0.01) -> dict[str, np.ndarray]:
    """Device + controller with constant w, hand force and sensed force; returns t, x, xdot."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(HapticPlant(scenario.device))
    ctrl = builder.AddSystem(SharedImpedanceController(scenario.haptic))
    for name in ("x_Th", "xdot_Th"):
        builder.Connect(plant.GetOutputPort(name), ctrl.GetInputPort(name))
    builder.Connect(ctrl.GetOutputPort("f_cmd_Th"), plant.GetInputPort("f_cmd_Th"))
    for port, value in ((ctrl.GetInputPort("w"), [w]),
                        (ctrl.GetInputPort("f_sensor_T"), f_sensor),
                        (plant.GetInputPort("f_ext_Th"), f_ext)):
        src = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(src.get_output_port(), port)
    sinks = {}
    for name in ("x_Th", "xdot_Th"):
        sinks[name] = builder.AddSystem(VectorLogSink(3, log_period))
        builder.Connect(plant.GetOutputPort(name), sinks[name].get_input_port())
    sinks["f_cmd_Th"] = builder.AddSystem(VectorLogSink(3, log_period))
    builder.Connect(ctrl.GetOutputPort("f_cmd_Th"), sinks["f_cmd_Th"].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    diagram.SetRandomContext(simulator.get_mutable_context(), RandomGenerator(scenario.seed))
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    out = {}
    for name, sink in sinks.items():
        log = sink.FindLog(context)
        out["t"] = log.sample_times()
        out[name] = log.data().T
    return out


def slope(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares rate of y over t."""
    return float(np.polyfit(t, y, 1)[0])


def supervisor_alone(scenario: Scenario | None = None, hardware=None, watch_gaze: bool = True):
    """The safety supervisor of ``scenario`` (default: the defaults) alone in a Simulator,
    every input fixed to a healthy value: the handle at the entry, the arm at the entry pose,
    no force, fresh streams, commands w = 1, v = 0.1 rad/s, f = 1 N down. Returns
    (supervisor, simulator, context, fix) with ``fix(name, value)`` setting an input."""
    from ortho_drake.patient.geometry import task_geometry
    from ortho_drake.systems.controller.safety import FRESH, INPUTS, SafetySupervisor

    scenario = copy.deepcopy(scenario or load_scenario())
    if hardware is not None:
        scenario.hardware = hardware
    geometry = task_geometry(scenario)
    supervisor = SafetySupervisor.for_scenario(scenario, geometry, watch_gaze)
    sim = Simulator(supervisor)
    ctx = sim.get_mutable_context()

    def fix(name, value):
        supervisor.GetInputPort(name).FixValue(ctx, np.asarray(value, dtype=float))

    healthy = {"ur5.q_measured": geometry.q0, "gaze.sample": np.r_[0.0, 1.0, np.zeros(13)],
               "w": [1.0], "v_cmd": np.full(6, 0.1), "f_cmd_Th": [0.0, 0.0, 1.0], **FRESH}
    for name, size in INPUTS:
        fix(name, healthy.get(name, np.zeros(size)))
    for name in ("w", "v_cmd", "f_cmd_Th"):
        fix(name, healthy[name])
    return supervisor, sim, ctx, fix


class Gates:
    """The supervisor's gates (``safety.gates``) alone, with named inputs and outputs."""

    def __init__(self, hold_stiffness=1000.0, damping=(10.0, 10.0, 50.0), wall_stiffness=5000.0,
                 max_force=12.0, period=0.001, release_time=0.5):
        from pydrake.systems.analysis import Simulator as _Simulator

        from ortho_drake.systems.controller.safety import GATE_INPUTS, gates

        self.system = gates(hold_stiffness, damping, wall_stiffness, max_force, period,
                            release_time)
        self.simulator = _Simulator(self.system)
        self.context = self.simulator.get_mutable_context()
        self.values = {"x_Th": np.zeros(3), "xdot_Th": np.zeros(3), "w": [1.0],
                       "v_cmd": np.zeros(6), "f_cmd_Th": np.zeros(3), "mode": [0.0],
                       "z_target_Th": [1.0], "z_wall_Th": [1.0]}
        self.layout = GATE_INPUTS

    def __call__(self, until: float | None = None, **values) -> dict[str, np.ndarray]:
        """Sets the named inputs, advances to ``until`` if given, returns the outputs."""
        from ortho_drake.systems.controller.safety import GATE_OUTPUTS

        self.values.update(values)
        u = np.concatenate([np.asarray(self.values[n], float) for n, _ in self.layout])
        self.system.get_input_port().FixValue(self.context, u)
        if until is not None:
            self.simulator.AdvanceTo(until)
        y = self.system.get_output_port().Eval(self.context)
        out, at = {}, 0
        for name, size in GATE_OUTPUTS:
            out[name] = y[at:at + size].copy()
            at += size
        return out
