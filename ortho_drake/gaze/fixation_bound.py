"""How far any per-sample classifier gets on labelled recordings: a bound for the fixation pipeline.

The pipeline (``fixation.py``) is unsupervised: a GMM on the gaze speed, with event filters
around it. To see how much of a data set's fixations the samples themselves carry at a headset's
rate and noise, a supervised learner is given more: for each sample of a recording as the
headset would see it (``labelled_recordings.headset_view``), the gaze speed over 1 to 5 periods
of 33 ms back, the 33 ms speeds of its neighbours up to 3 periods back and ``look_ahead``
seconds ahead, the turn of the gaze path at it (the cosine between the steps into and out of it)
and the dispersion of the three samples a period apart up to it and around it; above 30 Hz also
the one-sample speeds within a period of it and their peaks before and after it; and the
pipeline's own answer at it and its neighbours (``pipeline_columns``), so that it starts from
what the pipeline finds (where it adds nothing it is within about 0.01 of the pipeline, either
side: it is fit on other participants than it is scored on). Its context is
a span of time, the same at every rate: a fixed number of samples would see 167 ms at 30 Hz but
10 ms at 500 Hz, and learn less at higher rates than at 30 Hz. scikit-learn's
``HistGradientBoostingClassifier`` learns the coders' labels from the other participants'
recordings (grouped k-fold: a participant's recordings are never in the fold it is trained on;
the participant is the recording name's part before its first ``_``, the Lund set's code), its
probability threshold chosen for kappa on the training folds, and is scored by the data set's
rule (``labelled_recordings.score``'s). What it reaches with ``look_ahead`` of future
measures what the pipeline could reach from the same samples (its filters look ahead one to
three samples at 30 Hz, 33–100 ms): a measurement, not a proof. ``coder_agreement`` is the
other bound: the two coders' kappa on the samples the headset's rate keeps.

``python -m ortho_drake.gaze.fixation_bound --data DIR`` prints both as a markdown table (the
figures of docs/fixations.md's bound table), a row per stimulus kind and bound, a column per
``--rates`` and ``--noises`` (the coders' agreement is the same in every noise column: the
added noise is the headset's, not theirs).
"""

from __future__ import annotations

import argparse
import collections
import math
import sys

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier

from ortho_drake.config.scenario import SegmenterConfig
from ortho_drake.gaze.fixation import FIXATION, segment_fixations
from ortho_drake.gaze.fixation_evaluation import markdown_table, number_list, rate_list
from ortho_drake.gaze.labelled_recordings import (
    CODER_FIXATION,
    LabelledRecording,
    RecordingError,
    headset_view,
    load_recordings,
    one_class_note,
    recording_kappa,
    stimulus_means,
)

PERIOD_RATE = 30.0  # Hz: the features' lags are periods of this rate (33 ms) at every rate
BACK = 5  # periods: the longest window a speed is taken over
NEIGHBOURS_BACK = 3  # periods: the neighbours' speeds before a sample
THRESHOLDS = np.arange(0.20, 0.81, 0.05)  # the learner's probability thresholds tried


def _shifted(x: np.ndarray, k: int) -> np.ndarray:
    """x[i + k] at i (NaN where that is outside)."""
    out = np.full_like(x, np.nan)
    if abs(k) >= len(x):  # a recording shorter than the shift: no neighbour that far
        return out
    if k >= 0:
        out[:len(x) - k] = x[k:]
    else:
        out[-k:] = x[:len(x) + k]
    return out


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def _dispersion(*rows: np.ndarray) -> np.ndarray:
    """The largest angle (deg, for small angles) of a set of samples from their mean."""
    stack = np.stack(rows)
    return np.degrees(np.max(np.linalg.norm(stack - stack.mean(axis=0), axis=2), axis=0))


def _turn(before: np.ndarray, here: np.ndarray, after: np.ndarray) -> np.ndarray:
    into, out = here - before, after - here
    return np.sum(into * out, axis=1) / (np.linalg.norm(into, axis=1)
                                         * np.linalg.norm(out, axis=1) + 1e-12)


def features(directions: np.ndarray, valid: np.ndarray, rate: float,
             look_ahead: float) -> np.ndarray:
    """N x F features of each sample at ``rate`` Hz with ``look_ahead`` s of future (the module
    docstring's; NaN where a neighbour is missing or lost: the learner takes NaN as its own
    value). The same columns at 30 Hz and below; more above it."""
    unit = max(int(round(rate / PERIOD_RATE)), 1)  # samples per period
    ahead = int(round(look_ahead * PERIOD_RATE))  # periods
    d = np.where(valid[:, None], directions, np.nan)
    at = {k: _shifted(d, k * unit) for k in range(-BACK, ahead + 1)}
    columns = [_angle(d, at[-k]) * rate / (k * unit) for k in range(1, BACK + 1)]
    speed = columns[0]
    columns += [_shifted(speed, k * unit) for k in range(-NEIGHBOURS_BACK, ahead + 1) if k != 0]
    columns += [_turn(at[-2], at[-1], d), _dispersion(at[-2], at[-1], d)]
    if ahead:
        columns += [_turn(at[-1], d, at[1]), _dispersion(at[-1], d, at[1])]
    if unit > 1:
        # A period's speed smooths over a saccade's edge, which the samples within it show.
        one = _angle(d, _shifted(d, -1)) * rate
        fine_ahead = min(unit, int(round(look_ahead * rate)))
        columns += [_shifted(one, k) for k in range(-unit, fine_ahead + 1)]
        columns.append(_peak([_shifted(one, -k) for k in range(unit)]))
        if fine_ahead:
            columns.append(_peak([_shifted(one, k) for k in range(1, fine_ahead + 1)]))
    return np.column_stack(columns)


def _peak(rows: list[np.ndarray]) -> np.ndarray:
    """The largest of ``rows`` at each sample, NaN where all are."""
    stack = np.stack(rows)
    seen = ~np.isnan(stack)
    return np.where(seen.any(axis=0), np.max(np.where(seen, stack, -np.inf), axis=0), np.nan)


def participant(recording: LabelledRecording) -> str:
    """The recording's participant: its name's part before the first ``_``."""
    return recording.name.split("_", 1)[0]


def pipeline_columns(found: np.ndarray, rate: float, look_ahead: float) -> np.ndarray:
    """N x F: the pipeline's answer (1 fixation, 0 not) at each sample and at its neighbours up
    to two samples back and as far ahead as ``look_ahead`` s allows, up to two (NaN outside)."""
    found = found.astype(float)
    ahead = min(2, int(round(look_ahead * rate)))
    return np.column_stack([_shifted(found, k) for k in range(-2, ahead + 1)])


def bound(recordings: list[LabelledRecording], rate: float, noise: float, look_ahead: float,
          folds: int = 4, seed: int = 0, config: SegmenterConfig | None = None
          ) -> dict[str, float]:
    """Kappa per stimulus kind of the supervised learner (module docstring) at ``rate`` Hz and
    ``noise`` deg RMS with ``look_ahead`` s of future, trained on the other participants in
    ``folds`` groups; the pipeline's answers it is given are ``segment_fixations``' with
    ``config`` (the defaults)."""
    kinds = collections.defaultdict(list)
    for rec in recordings:
        index, t, d, valid = headset_view(rec, rate, noise, seed)
        labels = {coder: lab[index] == CODER_FIXATION for coder, lab in rec.labels.items()}
        found = segment_fixations(t, d, valid, config or SegmenterConfig(), seed=seed) == FIXATION
        x = np.column_stack([features(d, valid, rate, look_ahead),
                             pipeline_columns(found, rate, look_ahead)])
        kinds[rec.stimulus].append((participant(rec), x, valid, labels))
    rows = []
    for stimulus, data in sorted(kinds.items()):
        people = sorted({p for p, *_ in data})
        if len(people) < folds:
            raise RecordingError(f"{stimulus}: {len(people)} participants ({people}); the "
                                 f"bound trains on the others in {folds} groups, so it needs "
                                 f"at least {folds}")
        for k in range(folds):
            held = set(people[k::folds])
            train = [r for r in data if r[0] not in held]
            x = np.concatenate([f[v] for _, f, v, labels in train for _ in labels])
            y = np.concatenate([lab[v] for _, _, v, labels in train for lab in labels.values()])
            model = HistGradientBoostingClassifier(max_iter=200, random_state=seed).fit(x, y)
            p = model.predict_proba(x)[:, 1]
            threshold = max(THRESHOLDS, key=lambda t: recording_kappa(y, p > t))
            for _, f, v, labels in (r for r in data if r[0] in held):
                found = model.predict_proba(f[v])[:, 1] > threshold
                rows.append((stimulus, [recording_kappa(lab[v], found)
                                        for lab in labels.values()], int(v.sum())))
    return stimulus_means(rows)


def coder_agreement(recordings: list[LabelledRecording], rate: float) -> dict[str, float]:
    """The two coders' kappa per stimulus kind on the samples kept at ``rate`` (recordings
    with two coders, by the scoring rule's ``stimulus_means``)."""
    rows = []
    for rec in recordings:
        if len(rec.labels) != 2:
            continue
        index, _, _, keep = headset_view(rec, rate, 0.0)  # the samples the rate keeps
        first, second = (lab[index][keep] == CODER_FIXATION for lab in rec.labels.values())
        rows.append((rec.stimulus, [recording_kappa(first, second)], int(keep.sum())))
    return stimulus_means(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ortho_drake.gaze.fixation_bound",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True,
                        help="a folder of labelled recordings (<kind>/<name>_labelled_<coder>"
                             ".mat)")
    parser.add_argument("--rates", type=rate_list, default=(30.0,), help="Hz (30)")
    parser.add_argument("--noises", type=number_list, default=(0.1, 0.3, 0.5),
                        help="added noise, deg RMS per axis (0.1,0.3,0.5)")
    parser.add_argument("--look-ahead-ms", type=float, default=100.0,
                        help="ms of future the learner sees, in 33 ms periods (100)")
    args = parser.parse_args(argv)
    if not args.look_ahead_ms >= 0:
        parser.error(f"--look-ahead-ms {args.look_ahead_ms:g}: must be >= 0 ms")
    try:
        recordings = load_recordings(args.data)
        rows = []
        for rate in args.rates:
            agreement = coder_agreement(recordings, rate)
            for noise in args.noises:
                kappas = bound(recordings, rate, noise, args.look_ahead_ms / 1e3)
                for stimulus, kappa in kappas.items():
                    rows += [dict(stimulus=stimulus, who=who, rate=rate, noise=noise, kappa=k)
                             for who, k in (("the learner", kappa),
                                            ("the coders", agreement.get(stimulus, math.nan)))]
        # The coders' agreement is on the samples the rate keeps, without the added noise.
        rows.sort(key=lambda r: (r["stimulus"], r["who"] != "the learner"))
        print(markdown_table("stimulus", rows, lambda r: f"{r['stimulus']}, {r['who']}"))
        note = one_class_note(recordings, args.rates)
        if note:
            print(f"\n{note}")
    except RecordingError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
