"""Meshcat controls that let the person at the browser act as the surgeon.

- ``MeshcatPush``: the slider "push along the axis (N)", a force on the handle down the
  drilling axis.
- ``MeshcatDistraction``: the buttons "start distraction" and "end distraction", which drive
  the same ``attending`` / ``distracted`` outputs as the protocol's ``DistractionSchedule``
  (the simulated hand lets go and the simulated gaze looks away while distracted).
- ``MeshcatReset``: the button "reset safety", the operator's reset of the safety
  supervisor's latched faults (systems/controller/safety.py).
- ``MeshcatSetting``: one button per setting ("setting: robot", "setting: human",
  "setting: shared", ...) choosing which ``w`` source drives the station.

The buttons are read once per ``PERIOD`` in a discrete update, so a click takes effect within
10 ms of simulated time, and a run's state only changes through its context. Building another
interactive trial on the same Meshcat replaces the controls (the slider back at 0, clicks made
before the new run ignored).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import LeafSystem

PERIOD = 0.01  # s: how often the buttons are polled


class MeshcatPush(LeafSystem):
    """Output ``f_push_Th`` (3, N): the value of the slider "push along the axis (N)", along
    +z of the task frame (down the drilling axis)."""

    SLIDER = "push along the axis (N)"

    def __init__(self, meshcat: Meshcat, max_force: float = 12.0):
        super().__init__()
        self.meshcat = meshcat
        if self.SLIDER in meshcat.GetSliderNames():  # a trial built before on this Meshcat
            meshcat.DeleteSlider(self.SLIDER)
        meshcat.AddSlider(self.SLIDER, -max_force, max_force, 0.1, 0.0)
        self.DeclareVectorOutputPort("f_push_Th", 3, self._calc, {self.time_ticket()})

    def _calc(self, context, output):
        output.SetFromVector([0.0, 0.0, self.meshcat.GetSliderValue(self.SLIDER)])


class MeshcatDistraction(LeafSystem):
    """Outputs ``attending`` (1) and ``distracted`` (1, its complement), toggled by the buttons
    ``START`` and ``END``; a run starts attending. Clicks made before the run are ignored."""

    START, END = "start distraction", "end distraction"

    def __init__(self, meshcat: Meshcat):
        super().__init__()
        self.meshcat = meshcat
        for name in (self.START, self.END):
            meshcat.AddButton(name)
        # [start clicks seen, end clicks seen, distracted]
        self._state = self.DeclareDiscreteState(3)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD, 0.0, self._poll)
        self.DeclareVectorOutputPort("attending", 1, lambda c, o: o.SetAtIndex(
            0, 1.0 - c.get_discrete_state(self._state).value()[2]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("distracted", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._state).value()[2]), {self.xd_ticket()})

    def _clicks(self) -> tuple[int, int]:
        return self.meshcat.GetButtonClicks(self.START), self.meshcat.GetButtonClicks(self.END)

    def _initialize(self, context, discrete_state):
        discrete_state.set_value(self._state, [*self._clicks(), 0.0])

    def _poll(self, context, discrete_state):
        seen_start, seen_end, distracted = context.get_discrete_state(self._state).value()
        start, end = self._clicks()
        if end > seen_end:  # "end" wins when both were clicked within one poll
            distracted = 0.0
        elif start > seen_start:
            distracted = 1.0
        discrete_state.set_value(self._state, [start, end, distracted])


class MeshcatSetting(LeafSystem):
    """Inputs ``w_<name>`` (1) for each setting name; output ``w`` (1): the input of the
    setting chosen last with the button "setting: <name>" (``initial`` until one is clicked),
    and ``setting`` (1): that setting's index in ``names``."""

    def __init__(self, meshcat: Meshcat, names: list[str], initial: str):
        super().__init__()
        if initial not in names:
            raise ValueError(f"MeshcatSetting: initial setting {initial!r} is not one of "
                             f"{names}")
        self.meshcat = meshcat
        self.names = list(names)
        self.buttons = [f"setting: {name}" for name in names]
        for button in self.buttons:
            meshcat.AddButton(button)
        self._inputs = [self.DeclareVectorInputPort(f"w_{name}", 1) for name in names]
        # [chosen index, clicks seen per button...]
        self._state = self.DeclareDiscreteState(1 + len(names))
        self._initial = self.names.index(initial)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD, 0.0, self._poll)
        self.DeclareVectorOutputPort("w", 1, self._calc_w)
        self.DeclareVectorOutputPort("setting", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._state).value()[0]), {self.xd_ticket()})

    def _clicks(self) -> np.ndarray:
        return np.array([self.meshcat.GetButtonClicks(b) for b in self.buttons], float)

    def _initialize(self, context, discrete_state):
        discrete_state.set_value(self._state, np.r_[self._initial, self._clicks()])

    def _poll(self, context, discrete_state):
        state = context.get_discrete_state(self._state).value()
        clicks = self._clicks()
        chosen = state[0]
        clicked = np.flatnonzero(clicks > state[1:])
        if clicked.size:
            chosen = clicked[-1]
        discrete_state.set_value(self._state, np.r_[chosen, clicks])

    def _calc_w(self, context, output):
        chosen = int(context.get_discrete_state(self._state).value()[0])
        output.SetFromVector(self._inputs[chosen].Eval(context))


class MeshcatReset(LeafSystem):
    """Output ``reset`` (1): 1 for one poll period after each click of "reset safety" (as the
    operator console's ``operator.reset`` pulse), else 0. ``period``: the poll period; a
    trial gives the longer of ``PERIOD`` and the supervisor's ``safety.period``, so that the
    pulse spans one of the supervisor's ticks and no click is missed."""

    BUTTON = "reset safety"

    def __init__(self, meshcat: Meshcat, period: float = PERIOD):
        super().__init__()
        self.meshcat = meshcat
        meshcat.AddButton(self.BUTTON)
        self._state = self.DeclareDiscreteState(2)  # [clicks seen, pulse]
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclareVectorOutputPort("reset", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._state).value()[1]), {self.xd_ticket()})

    def _initialize(self, context, discrete_state):
        discrete_state.set_value(self._state, [self.meshcat.GetButtonClicks(self.BUTTON), 0.0])

    def _poll(self, context, discrete_state):
        seen = context.get_discrete_state(self._state).value()[0]
        clicks = self.meshcat.GetButtonClicks(self.BUTTON)
        discrete_state.set_value(self._state, [clicks, 1.0 if clicks > seen else 0.0])
