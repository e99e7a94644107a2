"""Fiducial registration of the CT frame to the robot base (ortho_drake/patient/registration.py)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ortho_drake.patient.registration import RegistrationError, register_fiducials

X_TRUE = RigidTransform(RollPitchYaw(0.3, -1.1, 2.4), [0.42, 0.12, 0.05])
FIDUCIALS_V = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.01], [0.0, 0.05, -0.02],
                        [-0.03, 0.02, 0.03], [0.02, -0.04, 0.0]])


def _measured(points):
    return np.array([X_TRUE @ p for p in points])


def test_exact_points_recover_the_transform():
    r = register_fiducials(FIDUCIALS_V, _measured(FIDUCIALS_V))
    assert np.max(np.abs(r.X_WV.GetAsMatrix4() - X_TRUE.GetAsMatrix4())) < 1e-9
    assert r.fre < 1e-9
    r3 = register_fiducials(FIDUCIALS_V[:3], _measured(FIDUCIALS_V[:3]))  # three suffice
    assert np.max(np.abs(r3.X_WV.GetAsMatrix4() - X_TRUE.GetAsMatrix4())) < 1e-9


def test_noisy_points_report_the_rms_residual_as_fre():
    rng = np.random.default_rng(0)
    noisy = _measured(FIDUCIALS_V) + rng.normal(0.0, 0.5e-3, FIDUCIALS_V.shape)
    r = register_fiducials(FIDUCIALS_V, noisy)
    mapped = np.array([r.X_WV @ p for p in FIDUCIALS_V])
    np.testing.assert_allclose(r.residuals, np.linalg.norm(mapped - noisy, axis=1))
    assert r.fre == pytest.approx(np.sqrt(np.mean(r.residuals ** 2)))
    # Least squares: 5 points, 6 degrees of freedom fitted, so FRE ~ sigma sqrt(3 (N-2) / N)
    # for 3-D noise sigma per axis; and below the error the true transform leaves.
    true_rms = np.sqrt(np.mean(np.sum((_measured(FIDUCIALS_V) - noisy) ** 2, axis=1)))
    assert 0.2e-3 < r.fre < true_rms
    assert np.linalg.norm(r.X_WV.translation() - X_TRUE.translation()) < 2e-3


@pytest.mark.parametrize("p_V, p_W, message", [
    (FIDUCIALS_V[:2], FIDUCIALS_V[:2], r"2 fiducials: a rigid registration needs at least 3"),
    ([[0, 0, 0], [0.01, 0.01, 0], [0.02, 0.02, 0], [0.05, 0.05, 0]], np.zeros((4, 3)),
     r"fiducials_V are collinear: they spread 0.00 mm off their best line \(at least 1.00 mm"),
    (FIDUCIALS_V, FIDUCIALS_V[:4], r"fiducials_V has 5 points, fiducials_W 4"),
    (FIDUCIALS_V[:, :2], FIDUCIALS_V, r"fiducials_V: expected N x 3 points, got shape \(5, 2\)"),
    (FIDUCIALS_V, np.where(np.arange(15).reshape(5, 3) == 7, np.nan, 0.0),
     r"fiducials_W: point 2 is not finite"),
])
def test_bad_fiducials_say_what_is_wrong(p_V, p_W, message):
    with pytest.raises(RegistrationError, match=message):
        register_fiducials(p_V, p_W)
