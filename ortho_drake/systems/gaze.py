"""The eye tracker's sample and the gaze ray caster.

A gaze sample is one vector port of ``GAZE_SAMPLE_SIZE`` = 15 numbers, as the headset gives it
(the same layout as a row of the replay CSV, see ``systems/gaze_replay.py``):

    [timestamp (s), valid (0/1), p_RHead (3, m), q_RHead (4, w x y z), o_Head (3, m),
     d_Head (3)]

the head pose in the room R, and the gaze ray in the head frame: origin (the eye position) and
direction. The paper's headset gives the gaze orientation as a quaternion q_HeadGaze in the head
frame; :func:`direction_from_quaternion` turns it into d_Head (the gaze frame's +z).

``GazeRayCaster`` transforms the ray to the room (origin p_RHead + R_RHead o_Head, direction
R_RHead d_Head), casts it against the scene (``ortho_drake/scene.py``) with the AR drill at the
handle, and outputs the gaze point, the label of the object hit (``NONE`` = -1 for a miss) and
the sample's validity. An invalid sample stays invalid and is not cast. A sample marked valid
whose quaternion or direction is not finite, or has zero length, raises ValueError naming it.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.scene import NONE, GazeScene

GAZE_SAMPLE_SIZE = 15
GAZE_FIELDS = ("timestamp", "valid", "px", "py", "pz", "qw", "qx", "qy", "qz",
               "ox", "oy", "oz", "dx", "dy", "dz")


def direction_from_quaternion(q_wxyz) -> np.ndarray:
    """Gaze direction in the head frame from the gaze orientation quaternion (+z of the gaze
    frame); raises on a non-finite or zero quaternion."""
    q = np.asarray(q_wxyz, dtype=float)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n == 0.0:
        raise ValueError(f"gaze quaternion {q} is not a rotation (norm {n})")
    return RotationMatrix(Quaternion(q / n)).col(2)


def make_sample(t: float, valid: bool, p_RHead, R_RHead: RotationMatrix, o_Head,
                d_Head) -> np.ndarray:
    """A gaze sample vector from its parts."""
    q = R_RHead.ToQuaternion()
    return np.concatenate([[t, float(valid)], p_RHead, [q.w(), q.x(), q.y(), q.z()], o_Head,
                           d_Head])


def sample_ray(sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin and unit direction of a valid sample's gaze ray in the room; raises ValueError
    (naming the timestamp) for a bad quaternion or direction."""
    t = sample[0]
    q = sample[5:9]
    nq = float(np.linalg.norm(q))
    if not math.isfinite(nq) or nq == 0.0:
        raise ValueError(f"gaze sample at t = {t}: head quaternion {q} is not a rotation")
    d = sample[12:15]
    nd = float(np.linalg.norm(d))
    if not math.isfinite(nd) or nd == 0.0:
        raise ValueError(f"gaze sample at t = {t}: gaze direction {d} has no length")
    if not np.all(np.isfinite(sample[2:5])) or not np.all(np.isfinite(sample[9:12])):
        raise ValueError(f"gaze sample at t = {t}: non-finite head or eye position")
    R = RotationMatrix(Quaternion(q / nq)).matrix()
    return sample[2:5] + R @ sample[9:12], R @ (d / nd)


class GazeRayCaster(LeafSystem):
    """Input ports: ``gaze_sample`` (15), ``x_T`` (3, handle position, places the AR drill).
    Output ``gaze`` (9): [timestamp, valid, label, p_R (3, gaze point; NaN on a miss or when
    invalid), d_R (3, unit gaze direction in the room; NaN when invalid)].

    Computed when a new sample arrives (a new timestamp); the last result is reused otherwise.
    """

    def __init__(self, scene: GazeScene):
        super().__init__()
        self.scene = scene
        self._sample = self.DeclareVectorInputPort("gaze_sample", GAZE_SAMPLE_SIZE)
        self._x = self.DeclareVectorInputPort("x_T", 3)
        self._last: tuple[float, np.ndarray] | None = None
        self.DeclareVectorOutputPort("gaze", 9, self._calc)

    def cast(self, sample: np.ndarray, x_T: np.ndarray) -> np.ndarray:
        nan3 = np.full(3, np.nan)
        if sample[1] < 0.5:
            return np.concatenate([[sample[0], 0.0, NONE], nan3, nan3])
        origin, direction = sample_ray(sample)
        point, label = self.scene.cast(origin, direction, x_T)
        return np.concatenate([[sample[0], 1.0, label], nan3 if point is None else point,
                               direction])

    def _calc(self, context, output):
        sample = self._sample.Eval(context)
        if self._last is None or self._last[0] != sample[0]:
            self._last = (sample[0], self.cast(sample, self._x.Eval(context)))
        output.SetFromVector(self._last[1])
