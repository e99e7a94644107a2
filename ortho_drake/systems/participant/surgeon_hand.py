"""The simulated participant's hand on the haptic handle.

Model (all parameters in ``HandConfig``). The hand holds the handle through a grip spring
around an anchor a (the relaxed arm, which follows the handle with ``grip_follow_time``) plus a
push P down the drilling axis:

    f_ext = K_g (a - x) + P z_hat - D_g xdot + f_tremor,     P = K_g L.

- Pushing: while the participant attends and the displayed drill depth is short of the target,
  the push grows with the speed shortfall, Pdot = push_gain (v_pref - zdot) (an integral
  speed regulator: in steady state the handle moves at the preferred speed v_pref whatever
  resists it), kept within [0, force_limit]: the hand pushes, it never pulls back, and a stalled
  hand pushes at its limit without winding up. The speed sense is proprioceptive (fast).
- Passive: when not attending (or once the target depth is reached) the push ramps down to
  zero (from the force limit it takes ``fade_time``) and only the relaxed grip remains: it
  follows the handle, so a passive hand stays on the handle and drags it with
  K_g * grip_follow_time + D_g per m/s (3.5 N*s/m by default, against the device's
  D_z = 50 N*s/m).
- Reaction delay: the attending flag and the displayed depth reach the hand after
  ``reaction_delay`` (Drake's DiscreteTimeDelay), so the hand starts and stops late.
- Tremor: Gaussian white noise drawn from the seed (``framework/noise.py``) through a
  fourth-order Butterworth band-pass on ``tremor_band`` (8-12 Hz, physiological
  tremor), scaled to ``tremor_rms`` per axis; filtered when the Diagram is built and played
  back held at the hand's period.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal
from numba import njit
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    Adder,
    DiscreteTimeDelay,
    MatrixGain,
    Multiplexer,
)

from ortho_drake.config.scenario import HandConfig
from ortho_drake.framework.noise import TREMOR, gaussian, held


class HandIntent(LeafSystem):
    """The grip and pushing part of the hand model (no delay, no tremor).

    Input ports: ``x_Th`` (3), ``xdot_Th`` (3) of the handle; ``cues`` (2): [attending,
    displayed drill depth (m)] as the participant perceives them. Outputs: ``state`` (6:
    anchor a (3), push P (N), done, pushing), from which ``grip_force_gain`` gives the grip
    force, ``pushing`` (1, 0 or 1) and ``push`` (1, N), the intent part of the axial force.
    """

    def __init__(self, config: HandConfig, target_depth: float):
        super().__init__()
        self.config = config
        self.target_depth = target_depth
        self._x = self.DeclareVectorInputPort("x_Th", 3)
        self._xdot = self.DeclareVectorInputPort("xdot_Th", 3)
        self._cues = self.DeclareVectorInputPort("cues", 2)
        # State: anchor a (3), push P (1), done (1), pushing (1).
        self._state = self.DeclareDiscreteState(6)
        self._parameters = np.array([config.period, target_depth, config.grip_follow_time,
                                     config.preferred_speed, config.push_gain,
                                     config.force_limit, config.fade_time])
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareStateOutputPort("state", self._state)
        self.DeclareVectorOutputPort("pushing", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._state).value()[5]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("push", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._state).value()[3]), {self.xd_ticket()})

    def _initialize(self, context, discrete_state):
        # The hand grasps the handle where it is, without preload.
        discrete_state.set_value(self._state, np.concatenate([self._x.Eval(context),
                                                              np.zeros(3)]))

    def _update(self, context, discrete_state):
        attending, depth = self._cues.Eval(context)
        discrete_state.set_value(self._state, _intent_step(
            context.get_discrete_state(self._state).value(), self._x.Eval(context),
            self._xdot.Eval(context)[2], attending, depth, self._parameters))


@njit(cache=True)
def _intent_step(s, x, zdot, attending, depth, prm):
    """One period of the intent state [anchor (3), push, done, pushing] (module docstring);
    ``prm`` = [period, target depth, grip_follow_time, preferred_speed, push_gain,
    force_limit, fade_time]."""
    dt, target_depth, follow, v_pref, gain, limit, fade = prm
    out = np.empty(6)
    done = 1.0 if depth >= target_depth else s[4]
    pushing = attending > 0.5 and done == 0.0
    k = min(dt / follow, 1.0)
    for i in range(3):
        out[i] = s[i] + (x[i] - s[i]) * k
    push = s[3]
    if pushing:
        push = min(max(push + gain * (v_pref - zdot) * dt, 0.0), limit)
    else:
        push = max(push - limit * dt / fade, 0.0)
    out[3], out[4], out[5] = push, done, 1.0 if pushing else 0.0
    return out


def grip_force_gain(config: HandConfig) -> np.ndarray:
    """The 3 x 12 matrix taking [intent state (6), x (3), xdot (3)] to the grip force
    f = K_g (a - x) - D_g xdot + P z_hat (N)."""
    K, D = config.grip_stiffness, config.grip_damping
    gain = np.zeros((3, 12))
    for i in range(3):
        gain[i, i], gain[i, 6 + i], gain[i, 9 + i] = K, -K, -D
    gain[2, 3] = 1.0  # the push, along the axis
    return gain


def tremor_force(config: HandConfig, seed: int, duration: float) -> np.ndarray | None:
    """The tremor force (3 x N, N, one column per hand period) of a run of ``duration`` s:
    unit white noise through the band-pass, scaled so its stationary RMS (discrete Lyapunov
    equation of the filter) is ``tremor_rms``; None without tremor."""
    if config.tremor_rms == 0.0:
        return None
    b, a = scipy.signal.butter(2, config.tremor_band, btype="bandpass", fs=1.0 / config.period)
    A, B, C, D = scipy.signal.tf2ss(b, a)
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ B.T)
    std = float(np.sqrt((C @ P @ C.T + D @ D.T)[0, 0]))
    noise = gaussian(seed, TREMOR, 3, config.period, duration)
    return scipy.signal.lfilter(b, a, noise, axis=1) * (config.tremor_rms / std)


class SurgeonHand(Diagram):
    """The simulated participant's hand (a small Diagram).

    Input ports: ``x_Th`` (3, m), ``xdot_Th`` (3, m/s) of the handle; ``attending`` (1, 1 or 0);
    ``depth`` (1, the drill depth the participant sees, m). Output ports: ``f_ext_Th`` (3, N) the
    hand force on the handle; ``pushing`` (1); ``push`` (1, N) its intent part.
    """

    def __init__(self, config: HandConfig, target_depth: float, seed: int = 0,
                 duration: float = 120.0):
        """``seed`` and ``duration`` (s, the longest run) draw the tremor."""
        super().__init__()
        builder = DiagramBuilder()
        intent = builder.AddNamedSystem("intent", HandIntent(config, target_depth))
        mux = builder.AddNamedSystem("cues_mux", Multiplexer([1, 1]))
        steps = int(round(config.reaction_delay / config.period))
        if steps > 0:
            delay = builder.AddNamedSystem("reaction_delay",
                                           DiscreteTimeDelay(config.period, steps, 2))
            builder.Connect(mux.get_output_port(), delay.get_input_port())
            builder.Connect(delay.get_output_port(), intent.GetInputPort("cues"))
        else:
            builder.Connect(mux.get_output_port(), intent.GetInputPort("cues"))
        builder.ExportInput(mux.get_input_port(0), "attending")
        builder.ExportInput(mux.get_input_port(1), "depth")
        builder.ExportInput(intent.GetInputPort("x_Th"), "x_Th")
        builder.ExportInput(intent.GetInputPort("xdot_Th"), "xdot_Th")
        # The grip force, a linear function of the intent state and the handle, in C++ (it is
        # read at every device step).
        grip_inputs = builder.AddNamedSystem("grip_inputs", Multiplexer([6, 3, 3]))
        grip = builder.AddNamedSystem("grip_force", MatrixGain(grip_force_gain(config)))
        builder.Connect(intent.GetOutputPort("state"), grip_inputs.get_input_port(0))
        builder.ConnectInput("x_Th", grip_inputs.get_input_port(1))
        builder.ConnectInput("xdot_Th", grip_inputs.get_input_port(2))
        builder.Connect(grip_inputs.get_output_port(), grip.get_input_port())
        tremor = tremor_force(config, seed, duration)
        if tremor is None:
            builder.ExportOutput(grip.get_output_port(), "f_ext_Th")
        else:
            source = builder.AddNamedSystem("tremor", held(tremor, config.period))
            adder = builder.AddNamedSystem("hand_force", Adder(2, 3))
            builder.Connect(source.get_output_port(), adder.get_input_port(0))
            builder.Connect(grip.get_output_port(), adder.get_input_port(1))
            builder.ExportOutput(adder.get_output_port(), "f_ext_Th")
        builder.ExportOutput(intent.GetOutputPort("pushing"), "pushing")
        builder.ExportOutput(intent.GetOutputPort("push"), "push")
        builder.BuildInto(self)
