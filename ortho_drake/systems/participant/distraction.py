"""The distraction phase of the protocol (paper Sec. IV.A): mental arithmetic for 20 s.

``DistractionSchedule`` starts the phase when the drill depth reaches
``ProtocolConfig.distraction_depth`` (onset "depth", mid-hole by default) or at
``distraction_start`` (onset "time"), and ends it ``distraction_duration`` later; it happens
once per trial. Outputs ``attending`` (1 outside the phase, 0 during it; the simulated hand's
cue) and ``distracted`` (its complement; the simulated gaze's cue).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import ProtocolConfig

PERIOD = 0.01  # s: the phase starts within 10 ms of its cue


class DistractionSchedule(LeafSystem):
    """Input ``depth`` (1, m). Outputs ``attending`` (1) and ``distracted`` (1)."""

    def __init__(self, protocol: ProtocolConfig):
        super().__init__()
        self.protocol = protocol
        self._depth = self.DeclareVectorInputPort("depth", 1)
        # [onset time (inf until it starts), distracted]
        self._state = self.DeclareDiscreteState(np.array([np.inf, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD, 0.0, self._update)
        self.DeclareVectorOutputPort("attending", 1, lambda c, o: o.SetAtIndex(
            0, 1.0 - c.get_discrete_state(self._state).value()[1]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("distracted", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._state).value()[1]), {self.xd_ticket()})

    def _update(self, context, discrete_state):
        p = self.protocol
        onset, _ = context.get_discrete_state(self._state).value()
        t = context.get_time()
        if p.distraction_duration > 0.0 and np.isinf(onset):
            started = (t >= p.distraction_start if p.distraction_onset == "time"
                       else self._depth.Eval(context)[0] >= p.distraction_depth)
            if started:
                onset = t
        distracted = float(onset <= t < onset + p.distraction_duration)
        discrete_state.set_value(self._state, [onset, distracted])
