"""Hand-labelled eye recordings, and how well a fixation detector agrees with their coders.

The format read is that of the Lund 2013 set (Andersson, Larsson, Holmqvist, Stridh & Nyström
2017, "One algorithm to rule them all? An evaluation and discussion of ten eye movement
event-detection algorithms", Behavior Research Methods 49(2), 616–637): one MATLAB file per
recording and coder, ``<name>_labelled_<coder>.mat``, in a folder per stimulus kind (``img``,
``dots``, ``video``; any folder name is taken as the kind). Each holds a struct ``ETdata``:

- ``pos`` (N x 6): column 0 the timestamp (µs, the tracker's clock; not read: it is NaN in some
  of the set's files and zero at the end of others, and the samples are 1 / ``sampFreq``
  apart), 3 and 4 the gaze on the
  screen (px; 0, 0 when the sample was lost), 5 the coder's label: 1 fixation, 2 saccade,
  3 post-saccadic oscillation, 4 smooth pursuit, 5 blink, 6 undefined;
- ``sampFreq`` (Hz), ``screenDim`` (m, width and height), ``screenRes`` (px), ``viewDist`` (m).

The gaze direction is the ray from the eye (at the origin, facing the screen's centre) to the
gaze point on the screen plane at ``viewDist``. A user's own recordings in this layout are
scored the same way.

Scoring (the data set's own rule, so figures compare with the paper's): Cohen's kappa of
"fixation" (label 1) against everything else, on the samples the tracker did not lose, for each
coder of a recording, averaged over its coders; per stimulus kind, the recordings' kappas
averaged weighted by their samples (``stimulus_means``). A kappa that is undefined (both sides
gave one class only: a coder who called no sample of a moving-dot recording a fixation, and a
detector that agrees) is left out of its recording's mean, a recording with none defined out
of its kind's. A headset's rate is mimicked by keeping every k-th sample
(k = round(sampFreq / rate): 30 Hz from 500 is every 17th, 29.4 Hz), its precision by Gaussian
noise added to both angles of each direction (``noise`` deg RMS per axis), seeded.
"""

from __future__ import annotations

import collections
import math
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io
from sklearn.metrics import cohen_kappa_score

from ortho_drake.config.scenario import SegmenterConfig
from ortho_drake.gaze.fixation import FIXATION, segment_fixations

CODER_FIXATION = 1  # the coders' label of a fixation
DATA_IVT_THRESHOLD = 45.0  # deg/s: the I-VT threshold this data set's comparisons quote
FILE_NAME = re.compile(r"^(?P<name>.+)_labelled_(?P<coder>[A-Za-z0-9]+)\.mat$")


class RecordingError(ValueError):
    """A recording that cannot be read: the message names the file and what is wrong."""


@dataclass
class LabelledRecording:
    """One recording and its coders' labels (one row per sample)."""

    name: str
    stimulus: str  # the folder's name: img, dots, video
    t: np.ndarray  # s from the first sample, 1 / rate apart
    directions: np.ndarray  # N x 3 unit gaze directions
    valid: np.ndarray  # N, the tracker did not lose the sample
    labels: dict[str, np.ndarray]  # coder -> N labels
    rate: float  # Hz


def _field(data, name: str, path: Path):
    try:
        return getattr(data, name)
    except AttributeError:
        raise RecordingError(f"{path}: ETdata has no field {name!r} (the format: "
                             "ortho_drake/gaze/labelled_recordings.py)") from None


def read_coder_file(path: Path) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(rate, t, directions, valid, labels) of one ``*_labelled_<coder>.mat`` file."""
    try:
        data = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)["ETdata"]
    except (OSError, ValueError, TypeError, NotImplementedError,
            scipy.io.matlab.MatReadError) as e:
        raise RecordingError(f"{path}: not a readable MATLAB file ({e})") from None
    except KeyError:
        raise RecordingError(f"{path}: no ETdata struct in it") from None
    pos = np.atleast_2d(np.asarray(_field(data, "pos", path), dtype=float))
    if pos.ndim != 2 or pos.shape[1] < 6 or len(pos) < 2:
        raise RecordingError(f"{path}: ETdata.pos is {pos.shape}, must be N x 6 with N >= 2")
    rate = float(_field(data, "sampFreq", path))
    width, height = np.asarray(_field(data, "screenDim", path), dtype=float).ravel()[:2]
    res_x, res_y = np.asarray(_field(data, "screenRes", path), dtype=float).ravel()[:2]
    distance = float(_field(data, "viewDist", path))
    for what, value in (("sampFreq", rate), ("screenDim", min(width, height)),
                        ("screenRes", min(res_x, res_y)), ("viewDist", distance)):
        if not (math.isfinite(value) and value > 0):
            raise RecordingError(f"{path}: ETdata.{what} = {value!r}, must be > 0")
    # The tracker samples at sampFreq; the timestamp column is NaN in some of the set's files
    # and zero at the end of others, so the samples are taken 1 / sampFreq apart.
    t = np.arange(len(pos)) / rate
    x, y = pos[:, 3], pos[:, 4]
    valid = np.isfinite(x) & np.isfinite(y) & ~((x == 0) & (y == 0))
    rays = np.column_stack([(np.nan_to_num(x) - res_x / 2) * width / res_x,
                            (np.nan_to_num(y) - res_y / 2) * height / res_y,
                            np.full(len(x), distance)])
    directions = rays / np.linalg.norm(rays, axis=1)[:, None]
    return rate, t, directions, valid, pos[:, 5].astype(int)


def load_recordings(folder: str | Path) -> list[LabelledRecording]:
    """Every recording under ``folder`` (``<kind>/<name>_labelled_<coder>.mat``), its coders
    joined on the samples their files share; RecordingError naming the file for one that
    cannot be read or whose coders' files hold different gaze."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"--data {str(folder)!r}: not a folder")
    files = collections.defaultdict(dict)
    for path in sorted(folder.rglob("*.mat")):
        match = FILE_NAME.match(path.name)
        if match:
            files[(path.parent.name, match["name"])][match["coder"]] = path
    if not files:
        raise RecordingError(f"--data {str(folder)!r}: no <name>_labelled_<coder>.mat files")
    recordings = []
    for (stimulus, name), coders in sorted(files.items()):
        read = {coder: read_coder_file(path) for coder, path in sorted(coders.items())}
        # Coders' files of one recording can differ in length by a sample or so: the samples
        # they share, provided the gaze in them is the same.
        n = min(len(r[1]) for r in read.values())
        first_coder, (rate, t, directions, valid, _) = next(iter(read.items()))
        for coder, r in read.items():
            if not (np.array_equal(r[3][:n], valid[:n])
                    and np.allclose(r[2][:n], directions[:n], atol=1e-12)):
                raise RecordingError(f"{coders[coder]}: not the same gaze samples as coder "
                                     f"{first_coder}'s file of {name}")
        recordings.append(LabelledRecording(
            name, stimulus, t[:n], directions[:n], valid[:n],
            {coder: r[4][:n] for coder, r in read.items()}, rate))
    return recordings


def headset_view(recording: LabelledRecording, rate: float, noise: float, seed: int = 0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(index, t, directions, valid) of the recording as a headset at ``rate`` Hz with
    ``noise`` deg RMS per axis would see it: every k-th sample, Gaussian noise on both angles."""
    step = max(int(round(recording.rate / rate)), 1)
    index = np.arange(0, len(recording.t), step)
    d = recording.directions[index]
    rng = np.random.default_rng([seed, zlib.crc32(recording.name.encode()), int(rate),
                                 int(round(noise * 1000))])
    # Small rotations about two axes normal to each ray: its yaw and pitch.
    yaw, pitch = (np.radians(noise) * rng.standard_normal(len(index)) for _ in range(2))
    side = np.cross(d, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side, axis=1)[:, None]
    up = np.cross(side, d)
    moved = d + yaw[:, None] * side + pitch[:, None] * up
    return index, recording.t[index], moved / np.linalg.norm(moved, axis=1)[:, None], \
        recording.valid[index]


def recording_kappa(truth: np.ndarray, found: np.ndarray) -> float:
    """Cohen's kappa of two boolean series (scikit-learn's), NaN where it is undefined: both
    give the one same class throughout (the expected agreement is 1). Quietly: the scoring rule
    leaves such a kappa out, and ``one_class_labellings`` says where it can happen."""
    truth, found = np.asarray(truth, bool), np.asarray(found, bool)
    if truth.size == 0 or (np.all(truth == truth[0]) and np.all(found == truth[0])):
        return math.nan
    return float(cohen_kappa_score(truth, found))


def one_class_labellings(recordings: list[LabelledRecording], rate: float
                         ) -> list[tuple[str, str, str]]:
    """(stimulus, recording, coder) of every coder who gave one class only on the valid samples
    ``rate`` keeps: where a detector gives that class too, the kappa is undefined and the rule
    leaves it out (the command lines say so below their figures)."""
    out = []
    for rec in recordings:
        index, _, _, valid = headset_view(rec, rate, 0.0)
        for coder, labels in rec.labels.items():
            fixation = labels[index][valid] == CODER_FIXATION
            if fixation.size == 0 or fixation.all() or not fixation.any():
                out.append((rec.stimulus, rec.name, coder))
    return out


def one_class_note(recordings: list[LabelledRecording], rates) -> str:
    """A line per rate naming the coders' one-class labellings (``one_class_labellings``), or
    an empty string when there are none."""
    lines = []
    for rate in rates:
        found = one_class_labellings(recordings, rate)
        if found:
            names = ", ".join(f"{stimulus}/{name} ({coder})" for stimulus, name, coder in found)
            lines.append(f"At {rate:g} Hz, {len(found)} labelling(s) hold one class only, so a "
                         f"detector that agrees has an undefined kappa there, left out by the "
                         f"scoring rule: {names}")
    return "\n".join(lines)


def stimulus_means(rows) -> dict[str, float]:
    """The scoring rule's means (module docstring) of ``rows``, (stimulus, the coders' kappas of
    one recording, its valid samples) each: per stimulus kind, sorted by name (NaN for a kind
    with no defined kappa)."""
    sums = collections.defaultdict(lambda: [0.0, 0])
    for stimulus, kappas, n in rows:
        defined = [k for k in kappas if not math.isnan(k)]
        sums[stimulus][1] += n if defined else 0
        sums[stimulus][0] += n * float(np.mean(defined)) if defined else 0.0
    return {stimulus: total / n if n else math.nan
            for stimulus, (total, n) in sorted(sums.items())}


def score(recordings: list[LabelledRecording], rate: float, noise: float, method: str = "gmm",
          config: SegmenterConfig | None = None, ivt_threshold: float = DATA_IVT_THRESHOLD,
          seed: int = 0) -> dict[str, float]:
    """Kappa per stimulus kind (the module docstring's rule) of ``segment_fixations`` with
    ``method`` ("gmm", or "ivt" at ``ivt_threshold`` deg/s) on every recording at ``rate`` and
    ``noise``."""
    config = config or SegmenterConfig()
    rows = []
    for rec in recordings:
        index, t, d, valid = headset_view(rec, rate, noise, seed)
        classes = segment_fixations(t, d, valid, config, seed=seed, method=method,
                                    ivt_threshold=ivt_threshold)
        found = (classes == FIXATION)[valid]
        rows.append((rec.stimulus, [recording_kappa(labels[index][valid] == CODER_FIXATION,
                                                    found) for labels in rec.labels.values()],
                     int(valid.sum())))
    return stimulus_means(rows)

