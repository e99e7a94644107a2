"""The ATI Mini40 F/T sensor and the controller-side force for the haptic feedback.

``FtSensor`` (the station's simulated Mini40): the wrench the tool exerts on the sensor, in the
sensor frame S, as the Mini40 reports it (the order of ``lcmt_force_torque``: fx, fy, fz, tx,
ty, tz). It is the negated reaction of the weld ``ft_sensor_joint`` (Drake's reaction forces:
parent on child, at the child's joint frame, which is S), so it includes the tool's weight and
everything the bone does to the drill; plus Gaussian noise (RandomSource, seeded through
SetRandomContext). Past the SI-80-4 calibration range (80, 80, 240 N; 4 N*m) each channel
saturates at its range, as the real transducer does, and ``saturated`` reads 1.

``FtToTaskForce`` (the controller's): the force of the bone on the drill in the robot task frame
T, from the measured wrench and joint angles: f_T = R_TW (R_WS f_S - m_tool g_W) (static
gravity compensation of the tool's known mass; the tool's accelerations here are < 0.01 m/s^2,
so its inertial force is below 0.01 N). This is the f_sensor of the haptic controller. A
non-finite measurement is passed on (the haptic controller then goes passive and flags it).
"""

from __future__ import annotations

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import RandomSource

from ortho_drake.models.ur5 import kinematic_ur5, ur5_model
from ortho_drake.scenario import FtSensorConfig


class FtTransducer(LeafSystem):
    """Reaction forces + unit noise -> measured wrench_S (6) and saturated (1)."""

    def __init__(self, config: FtSensorConfig, joint_index, reaction_model: AbstractValue):
        super().__init__()
        self.config = config
        self.joint_index = int(joint_index)
        self._reaction = self.DeclareAbstractInputPort("reaction_forces", reaction_model)
        self._noise = self.DeclareVectorInputPort("noise", 6)
        # Per channel (fx, fy, fz, tx, ty, tz): noise scale and calibration range, as lists for
        # the 1 kHz calculation.
        self._scale = [config.force_noise] * 3 + [config.torque_noise] * 3
        self._limit = [float(r) for r in config.force_range] + [config.torque_range] * 3
        # Both outputs come from one computation, cached per context.
        self._measured = self.DeclareCacheEntry(
            "measured", ValueProducer(allocate=AbstractValue.Make(np.zeros(7)).Clone,
                                      calc=self._calc_measured),
            {self._reaction.ticket(), self._noise.ticket()})
        self.DeclareVectorOutputPort("wrench_S", 6, lambda c, o: o.SetFromVector(
            self._measured.Eval(c)[:6]), {self._measured.ticket()})
        self.DeclareVectorOutputPort("saturated", 1, lambda c, o: o.SetAtIndex(
            0, self._measured.Eval(c)[6]), {self._measured.ticket()})

    def _calc_measured(self, context, value):
        # Plain floats: this runs at 1 kHz, where numpy's per-call overhead dominated.
        F = self._reaction.Eval(context)[self.joint_index]  # on the tool, at S, in S
        wrench = F.translational().tolist() + F.rotational().tolist()
        # The tool on the sensor, plus noise; a NaN passes through min/max unchanged.
        raw = [s * n - w for s, n, w in zip(self._scale, self._noise.Eval(context).tolist(),
                                            wrench, strict=True)]
        saturated = any(abs(r) > lim for r, lim in zip(raw, self._limit, strict=True))
        value.set_value(np.array([min(max(r, -lim), lim)
                                  for r, lim in zip(raw, self._limit, strict=True)]
                                 + [float(saturated)]))


class FtSensor(Diagram):
    """The Mini40: input ``reaction_forces`` (from the plant; ``reaction_model`` is that port's
    ``Allocate()``); outputs ``wrench_S`` (6) and ``saturated`` (1)."""

    def __init__(self, config: FtSensorConfig, joint_index, reaction_model: AbstractValue):
        super().__init__()
        builder = DiagramBuilder()
        transducer = builder.AddNamedSystem("transducer", FtTransducer(
            config, joint_index, reaction_model))
        noise = builder.AddNamedSystem("noise", RandomSource(RandomDistribution.kGaussian, 6,
                                                             config.period))
        builder.Connect(noise.get_output_port(), transducer.GetInputPort("noise"))
        builder.ExportInput(transducer.GetInputPort("reaction_forces"), "reaction_forces")
        builder.ExportOutput(transducer.GetOutputPort("wrench_S"), "wrench_S")
        builder.ExportOutput(transducer.GetOutputPort("saturated"), "saturated")
        builder.BuildInto(self)


class FtToTaskForce(LeafSystem):
    """Input ports ``wrench_S`` (6), ``q`` (6). Output ``f_sensor_T`` (3, N): the bone's force on
    the drill in the robot task frame T (``X_WT``), gravity-compensated; R_WS from the
    controller's own kinematic model at the measured q."""

    def __init__(self, X_WT: RigidTransform, gravity: float = 9.81):
        super().__init__()
        names = ur5_model()
        self.plant = kinematic_ur5()
        self.plant_context = self.plant.CreateDefaultContext()
        self.sensor = self.plant.GetFrameByName(names.sensor_frame)
        self.R_TW = X_WT.rotation().inverse().matrix()
        self.weight_W = np.array([0.0, 0.0, -gravity * names.tool_mass])
        self._wrench = self.DeclareVectorInputPort("wrench_S", 6)
        self._q = self.DeclareVectorInputPort("q", 6)
        self.DeclareVectorOutputPort("f_sensor_T", 3, self._calc)

    def _calc(self, context, output):
        self.plant.SetPositions(self.plant_context, self._q.Eval(context))
        R_WS = self.plant.CalcRelativeRotationMatrix(
            self.plant_context, self.plant.world_frame(), self.sensor).matrix()
        f_S = self._wrench.Eval(context)[:3]
        output.SetFromVector(self.R_TW @ (R_WS @ f_S - self.weight_W))
