"""StreamWatchdog: the safe state when a real device's stream goes stale (Drake C++).

With real devices the controller's inputs come over links that can stop. Every ``period`` the
watchdog reads the drivers' status ports and latches a fault flag per rule:

- ``ur5_stale``: the arm's status is older than ``hardware.ur5.status_timeout`` (or none has
  come within ``startup_timeout`` of the start);
- ``ft_stale``: the F/T reading is older than ``hardware.ft.timeout`` (or none within the
  UR5's ``startup_timeout``);
- ``ur5_not_running``: the arm reports a robot mode other than running (7), or has not
  executed the velocity we command for longer than ``hardware.ur5.ack_timeout`` (it stopped
  taking commands);
- ``gaze_stale``: the headset's newest sample is older than ``hardware.gaze.timeout`` (or none
  within the startup timeout).

A simulated device's stream cannot go stale: the controller feeds its input a constant fresh
status.

A flag, once set, stays set until the ``reset`` input is 1 (and the rule no longer holds); while
any is set ``safe`` is 1, and the controller then sends zero joint velocity and w = 0, and holds
the handle where it was (``handle_hold``: a spring of ``haptic.hold_stiffness`` on all three
axes with the law's damping), so the robot does not move and the handle barely does (a hand
pushing with the device's full 12 N moves it 2.4 mm at the default 5000 N/m). After a reset
the drill's target follows the handle again, from wherever the handle was left. The laws are
closed form: ``SymbolicVectorSystem``s in Drake's C++.
"""

from __future__ import annotations

from pydrake import symbolic as sym
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Multiplexer, SymbolicVectorSystem

from ortho_drake.scenario import HardwareConfig

REASONS = ("ur5_stale", "ft_stale", "ur5_not_running", "gaze_stale")
STATUS_SIZES = {"ur5.status": 5, "ft.status": 6, "gaze.status": 3}
# What a simulated device reports: fresh, running, one good message, commands taken.
FRESH = {"ur5.status": [0.0, 7.0, 1.0, 0.0, 0.0], "ft.status": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
         "gaze.status": [0.0, 1.0, 0.0]}


def _law(hardware: HardwareConfig, period: float) -> SymbolicVectorSystem:
    """State: the latched flags of ``REASONS``. Input: [ur5.status (5), ft.status (6),
    gaze.status (3), reset (1)]. Output: [safe, flags]."""
    x = sym.MakeVectorContinuousVariable(len(REASONS), "x")
    u = sym.MakeVectorContinuousVariable(15, "u")
    t = sym.Variable("t")
    ur5_age, mode, ur5_good, unacknowledged = u[0], u[1], u[2], u[4]
    ft_age, ft_records = u[5], u[7]
    gaze_age, gaze_good = u[11], u[12]
    reset = u[14]
    startup = hardware.ur5.startup_timeout
    rules = [
        sym.if_then_else(ur5_good > 0.5, sym.if_then_else(ur5_age > hardware.ur5.status_timeout,
                                                          1.0, 0.0),
                         sym.if_then_else(t > startup, 1.0, 0.0)),
        sym.if_then_else(ft_records > 0.5, sym.if_then_else(ft_age > hardware.ft.timeout,
                                                            1.0, 0.0),
                         sym.if_then_else(t > startup, 1.0, 0.0)),
        sym.if_then_else(ur5_good > 0.5, sym.if_then_else(
            sym.logical_or(abs(mode - 7.0) > 0.5, unacknowledged > hardware.ur5.ack_timeout),
            1.0, 0.0), 0.0),
        sym.if_then_else(gaze_good > 0.5, sym.if_then_else(gaze_age > hardware.gaze.timeout,
                                                           1.0, 0.0),
                         sym.if_then_else(t > startup, 1.0, 0.0)),
    ]
    update = [sym.if_then_else(reset > 0.5, rule, sym.max(x[i], rule))
              for i, rule in enumerate(rules)]
    safe = sym.max(sym.max(x[0], x[1]), sym.max(x[2], x[3]))
    return SymbolicVectorSystem(time=t, state=x, input=u, dynamics=update,
                                output=[safe, *x], time_period=period)


class StreamWatchdog(Diagram):
    """Inputs ``ur5.status`` (5), ``ft.status`` (6), ``gaze.status`` (3) (the drivers' ports,
    ``STATUS_SIZES``) and ``reset`` (1). Outputs ``safe`` (1) and ``reasons`` (4, the latched
    flags of ``REASONS``)."""

    def __init__(self, hardware: HardwareConfig, period: float):
        super().__init__()
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([*STATUS_SIZES.values(), 1]))
        law = builder.AddNamedSystem("law", _law(hardware, period))
        outputs = builder.AddNamedSystem("outputs", Demultiplexer([1, len(REASONS)]))
        builder.Connect(inputs.get_output_port(), law.get_input_port())
        builder.Connect(law.get_output_port(), outputs.get_input_port())
        for i, name in enumerate((*STATUS_SIZES, "reset")):
            builder.ExportInput(inputs.get_input_port(i), name)
        builder.ExportOutput(outputs.get_output_port(0), "safe")
        builder.ExportOutput(outputs.get_output_port(1), "reasons")
        builder.BuildInto(self)


def safe_gate(size: int) -> SymbolicVectorSystem:
    """Input [value (size), safe (1)]; output the value, or zeros while safe is 1 (stateless)."""
    u = sym.MakeVectorContinuousVariable(size + 1, "u")
    return SymbolicVectorSystem(input=u, output=[sym.if_then_else(u[size] > 0.5, 0.0, u[i])
                                                 for i in range(size)])


def handle_hold(stiffness: tuple[float, float, float], damping: tuple[float, float, float],
                period: float) -> SymbolicVectorSystem:
    """The handle held where it was when the safe state began: input [f_cmd_T (3), x_T (3),
    xdot_T (3), safe (1)], output f_cmd_T (3) — the command as given while safe is 0, else the
    hold force K (x_hold - x) - D xdot. The state x_hold follows x every ``period`` while safe
    is 0 and stays still while it is 1 (so it is where the handle was a period before)."""
    u = sym.MakeVectorContinuousVariable(10, "u")
    x_hold = sym.MakeVectorContinuousVariable(3, "x_hold")
    f, x, xdot, safe = u[0:3], u[3:6], u[6:9], u[9]
    held = safe > 0.5
    output = [sym.if_then_else(held, stiffness[i] * (x_hold[i] - x[i]) - damping[i] * xdot[i],
                               f[i]) for i in range(3)]
    update = [sym.if_then_else(held, x_hold[i], x[i]) for i in range(3)]
    return SymbolicVectorSystem(state=x_hold, input=u, dynamics=update, output=output,
                                time_period=period)
