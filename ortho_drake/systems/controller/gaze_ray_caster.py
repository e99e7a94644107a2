"""The gaze ray caster: a headset sample to the point looked at and the object there.

``GazeRayCaster`` transforms the sample's ray to the room (origin p_RHead + R_RHead o_Head,
direction R_RHead d_Head; ``gaze/sample.py``), casts it against the scene
(``ortho_drake/gaze/scene.py``) with the AR drill at the handle, and outputs the gaze point, the
label of the object hit (``NONE`` = -1 for a miss) and the sample's validity. An invalid sample
stays invalid and is not cast. A sample marked valid whose quaternion or direction is not
finite, or has zero length, raises ValueError naming it.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.gaze.sample import GAZE_SAMPLE_SIZE, sample_ray
from ortho_drake.gaze.scene import NONE, GazeScene

_IDLE = np.r_[-np.inf, 0.0, NONE, np.full(6, np.nan)]


class GazeRayCaster(LeafSystem):
    """Input ports: ``sample`` (15, ``gaze/sample.py``), ``x_Th`` (3, handle position, places
    the AR drill).
    Output ``gaze`` (9): [timestamp, valid, label, p_R (3, gaze point; NaN on a miss or when
    invalid), d_R (3, unit gaze direction in the room; NaN when invalid)].

    The input is polled at ``poll_rate``; a sample with a new timestamp is cast once, with the
    AR drill where the handle is at that poll, and the result is held in the discrete state
    until the next sample (so the cast is part of the run's state, the same however often
    and by whom the output is read). Before the first sample the output is stamped -inf.
    """

    def __init__(self, scene: GazeScene, poll_rate: float):
        super().__init__()
        self.scene = scene
        self._sample = self.DeclareVectorInputPort("sample", GAZE_SAMPLE_SIZE)
        self._x = self.DeclareVectorInputPort("x_Th", 3)
        self._gaze = self.DeclareDiscreteState(_IDLE)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / poll_rate, 0.0, self._poll)
        self.DeclareStateOutputPort("gaze", self._gaze)

    def cast(self, sample: np.ndarray, x_Th: np.ndarray) -> np.ndarray:
        nan3 = np.full(3, np.nan)
        if sample[1] < 0.5:
            return np.concatenate([[sample[0], 0.0, NONE], nan3, nan3])
        origin, direction = sample_ray(sample)
        point, label = self.scene.cast(origin, direction, x_Th)
        return np.concatenate([[sample[0], 1.0, label], nan3 if point is None else point,
                               direction])

    def _poll(self, context, discrete_state):
        sample = self._sample.Eval(context)
        if sample[0] != context.get_discrete_state(self._gaze).value()[0]:
            discrete_state.set_value(self._gaze, self.cast(sample, self._x.Eval(context)))
