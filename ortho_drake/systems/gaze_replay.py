"""Recorded gaze: the CSV format and a source system that replays it into the Diagram.

CSV format (one header row, then one row per headset sample; comma separated):

    timestamp, valid, head_px, head_py, head_pz, head_qw, head_qx, head_qy, head_qz,
    origin_x, origin_y, origin_z, and either dir_x, dir_y, dir_z
                                   or     gaze_qw, gaze_qx, gaze_qy, gaze_qz

- ``timestamp``: s, strictly increasing (the replay time base: the Diagram's time 0 is 0 s).
- ``valid``: 1 if the eyes were tracked, 0 for blinks and tracking loss (the ray columns of an
  invalid row may be empty or anything).
- ``head_*``: the head pose in the room R (position, m; orientation quaternion w x y z).
- ``origin_*``: the gaze origin (the eye) in the head frame, m.
- ``dir_*``: the gaze direction in the head frame; or ``gaze_q*``: the gaze orientation in the
  head frame as a quaternion, whose +z is the gaze direction (as the HoloLens gives it).

Errors name the problem: a missing column (by name), a row whose value is not a number (row
number counted from 1 after the header, column name), a timestamp that does not increase (both
rows), a valid row whose quaternion or direction has no length.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.systems.gaze_sample import (
    GAZE_SAMPLE_SIZE,
    direction_from_quaternion,
    placeholder_sample,
)

HEAD = ("timestamp", "valid", "head_px", "head_py", "head_pz", "head_qw", "head_qx", "head_qy",
        "head_qz", "origin_x", "origin_y", "origin_z")
DIRECTION = ("dir_x", "dir_y", "dir_z")
GAZE_QUATERNION = ("gaze_qw", "gaze_qx", "gaze_qy", "gaze_qz")


class GazeCsvError(ValueError):
    """A problem in a gaze CSV; the message names the row and column."""


def _number(text: str, row: int, column: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise GazeCsvError(f"row {row}, column {column!r}: {text!r} is not a number") from None


def load_gaze_csv(path: str | Path) -> np.ndarray:
    """The rows of a gaze CSV as gaze samples (N x 15, the layout of ``systems/gaze_sample.py``)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        columns = reader.fieldnames or []
        missing = [c for c in HEAD if c not in columns]
        if missing:
            raise GazeCsvError(f"{path}: missing column(s) {missing}")
        if all(c in columns for c in DIRECTION):
            ray = DIRECTION
        elif all(c in columns for c in GAZE_QUATERNION):
            ray = GAZE_QUATERNION
        else:
            raise GazeCsvError(f"{path}: missing the gaze direction: columns {list(DIRECTION)} "
                               f"or {list(GAZE_QUATERNION)}")
        samples = []
        for row_number, row in enumerate(reader, start=1):
            head = [_number(row[c], row_number, c) for c in HEAD[:2]]
            valid = head[1] > 0.5
            values = head
            if valid:
                values += [_number(row[c], row_number, c) for c in HEAD[2:]]
                r = [_number(row[c], row_number, c) for c in ray]
                if ray is GAZE_QUATERNION:
                    try:
                        r = list(direction_from_quaternion(r))
                    except ValueError as e:
                        raise GazeCsvError(f"row {row_number}: {e}") from None
                elif not math.isfinite(sum(r)) or math.hypot(*r) == 0.0:
                    raise GazeCsvError(f"row {row_number}: direction {r} has no length")
                q = values[5:9]
                if not math.isfinite(sum(q)) or math.hypot(*q) == 0.0:
                    raise GazeCsvError(f"row {row_number}: head quaternion {q} is not a rotation")
                values += r
            else:
                values += [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
            if samples and not values[0] > samples[-1][0]:
                raise GazeCsvError(f"row {row_number}: timestamp {values[0]} does not increase "
                                   f"(row {row_number - 1}: {samples[-1][0]})")
            samples.append(values)
    if not samples:
        raise GazeCsvError(f"{path}: no samples")
    return np.array(samples)


def write_gaze_csv(path: str | Path, samples: np.ndarray) -> None:
    """Writes gaze samples (N x 15) in the direction form of the format."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(HEAD + DIRECTION)
        for s in samples:
            writer.writerow([repr(float(v)) for v in s])


class GazeReplaySource(LeafSystem):
    """Output ``gaze_sample`` (15): the last recorded sample with timestamp <= t (an invalid
    placeholder stamped -1 s before the first)."""

    def __init__(self, samples: np.ndarray):
        super().__init__()
        samples = np.asarray(samples, dtype=float)
        if samples.ndim != 2 or samples.shape[1] != GAZE_SAMPLE_SIZE:
            raise ValueError(f"GazeReplaySource: samples must be N x {GAZE_SAMPLE_SIZE}, "
                             f"got {samples.shape}")
        self.samples = samples
        self.times = samples[:, 0]
        self.placeholder = placeholder_sample()
        self.DeclareVectorOutputPort("gaze_sample", GAZE_SAMPLE_SIZE, self._calc,
                                     {self.time_ticket()})

    def _calc(self, context, output):
        i = int(np.searchsorted(self.times, context.get_time(), side="right")) - 1
        output.SetFromVector(self.placeholder if i < 0 else self.samples[i])
