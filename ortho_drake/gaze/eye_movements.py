"""Synthetic eye-tracker recordings from published eye-movement statistics, with ground truth:
the evaluation data of the fixation segmenter, independent of the simulated surgeon
(``systems/participant/surgeon_gaze.py``, the model the segmenter was tuned with).

The eye is simulated at 1 kHz as gaze angles (azimuth, elevation, deg) and then sampled at the
tracker's rate with the tracker's noise. Events and the figures they follow:

- fixations: durations log-normal, median 250 ms, log-SD 0.45, 80-1500 ms (Rayner 1998,
  Psychol. Bull. 124(3): fixations 200-300 ms on average in reading and scene viewing, with a
  long right tail); inside them fixational drift (a random walk of 0.1 deg RMS per second,
  about the 0.1-0.2 deg drift excursions reported) and microsaccades at 1.5 per second of
  0.15-0.6 deg (Martinez-Conde et al. 2004, Nat. Rev. Neurosci. 5: 1-2 per second, mostly
  below 1 deg), which belong to the fixation;
- saccades: amplitude 1 deg + gamma(2, 3 deg), at most 30 deg (most saccades in free viewing
  are below 15 deg), duration from the main sequence D = 2.2 ms/deg x A + 21 ms (Carpenter
  1988, "Movements of the Eyes"), a minimum-jerk position profile (peak speed 1.875 A / D:
  about 300 deg/s at 5 deg, 450 deg/s at 10 deg, on the main sequence of Bahill et al. 1975);
- post-saccadic oscillations after every saccade: a damped 30 Hz oscillation along the saccade
  of 0.2-0.8 deg, lasting 25 ms (Nystrom & Holmqvist 2010, Behav. Res. Methods 42(1): PSOs of
  about 20-30 ms after most saccades);
- smooth pursuit: 4 % of the gaze shifts (about a tenth of the time) are pursuits of a
  target moving at 5-25 deg/s for 0.4-1.5 s (Lisberger et al. 1987, Annu. Rev. Neurosci. 10:
  pursuit tracks targets up to about 30 deg/s with gain near 1), the case of a drill moving
  down an AR path;
- blinks: Poisson, 15 per minute (Bentivoglio et al. 1997, Mov. Disord. 12(6): 17 per minute
  at rest, fewer in visual tasks), 100-400 ms (log-normal, median 150 ms), during which the
  tracker reports no gaze; the 20 ms at either edge are partial samples, marked valid but
  pulled 3-8 deg down by the lid (the artefact eye trackers show around blinks);
- tracker noise: 1/f (pink) noise per axis with the given RMS, plus the pink noise's own
  slow wander (trackers' noise is correlated over samples, not white).

Ground truth per sample: the class that fills most of the interval since the previous sample
(a sample's speed is measured over that interval; at 30 Hz a saccade can fall between two
samples, and the sample after it is then the saccade's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FIXATION, SACCADE, PSO, PURSUIT, BLINK = 0, 1, 2, 3, 4
CLASSES = ("fixation", "saccade", "pso", "pursuit", "blink")
DT = 0.001  # the eye's simulation step, s


@dataclass
class EyeRecording:
    """A recording: sample times (s), gaze directions (N x 3, unit, head frame: x ahead),
    the tracker's valid flags, and the ground-truth class of each sample."""

    t: np.ndarray
    directions: np.ndarray
    valid: np.ndarray
    truth: np.ndarray


def _minimum_jerk(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n + 1)[1:]
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def simulate_eye(duration: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The eye at 1 kHz for ``duration`` s: angles (M x 2, deg), class per ms, and where the
    tracker sees no pupil (blink) or a partial one."""
    rng = np.random.default_rng(seed)
    m = int(round(duration / DT))
    angles = np.zeros((m, 2))
    label = np.full(m, FIXATION)
    k, here = 0, np.zeros(2)
    while k < m:
        # A fixation with drift and microsaccades.
        n = int(np.clip(rng.lognormal(math.log(0.25), 0.45), 0.08, 1.5) / DT)
        steps = rng.normal(0.0, 0.1 * math.sqrt(DT), (n, 2))
        for start in np.flatnonzero(rng.random(n) < 1.5 * DT):
            size = rng.uniform(0.15, 0.6)
            heading = rng.uniform(0, 2 * math.pi)
            length = min(int((2.2 * size + 21) * 1e-3 / DT), n - start)
            profile = np.diff(_minimum_jerk(length), prepend=0.0)
            steps[start:start + length] += np.outer(profile, size * np.array(
                [math.cos(heading), math.sin(heading)]))
        path = here + np.cumsum(steps, axis=0)
        end = min(k + n, m)
        angles[k:end], here, k = path[:end - k], path[end - k - 1], end
        if k >= m:
            break
        heading = rng.uniform(0, 2 * math.pi)
        unit = np.array([math.cos(heading), math.sin(heading)])
        # Keep the gaze within +-20 deg of ahead: turn back toward the centre when far out.
        if np.linalg.norm(here) > 15 and unit @ here > 0:
            unit = -unit
        if rng.random() < 0.04:  # smooth pursuit
            speed = rng.uniform(5.0, 25.0)
            n = int(rng.uniform(0.4, 1.5) / DT)
            path = here + np.outer(np.arange(1, n + 1) * DT * speed, unit)
            end = min(k + n, m)
            angles[k:end], label[k:end] = path[:end - k], PURSUIT
            here, k = path[end - k - 1], end
            continue
        size = min(1.0 + rng.gamma(2.0, 3.0), 30.0)
        n = int((2.2 * size + 21) * 1e-3 / DT)
        path = here + np.outer(_minimum_jerk(n) * size, unit)
        end = min(k + n, m)
        angles[k:end], label[k:end] = path[:end - k], SACCADE
        here, k = path[end - k - 1], end
        # The post-saccadic oscillation, then the next fixation starts where it settles.
        n = int(0.025 / DT)
        s = np.arange(1, n + 1) * DT
        wobble = rng.uniform(0.2, 0.8) * np.exp(-s / 0.008) * np.sin(2 * math.pi * 30 * s)
        end = min(k + n, m)
        angles[k:end] = (here + np.outer(wobble, unit))[:end - k]
        label[k:end] = PSO
        k = end
    # Blinks over whatever the eye does.
    lid = np.zeros(m)  # 0 open, 1 closed, in between: partial (deg pulled down)
    closed = np.zeros(m, bool)
    t = 0.0
    while True:
        t += rng.exponential(60.0 / 15.0)
        length = float(np.clip(rng.lognormal(math.log(0.15), 0.35), 0.1, 0.4))
        a, b = int(t / DT), int((t + length) / DT)
        if a >= m:
            break
        edge = int(0.02 / DT)
        closed[a + edge:b - edge] = True
        pull = rng.uniform(3.0, 8.0)
        lid[a:min(a + edge, m)] = pull
        lid[max(b - edge, 0):min(b, m)] = pull
        label[a:min(b, m)] = BLINK
    angles[:, 1] -= lid
    return angles, label, closed


def pink_noise(n: int, rms: float, rng: np.random.Generator) -> np.ndarray:
    """n samples of 1/f noise (power falling as 1/f from the first bin), scaled to ``rms``."""
    if rms == 0.0 or n == 0:
        return np.zeros(n)
    spectrum = np.fft.rfft(rng.normal(size=n))
    f = np.arange(len(spectrum), dtype=float)
    f[0] = 1.0
    x = np.fft.irfft(spectrum / np.sqrt(f), n)
    x -= x.mean()
    return x * (rms / np.sqrt(np.mean(x**2)))


def record(duration: float, rate: float, noise: float, seed: int = 0) -> EyeRecording:
    """What a tracker at ``rate`` Hz with ``noise`` deg RMS of 1/f noise per axis records of
    :func:`simulate_eye` (same seed: the same eye at every rate and noise)."""
    angles, label, closed = simulate_eye(duration, seed)
    m = len(label)
    t = np.arange(0.0, duration, 1.0 / rate)
    index = np.minimum(np.round(t / DT).astype(int), m - 1)
    rng = np.random.default_rng([seed, int(rate), int(round(noise * 1000))])
    noisy = angles[index] + np.column_stack([pink_noise(len(t), noise, rng) for _ in range(2)])
    az, el = np.radians(noisy[:, 0]), np.radians(noisy[:, 1])
    directions = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    truth = np.empty(len(t), int)
    previous = -1
    for i, j in enumerate(index):
        interval = label[previous + 1:j + 1] if j > previous else label[j:j + 1]
        truth[i] = int(np.bincount(interval, minlength=len(CLASSES)).argmax())
        previous = j
    return EyeRecording(t, directions, ~closed[index], truth)
