"""The simulated headset: its accuracy and precision errors, blinks, and the sample layout."""

import math

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from ortho_drake.config.scenario import EyeTrackerConfig
from ortho_drake.gaze.sample import sample_ray
from ortho_drake.systems.station.eye_tracker import EyeTracker, TrackerError


def _angle_deg(a, b) -> float:
    return math.degrees(math.acos(min(1.0, float(a @ b) / np.linalg.norm(a) / np.linalg.norm(b))))


def test_accuracy_error_has_the_configured_rms_and_is_smooth_over_directions():
    config = EyeTrackerConfig(accuracy=1.5, precision=0.0)
    rng = np.random.default_rng(0)
    errors, neighbours = [], []
    for seed in range(200):
        error = TrackerError(config, seed)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        errors.append(_angle_deg(error.measure(d, 0), d))
        # 1 degree away the bias is nearly the same (calibration error varies slowly).
        e = np.cross(d, [0.0, 0.0, 1.0])
        d2 = d + math.radians(1.0) * e / np.linalg.norm(e)
        d2 /= np.linalg.norm(d2)
        neighbours.append(np.linalg.norm(np.subtract(error.bias(d), error.bias(d2))))
    assert math.sqrt(np.mean(np.square(errors))) == pytest.approx(1.5, rel=0.15)
    assert math.degrees(max(neighbours)) < 0.2


def test_precision_noise_has_the_configured_rms_per_axis_and_depends_on_the_sample_only():
    error = TrackerError(EyeTrackerConfig(accuracy=0.0, precision=0.15), seed=3)
    noise = np.array([error.noise(k) for k in range(4000)])
    np.testing.assert_allclose(np.sqrt(np.mean(noise**2, axis=0)), math.radians(0.15),
                               rtol=0.05)
    assert error.noise(17) == error.noise(17) != error.noise(18)
    assert TrackerError(EyeTrackerConfig(), seed=4).noise(17) != error.noise(17)


def test_sample_reports_the_head_pose_the_ray_and_blinks_as_invalid():
    tracker = EyeTracker(EyeTrackerConfig(accuracy=0.0, precision=0.0), seed=0)
    q = RollPitchYaw(0.1, -0.2, 0.4).ToQuaternion()
    eye_position = np.array([0.0, -0.5, 1.45])
    d = np.array([0.1, 0.9, -0.4]) / np.linalg.norm([0.1, 0.9, -0.4])
    eye = np.r_[0.5, 1.0, eye_position, q.w(), q.x(), q.y(), q.z(), d]
    sample = tracker.measure(eye)
    assert sample[0] == 0.5 and sample[1] == 1.0
    origin, direction = sample_ray(sample)  # back in the room: the true ray, no error
    np.testing.assert_allclose(origin, eye_position, atol=1e-15)
    np.testing.assert_allclose(direction, d, atol=1e-12)
    eye[1] = 0.0  # the eye closed
    assert tracker.measure(eye)[1] == 0.0
    eye[0] = -1.0  # before the first sample: the placeholder
    assert tracker.measure(eye)[0] == -1.0 and tracker.measure(eye)[1] == 0.0
