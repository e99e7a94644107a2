"""The plan's frame: the rotation whose z is the planned drilling direction.

One function for the task geometry, the plan check and the CT's density along the plan, so
that the three agree on x and y about the axis.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RotationMatrix


def plan_rotation(d_V) -> RotationMatrix:
    """R_VT with z along the planned direction; x is V's x (or y, if the plan is along x)
    with its component along the plan removed."""
    z = np.asarray(d_V, dtype=float)
    z = z / np.linalg.norm(z)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    return RotationMatrix(np.column_stack([x, np.cross(z, x), z]))
