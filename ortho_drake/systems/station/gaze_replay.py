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

Errors name the file and the problem: a missing column (by name), a value that is not a finite
number (row number counted from 1 after the header, column name; in an invalid row only the
timestamp and ``valid`` are read), ``valid`` other than 0 or 1, a timestamp that does not
increase (both rows), a valid row whose quaternion or direction has no length.
"""

from __future__ import annotations

import csv
import functools
import math
from pathlib import Path

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.resources import MissingFileError, find_file
from ortho_drake.gaze.sample import (
    GAZE_SAMPLE_SIZE,
    direction_from_quaternion,
    placeholder_sample,
    sample_period,
)

HEAD = ("timestamp", "valid", "head_px", "head_py", "head_pz", "head_qw", "head_qx", "head_qy",
        "head_qz", "origin_x", "origin_y", "origin_z")
DIRECTION = ("dir_x", "dir_y", "dir_z")
GAZE_QUATERNION = ("gaze_qw", "gaze_qx", "gaze_qy", "gaze_qz")


class GazeCsvError(ValueError):
    """A problem in a gaze CSV; the message names the file, the row and the column."""


def _number(text: str | None, row: int, column: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise GazeCsvError(f"row {row}, column {column!r}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise GazeCsvError(f"row {row}, column {column!r}: {text!r} is not a finite number")
    return value


def _row(row: dict, number: int, ray: tuple[str, ...]) -> list[float]:
    """One checked row as a gaze sample (15)."""
    t = _number(row["timestamp"], number, "timestamp")
    valid = _number(row["valid"], number, "valid")
    if valid not in (0.0, 1.0):
        raise GazeCsvError(f"row {number}, column 'valid': {row['valid']!r} must be 0 or 1")
    if valid == 0.0:  # tracking lost: the ray columns may be empty or anything
        return [t, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    values = [t, 1.0] + [_number(row[c], number, c) for c in HEAD[2:]]
    r = [_number(row[c], number, c) for c in ray]
    if ray is GAZE_QUATERNION:
        try:
            r = list(direction_from_quaternion(r))
        except ValueError as e:
            raise GazeCsvError(f"row {number}: {e}") from None
    elif math.hypot(*r) == 0.0:
        raise GazeCsvError(f"row {number}: direction {r} has no length")
    if math.hypot(*values[5:9]) == 0.0:
        raise GazeCsvError(f"row {number}: head quaternion {values[5:9]} is not a rotation")
    return values + r


def load_gaze_csv(path: str | Path) -> np.ndarray:
    """The rows of a gaze CSV as gaze samples (N x 15, the layout of
    ``gaze/sample.py``); raises GazeCsvError naming the file, row and column of the
    first problem. The shipped ``example_gaze.csv`` is found by that name from any folder.
    A file is parsed once per version (path, modification time, size): validating a scenario,
    warning about its length and building the station read the same recording."""
    try:
        path = find_file(path, "gaze recording")
        stat = path.stat()
    except (MissingFileError, OSError) as e:
        raise GazeCsvError(str(e)) from None
    return _parse_gaze_csv(str(path), stat.st_mtime_ns, stat.st_size).copy()


@functools.lru_cache(maxsize=8)
def _parse_gaze_csv(path: str, mtime_ns: int, size: int) -> np.ndarray:
    """The checked samples of the file at ``path`` (the version is part of the cache key)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
            columns = list(rows[0].keys()) if rows else []
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise GazeCsvError(str(e)) from None
    try:
        missing = [c for c in HEAD if c not in columns]
        if not rows:
            raise GazeCsvError("no samples")
        if missing:
            raise GazeCsvError(f"missing column(s) {missing}")
        if all(c in columns for c in DIRECTION):
            ray = DIRECTION
        elif all(c in columns for c in GAZE_QUATERNION):
            ray = GAZE_QUATERNION
        else:
            raise GazeCsvError(f"missing the gaze direction: columns {list(DIRECTION)} or "
                               f"{list(GAZE_QUATERNION)}")
        samples = []
        for number, row in enumerate(rows, start=1):
            values = _row(row, number, ray)
            if samples and not values[0] > samples[-1][0]:
                raise GazeCsvError(f"row {number}: timestamp {values[0]} does not increase "
                                   f"(row {number - 1}: {samples[-1][0]})")
            samples.append(values)
    except GazeCsvError as e:
        raise GazeCsvError(f"{path}: {e}") from None
    return np.array(samples)


def coverage_warning(samples: np.ndarray, duration: float, rate: float) -> str | None:
    """A warning if a recording ends before a run of ``duration`` s does (None otherwise):
    after its last sample the replay holds it, no new gaze arrives, and attention and w keep
    the values they had. ``rate`` is the headset's (``EyeTrackerConfig.rate``)."""
    end = float(samples[-1, 0])
    if end + sample_period(rate) >= duration:
        return None
    return (f"the gaze recording ends at {end:.3g} s, before the run's {duration:.3g} s: after "
            "its last sample no new gaze arrives, so attention and w keep their last values")


def coverage_error(samples: np.ndarray, duration: float, distraction_end: float | None) -> \
        str | None:
    """Why a recording cannot steer a run of ``duration`` s (None if it can): none of its
    samples falls in the run (timestamps on another clock, e.g. Unix seconds), or it ends
    before ``distraction_end`` s (the end of a distraction phase set by time)."""
    first, last = float(samples[0, 0]), float(samples[-1, 0])
    if last < 0.0 or first > duration:
        return (f"the gaze recording's timestamps run from {first:.6g} to {last:.6g} s and "
                f"the run from 0 to {duration:.6g} s: no sample falls in it (timestamps are "
                "seconds from the run's start; subtract the first one from a headset's clock)")
    if distraction_end is not None and last < distraction_end:
        return (f"the gaze recording ends at {last:.6g} s, before the distraction phase does "
                f"({distraction_end:.6g} s): attention during it would be the last sample's")
    return None


def write_gaze_csv(path: str | Path, samples: np.ndarray) -> None:
    """Writes gaze samples (N x 15) in the direction form of the format."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(HEAD + DIRECTION)
        for s in samples:
            writer.writerow([repr(float(v)) for v in s])


class GazeReplaySource(LeafSystem):
    """Output ``sample`` (15): the last recorded sample with timestamp <= t (an invalid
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
        self.DeclareVectorOutputPort("sample", GAZE_SAMPLE_SIZE, self._calc,
                                     {self.time_ticket()})

    def _calc(self, context, output):
        i = int(np.searchsorted(self.times, context.get_time(), side="right")) - 1
        output.SetFromVector(self.placeholder if i < 0 else self.samples[i])
