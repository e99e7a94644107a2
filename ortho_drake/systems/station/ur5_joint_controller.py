"""The UR5's joint-level tracking controller, discrete, from Drake's C++ building blocks.

    a_cmd = a_d + Kp (q_d - q) + Kd (v_d - v) + Ki z,    z[n+1] = z[n] + h (q_d - q)
    tau   = M(q) a_cmd + C(q, v) v - tau_g(q)            (Drake's InverseDynamics)

This is what Drake's InverseDynamicsController computes, except that its PID integrates the
position error in continuous time: that one 6-vector of continuous state made the Simulator run
its integrator between the 1 ms ticks of an otherwise discrete Diagram (slower, and a trial's
numbers then moved at 1e-14 with the publish times of a visualizer). Here the integral is a
``DiscreteTimeIntegrator`` at the plant's step, so every state of a trial is discrete.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import DiscreteTimeIntegrator, MatrixGain, Multiplexer


class JointController(Diagram):
    """A Diagram with inputs ``estimated_state`` (12), ``desired_state`` (12),
    ``desired_acceleration`` (6) and output ``generalized_force`` (6, N*m): the law above with
    the same scalar gains on every joint. It holds ``control_plant``, which InverseDynamics
    only references, so the plant lives as long as the controller."""

    def __init__(self, control_plant: MultibodyPlant, kp: float, ki: float, kd: float,
                 period: float):
        super().__init__()
        self.control_plant = control_plant
        _build(self, control_plant, kp, ki, kd, period)


def _build(diagram: Diagram, control_plant: MultibodyPlant, kp: float, ki: float, kd: float,
           period: float) -> None:
    n = control_plant.num_velocities()
    if control_plant.num_positions() != n:
        raise ValueError(f"JointController: {control_plant.num_positions()} positions "
                         f"but {n} velocities; the law needs q and v of the same size")
    eye, zero = np.eye(n), np.zeros((n, n))
    builder = DiagramBuilder()
    states = builder.AddNamedSystem("states", Multiplexer([2 * n, 2 * n]))  # [x_d, x]
    position_error = builder.AddNamedSystem("position_error", MatrixGain(
        np.hstack([eye, zero, -eye, zero])))
    integral = builder.AddNamedSystem("integral", DiscreteTimeIntegrator(n, period))
    terms = builder.AddNamedSystem("terms", Multiplexer([4 * n, n, n]))  # [x_d, x], a_d, z
    acceleration = builder.AddNamedSystem("acceleration", MatrixGain(np.hstack([
        kp * eye, kd * eye, -kp * eye, -kd * eye, eye, ki * eye])))
    inverse_dynamics = builder.AddNamedSystem("inverse_dynamics", InverseDynamics(
        control_plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    builder.Connect(states.get_output_port(), position_error.get_input_port())
    builder.Connect(position_error.get_output_port(), integral.get_input_port())
    builder.Connect(states.get_output_port(), terms.get_input_port(0))
    builder.Connect(integral.get_output_port(), terms.get_input_port(2))
    builder.Connect(terms.get_output_port(), acceleration.get_input_port())
    builder.Connect(acceleration.get_output_port(),
                    inverse_dynamics.get_input_port_desired_acceleration())
    builder.ExportInput(states.get_input_port(0), "desired_state")
    builder.ExportInput(terms.get_input_port(1), "desired_acceleration")
    builder.ExportInput(states.get_input_port(1), "estimated_state")
    builder.ConnectInput("estimated_state", inverse_dynamics.get_input_port_estimated_state())
    builder.ExportOutput(inverse_dynamics.get_output_port_generalized_force(),
                         "generalized_force")
    builder.BuildInto(diagram)
    diagram.set_name("ur5_joint_controller")
