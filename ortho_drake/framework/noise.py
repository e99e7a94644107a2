"""Noise drawn from the scenario's seed before the run, played back by Drake's C++.

A ``RandomSource`` draws at run time through unrestricted updates, which make the Simulator
copy the whole state at every one of its samples. Here the samples are drawn when the Diagram
is built, from ``numpy.random.default_rng([seed, stream])`` (each noise its own stream, so
adding one changes no other), and a ``TrajectorySource`` holds sample k on
[k period, (k + 1) period) — a zero-order hold, in C++ — for the whole run and the last sample
after it.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

# The streams of the seed the project's noises draw from.
FT_NOISE, TREMOR = 201, 202


def gaussian(seed: int, stream: int, size: int, period: float, duration: float) -> np.ndarray:
    """Unit Gaussian samples (size x N) for a run of ``duration`` s at ``period``."""
    count = int(np.ceil(duration / period)) + 2
    return np.random.default_rng([seed, stream]).standard_normal((count, size)).T


def held(samples: np.ndarray, period: float) -> TrajectorySource:
    """A source holding column k of ``samples`` from k ``period`` on."""
    times = np.arange(samples.shape[1]) * period
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, samples))
