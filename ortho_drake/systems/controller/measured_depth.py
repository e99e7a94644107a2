"""The drill's depth along the plan as the controller measures it: the tip of its kinematic
model of the arm (the compiled DH chain, ``ortho_drake/robot/ur5_fk.py``) at the measured joints, in
the robot task frame T. On real hardware this is what the AR display can show the surgeon and
what tells that the hole is done; in simulation it equals the world's ``truth.depth`` up to the
arm's model (the same DH table)."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from ortho_drake.robot.ur5_fk import tip_state


class MeasuredDepth(LeafSystem):
    """Input ``q`` (6, rad). Output ``depth`` (1, m): z of the drill tip in T (``X_WT``)."""

    def __init__(self, X_WT: RigidTransform):
        super().__init__()
        X_TW = X_WT.inverse()
        self._z_T = X_TW.rotation().matrix()[2].copy()
        self._z_0 = float(X_TW.translation()[2])
        self._q = self.DeclareVectorInputPort("q", 6)
        self.DeclareVectorOutputPort("depth", 1, self._calc, {self._q.ticket()})

    def depth(self, q: np.ndarray) -> float:
        p_W = tip_state(np.asarray(q, float), np.zeros(6))[0]
        return float(self._z_T @ p_W + self._z_0)

    def _calc(self, context, output):
        output.SetAtIndex(0, self.depth(self._q.Eval(context)))
