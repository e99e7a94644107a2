"""Registering the headset's world A to the room R through the haptic handle.

The HoloLens 2 knows where the wearer's fingertip is in its own world A (hl2ss's spatial input,
``hardware/hl2ss_si.py``); the project knows where the omega.3's handle is in the room R (the
device base ``scene.p_RH``, ``rpy_RH`` and the handle's position in T_h). Touching the handle
with the index fingertip at several positions pairs the two, and the rigid transform X_RA that
best maps the fingertips onto the handle (least squares: ``patient/registration.py``, as for
the CT fiducials) is what the gaze driver and the AR overlay need (``hardware.gaze``'s
``p_RA``, ``rpy_RA``). The fiducial registration error (FRE) is the RMS distance left.

Procedure (``ortho-drake register-headset``): at least ``MIN_POINTS`` handle positions spread
over the workspace, not on one line (the further apart, the better the rotation); at each,
the same spot of the handle touched with the same fingertip, held still for the hold. The
hand joint hl2ss reports is inside the fingertip, a few mm from the skin: that constant
offset moves the registration by as much, and the FRE does not show it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from ortho_drake.patient.registration import Registration, RegistrationError, register_fiducials

MIN_POINTS = 4


def check_point_count(count: int) -> None:
    """RegistrationError unless ``count`` handle positions are enough (``MIN_POINTS``)."""
    if count < MIN_POINTS:
        raise RegistrationError(f"{count} handle positions: registering the headset needs at "
                                f"least {MIN_POINTS}, spread out and not on one line")


def register_headset(handle_R, fingertip_A) -> Registration:
    """X_RA (as ``Registration.X_WV``: the fingertips in A onto the handle in R), its FRE and
    each point's residual, from paired points (N x 3 each, m, N >= ``MIN_POINTS``)."""
    handle_R, fingertip_A = np.asarray(handle_R, float), np.asarray(fingertip_A, float)
    check_point_count(len(handle_R))
    return register_fiducials(fingertip_A, handle_R, collinear_tolerance=0.01,
                              names=("the fingertip positions", "the handle positions"))


def scenario_lines(X_RA: RigidTransform) -> str:
    """The ``hardware.gaze`` fields that hold X_RA, as YAML lines."""
    p = X_RA.translation()
    rpy = RollPitchYaw(X_RA.rotation()).vector()
    return (f"p_RA: [{p[0]:.5f}, {p[1]:.5f}, {p[2]:.5f}]\n"
            f"rpy_RA: [{rpy[0]:.6f}, {rpy[1]:.6f}, {rpy[2]:.6f}]\n")


def load_handle_positions(path: Path) -> np.ndarray:
    """Handle positions x_Th (m, in T_h) from a CSV file of x, y, z rows ('#' comments)."""
    try:
        points = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as e:
        raise RegistrationError(f"{path}: cannot read handle positions ({e}); expected rows "
                                "of x, y, z in metres in the haptic task frame T_h") from None
    if points.shape[1] != 3:
        raise RegistrationError(f"{path}: rows of {points.shape[1]} values; expected x, y, z "
                                "(m, T_h)")
    if np.abs(points).max() > 0.2:
        raise RegistrationError(f"{path}: a handle position {np.abs(points).max():g} m from "
                                "the handle's home, beyond the omega.3's reach (0.08 m): are "
                                "they in metres?")
    return points
