"""The event filters around the fixation classifier, as streaming stages (Olsen 2012).

Real eye-tracking pipelines do not classify raw samples: Olsen, "The Tobii I-VT fixation filter"
(Tobii Technology, 2012) puts a classifier between these steps, with these defaults:

1. gap fill-in: a tracking loss of at most 75 ms between two valid samples is filled by linear
   interpolation of the gaze direction (a blink or a dropped frame inside a fixation does not
   split it);
2. noise reduction: a moving median of the gaze direction over 3 samples (off in Tobii's
   defaults; here measured, see the README);
3. (the classifier, ``fixation.OnlineFixationSegmenter``)
4. merge adjacent fixations: two fixations separated by at most 75 ms whose mean directions are
   at most 0.5 deg apart are one fixation (the samples between them become fixation);
5. discard short fixations: a fixation shorter than 60 ms is not one.

Each stage here takes samples in time order and gives back the samples whose result is final,
in the same order, so the online Drake system and the offline ``segment_fixations`` run the same
code. A stage holds a sample only as long as a later sample can still change it, which is the
delay each adds to the online decision (``fixation.FixationPipeline.delays``):

- gap fill-in holds the invalid samples of a loss until the loss ends or exceeds ``max_gap``;
- the median holds every sample ``window // 2`` samples (it needs the samples after it);
- merge and discard hold a fixation until it has lasted ``min_duration`` (so its first samples
  are labelled once it is long enough, the later ones at once), and the samples after a
  fixation until ``max_time`` has passed since it (or the next fixation came) — only these
  two are the delay a distraction sees.

A fixation's duration is from its first sample to its last plus one sample period (each sample
stands for the interval to the next), so at 30 Hz two samples (66 ms) make a fixation and one
(33 ms) does not.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

FIXATION, SACCADE, INVALID = 0, 1, -1


@dc.dataclass
class Sample:
    """A gaze sample on its way through the pipeline: time (s), unit direction (3, or None when
    invalid), valid flag, the object it hit (-1 none), whether gap fill-in made it, its class."""

    t: float
    direction: np.ndarray | None
    valid: bool
    label: int = -1
    filled: bool = False
    cls: int = INVALID


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions, deg."""
    c = float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


class GapFill:
    """Step 1: fills tracking losses of at most ``max_gap`` s between valid samples by linear
    interpolation of the direction (normalised); the filled samples take the hit label of the
    samples around the loss when both agree, else none. ``max_gap = 0``: off."""

    def __init__(self, max_gap: float):
        self.max_gap = max_gap
        self.last_valid: Sample | None = None
        self.last_dir = np.zeros(3)  # its direction as it came (later stages change it)
        self.held: list[Sample] = []

    def push(self, s: Sample) -> list[Sample]:
        if self.max_gap == 0.0:
            return [s]
        if not s.valid:
            if self.last_valid is None:
                return [s]
            self.held.append(s)
            if s.t - self.last_valid.t > self.max_gap:  # too long: a loss, not a gap
                out, self.held, self.last_valid = self.held, [], None
                return out
            return []
        out = self.held
        if out and self.last_valid is not None:
            a, b = self.last_valid, s
            for h in out:
                u = (h.t - a.t) / (b.t - a.t)
                d = (1.0 - u) * self.last_dir + u * b.direction
                h.direction, h.valid, h.filled = d / np.linalg.norm(d), True, True
                h.label = a.label if a.label == b.label else -1
        self.held, self.last_valid, self.last_dir = [], s, s.direction.copy()
        return [*out, s]

    def flush(self) -> list[Sample]:
        out, self.held = self.held, []
        return out


class MovingMedian:
    """Step 2: each valid sample's direction becomes the per-axis median (normalised) of the
    valid samples among it and the ``window // 2`` samples on each side. ``window`` <= 1: off."""

    def __init__(self, window: int):
        self.half = max(window, 1) // 2
        self.buffer: list[Sample] = []
        self.raw: list[np.ndarray | None] = []
        self.next = 0  # index in buffer of the next sample to give back

    def push(self, s: Sample) -> list[Sample]:
        if self.half == 0:
            return [s]
        self.buffer.append(s)
        self.raw.append(None if s.direction is None else s.direction.copy())
        out = []
        while self.next + self.half < len(self.buffer):
            out.append(self._median(self.next))
            self.next += 1
        self._trim()
        return out

    def flush(self) -> list[Sample]:
        out = [self._median(k) for k in range(self.next, len(self.buffer))] if self.half else []
        self.buffer, self.raw, self.next = [], [], 0
        return out

    def _median(self, k: int) -> Sample:
        s = self.buffer[k]
        if s.valid:
            lo, hi = max(0, k - self.half), min(len(self.buffer), k + self.half + 1)
            near = [self.raw[j] for j in range(lo, hi) if self.buffer[j].valid]
            m = np.median(np.array(near), axis=0)
            s.direction = m / np.linalg.norm(m)
        return s

    def _trim(self) -> None:
        drop = max(0, self.next - self.half)
        if drop:
            del self.buffer[:drop], self.raw[:drop]
            self.next -= drop


class MergeAndDiscard:
    """Steps 4 and 5 on classified samples: fixations at most ``max_time`` s and ``max_angle``
    deg apart (between their mean directions) are merged, the saccade samples between them
    becoming fixation (invalid ones stay invalid); then a fixation shorter than
    ``min_duration`` s becomes saccade. ``max_time = 0`` turns merging off, ``min_duration =
    0`` discarding. Online, the next fixation is known by its first sample when the merge is
    decided, so the angle is from the first fixation's mean to that sample; the time between
    them is from the end of the first (its last sample plus one period) to that sample. The
    period a sample stands for is taken as the interval before it (replays may be irregular)."""

    def __init__(self, max_time: float, max_angle: float, min_duration: float):
        self.max_time, self.max_angle, self.min_duration = max_time, max_angle, min_duration
        self.prev_t: float | None = None
        self.dt = 0.0  # the interval before the newest sample
        self.run: list[Sample] = []  # the open fixation, held while still too short
        self.run_sum = np.zeros(3)  # sum of its directions
        self.run_start = 0.0
        self.confirmed = False  # it is long enough: its samples are out
        self.gap: list[Sample] = []  # the samples after the last fixation, while mergeable
        self.last_fix_t: float | None = None  # that fixation's last sample time

    def push(self, s: Sample) -> list[Sample]:
        if self.max_time == 0.0 and self.min_duration == 0.0:
            return [s]
        self.dt = 0.0 if self.prev_t is None else s.t - self.prev_t
        self.prev_t = s.t
        out: list[Sample] = []
        if s.cls == FIXATION:
            if self.run and not self.gap:
                self._extend(s, out)
            elif self.run and self._mergeable(s):
                for g in self.gap:
                    if g.cls == SACCADE:
                        g.cls = FIXATION
                held, self.gap = self.gap, []
                if self.confirmed:
                    out += held
                else:
                    self.run += held
                self._extend(s, out)
            else:
                out += self._close()
                self.run, self.run_sum, self.run_start = [], np.zeros(3), s.t
                self.confirmed = False
                self._extend(s, out)
            return out
        if not self.run:
            return [s]
        self.gap.append(s)
        if s.t - self.last_fix_t > self.max_time:  # no merge any more: the fixation ended
            out += self._close()
        return out

    def flush(self) -> list[Sample]:
        return self._close()

    def _extend(self, s: Sample, out: list[Sample]) -> None:
        self.run_sum += s.direction
        self.last_fix_t = s.t
        if self.confirmed:
            out.append(s)
            return
        self.run.append(s)
        if s.t - self.run_start + self.dt >= self.min_duration:
            self.confirmed = True
            out += self.run
            self.run = [s]  # out already; kept so that the fixation stays open

    def _mergeable(self, s: Sample) -> bool:
        if self.max_time == 0.0 or s.t - self.last_fix_t - self.dt > self.max_time:
            return False
        return _angle(self.run_sum, s.direction) <= self.max_angle

    def _close(self) -> list[Sample]:
        """Ends the open fixation: its samples (discarded if it stayed too short) and the
        samples after it."""
        out: list[Sample] = []
        if not self.confirmed:
            for r in self.run:
                r.cls = SACCADE
            out += self.run
        out += self.gap
        self.run, self.gap, self.confirmed = [], [], False
        return out
