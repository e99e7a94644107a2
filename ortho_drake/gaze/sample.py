"""The eye tracker's sample: the layout of the ``gaze.sample`` port, and the eye state behind it.

A gaze sample is one vector port of ``GAZE_SAMPLE_SIZE`` = 15 numbers, as the headset gives it
(the same layout as a row of the replay CSV, see ``systems/station/gaze_replay.py``):

    [timestamp (s), valid (0/1), p_RHead (3, m), q_RHead (4, w x y z), o_Head (3, m),
     d_Head (3)]

the head pose in the room R, and the gaze ray in the head frame: origin (the eye position) and
direction. The paper's headset gives the gaze orientation as a quaternion q_HeadGaze in the head
frame; :func:`direction_from_quaternion` turns it into d_Head (the gaze frame's +z).

A simulated participant's eyes (``systems/participant/surgeon_gaze.py``) give the simulated headset
(``systems/station/eye_tracker.py``) an eye state of ``EYE_STATE_SIZE`` = 12 numbers, the truth the
tracker measures with its errors:

    [time (s), open (0/1: 0 during a blink), p_R_eye (3, m), q_RHead (4, w x y z),
     d_R (3, unit gaze direction in the room)]
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from ortho_drake.framework.ports import size

GAZE_FIELDS = ("timestamp", "valid", "px", "py", "pz", "qw", "qx", "qy", "qz",
               "ox", "oy", "oz", "dx", "dy", "dz")
GAZE_SAMPLE_SIZE = size("gaze.sample")
EYE_STATE_SIZE = size("participant.eye")
assert len(GAZE_FIELDS) == GAZE_SAMPLE_SIZE, "the sample's fields and the port contract differ"


def sample_period(rate: float) -> float:
    """The headset's sample period on the simulation's 1 ms grid: 1/rate rounded to whole
    milliseconds (30 Hz: 33 ms, 60 Hz: 17 ms, 90 Hz: 11 ms)."""
    return max(round(1000.0 / rate), 1) / 1000.0


def placeholder_sample() -> np.ndarray:
    """The sample a port holds before the first one: invalid, stamped -1 s."""
    sample = np.zeros(GAZE_SAMPLE_SIZE)
    sample[0], sample[5] = -1.0, 1.0
    return sample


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
