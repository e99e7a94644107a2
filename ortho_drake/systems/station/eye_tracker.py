"""The simulated HoloLens 2 eye tracker: the station's ``gaze`` device in simulation.

Input: the participant's true eye state (``gaze/sample.py``: time, eye open, eye
position, head orientation, gaze direction in the room). Output: the sample the headset
reports, in the layout of the ``gaze.sample`` port: the head pose, and the gaze ray in the head
frame (origin at the eye, which is the head position here), with the tracker's two errors
(HoloLens 2 eye tracking: accuracy about 1.5 deg, ``EyeTrackerConfig``):

- accuracy: a bias that varies smoothly over the gaze direction (calibration error changes
  slowly across the visual field): for each of two axes normal to the gaze, a sum of three
  sines of the direction with random wave vectors (normal, 2 rad^-1) and phases, scaled to an
  RMS of ``accuracy``;
- precision: per-sample Gaussian noise of RMS ``precision`` per axis.

A closed eye (blink) gives an invalid sample. The random parts are drawn from the scenario's
seed: the bias field once, the precision noise of sample k from a generator seeded with
(seed, stream, k), so a sample's noise depends on nothing but its index. The output is a function of
the input alone, so the sample appears at the instant the eye state does.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import EyeTrackerConfig
from ortho_drake.gaze.gaze_behavior import perturb
from ortho_drake.gaze.sample import (
    EYE_STATE_SIZE,
    GAZE_SAMPLE_SIZE,
    make_sample,
    placeholder_sample,
    sample_period,
)

_BIAS_STREAM, _NOISE_STREAM = 101, 102  # sub-streams of the seed


class TrackerError:
    """The tracker's accuracy field and precision noise (see the module docstring)."""

    def __init__(self, config: EyeTrackerConfig, seed: int):
        self.config = config
        self.seed = seed
        rng = np.random.default_rng([seed, _BIAS_STREAM])
        self.bias_k = rng.normal(0.0, 2.0, (2, 3, 3))  # wave vectors, rad^-1
        self.bias_phase = rng.uniform(0, 2 * math.pi, (2, 3))
        # Each axis' bias is a sum of 3 unit sines (variance 3/2): RMS `accuracy` over both.
        self.bias_amp = math.radians(config.accuracy) / math.sqrt(2.0) * math.sqrt(2.0 / 3.0)

    def bias(self, d: np.ndarray) -> tuple[float, float]:
        """The accuracy error (rad, about two axes normal to d) for the gaze direction d."""
        return tuple(self.bias_amp * float(np.sum(np.sin(self.bias_k[i] @ d
                                                         + self.bias_phase[i])))
                     for i in range(2))

    def noise(self, index: int) -> tuple[float, float]:
        """The precision noise (rad) of sample ``index``."""
        rng = np.random.default_rng([self.seed, _NOISE_STREAM, index])
        sd = math.radians(self.config.precision)
        return float(rng.normal(0.0, sd)), float(rng.normal(0.0, sd))

    def measure(self, d: np.ndarray, index: int) -> np.ndarray:
        """The direction the tracker reports for the true direction d (unit, room frame)."""
        b = self.bias(d)
        n = self.noise(index)
        return perturb(perturb(d, b[0], b[1]), n[0], n[1])


class EyeTracker(LeafSystem):
    """Input ``eye`` (``EYE_STATE_SIZE``). Output ``sample`` (``GAZE_SAMPLE_SIZE``): the
    headset's sample of that eye state (the placeholder before the first one)."""

    def __init__(self, config: EyeTrackerConfig, seed: int):
        super().__init__()
        self.error = TrackerError(config, seed)
        self.period = sample_period(config.rate)
        self._eye = self.DeclareVectorInputPort("eye", EYE_STATE_SIZE)
        # A function of the eye state alone: recomputed when the eye state changes (30 Hz), not
        # at every simulator step.
        self.DeclareVectorOutputPort("sample", GAZE_SAMPLE_SIZE, self._calc,
                                     {self._eye.ticket()})

    def measure(self, eye: np.ndarray) -> np.ndarray:
        """The sample for one eye state."""
        t = float(eye[0])
        if t < 0.0:
            return placeholder_sample()
        R_head = RotationMatrix(Quaternion(eye[5:9] / np.linalg.norm(eye[5:9])))
        d = self.error.measure(eye[9:12], int(round(t / self.period)))
        return make_sample(t, eye[1] > 0.5, eye[2:5], R_head, np.zeros(3),
                           R_head.inverse() @ d)

    def _calc(self, context, output):
        output.SetFromVector(self.measure(self._eye.Eval(context)))
