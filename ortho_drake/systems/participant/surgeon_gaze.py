"""The simulated participant's eyes as a Drake system (the participant's half of the gaze).

``SurgeonGaze`` evaluates the participant's ``GazeBehavior`` (ortho_drake/gaze/gaze_behavior.py) at
each sample instant of the headset (``EyeTrackerConfig.rate``, on the 1 ms grid) and holds
the true eye state and the ground truth of that instant. The simulated headset in the station
(``systems/station/eye_tracker.py``) turns the eye state into the sample it reports.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import Scenario
from ortho_drake.framework.shared_state import SharedHandle
from ortho_drake.gaze.gaze_behavior import TRUTH_BLINK, GazeBehavior
from ortho_drake.gaze.sample import EYE_STATE_SIZE, sample_period
from ortho_drake.gaze.scene import GazeScene


class SurgeonGaze(LeafSystem):
    """Input ports ``distracted`` (1, 1 during the distraction phase) and ``x_Th`` (3, handle,
    where the AR drill is). Outputs ``eye`` (``EYE_STATE_SIZE``, the true eye state, held
    between samples) and ``truth`` (4): [timestamp, class, target label, target is a surgery
    object]. Before the first sample (t = 0) both are stamped -1 s, the eye closed."""

    def __init__(self, scenario: Scenario, scene: GazeScene, seed: int | None = None):
        super().__init__()
        self.scenario = scenario
        self.scene = scene
        self.seed = scenario.seed if seed is None else seed
        self.period = sample_period(scenario.eye_tracker.rate)
        self._distracted = self.DeclareVectorInputPort("distracted", 1)
        self._x = self.DeclareVectorInputPort("x_Th", 3)
        self._behavior = self.DeclareAbstractState(AbstractValue.Make(SharedHandle()))
        placeholder = np.zeros(EYE_STATE_SIZE)
        placeholder[0], placeholder[5], placeholder[11] = -1.0, 1.0, 1.0
        self._eye = self.DeclareDiscreteState(placeholder)
        self._truth = self.DeclareDiscreteState(np.array([-1.0, TRUTH_BLINK, -1.0, 0.0]))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._reset)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("eye", self._eye)
        self.DeclareStateOutputPort("truth", self._truth)

    def _reset(self, context, state):
        state.get_mutable_abstract_state(self._behavior).set_value(
            SharedHandle(GazeBehavior(self.scenario, self.scene, self.seed)))

    def _update(self, context, discrete_state):
        behavior = context.get_abstract_state(self._behavior).get_value().obj
        eye, truth = behavior.sample(context.get_time(),
                                     self._distracted.Eval(context)[0] > 0.5,
                                     self._x.Eval(context))
        discrete_state.set_value(self._eye, eye)
        discrete_state.set_value(self._truth, truth)
