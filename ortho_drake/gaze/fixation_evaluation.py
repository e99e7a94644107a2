"""How well the fixation pipeline finds fixations in eye data it was not tuned on.

Cohen's kappa (``sklearn.metrics.cohen_kappa_score``) of fixation vs the rest, per sample,
against the ground truth of ``eye_movements.record`` (the eye from published statistics, not
the simulated surgeon), on the samples the tracker reported valid. Smooth pursuit, saccades,
post-saccadic oscillations and blink edges are "the rest": attention (eq. 1) counts only
fixations.

``python -m ortho_drake.gaze.fixation_evaluation`` prints the README's table: GMM pipeline and
I-VT at 30, 60, 90 and 120 Hz and three noise levels, with every filter, and with each step
switched off in turn.

``python -m ortho_drake.gaze.fixation_evaluation --data DIR`` scores the same two detectors on
hand-labelled recordings instead (``gaze/labelled_recordings.py``: the Lund 2013 set's format,
a folder per stimulus kind; a lab's own recordings in that layout), at ``--rates`` and
``--noises``, against each recording's coders, and prints a row per stimulus kind and detector.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import sys

from sklearn.metrics import cohen_kappa_score

from ortho_drake.config.scenario import SegmenterConfig
from ortho_drake.gaze.eye_movements import FIXATION as TRUE_FIXATION
from ortho_drake.gaze.eye_movements import record
from ortho_drake.gaze.fixation import FILTERS_OFF, FIXATION, segment_fixations, without_filters
from ortho_drake.gaze.labelled_recordings import (
    DATA_IVT_THRESHOLD,
    LabelledRecording,
    RecordingError,
    load_recordings,
    one_class_note,
    score,
)

RATES = (30.0, 60.0, 90.0, 120.0)  # Hz: the HoloLens 2's 30, its extended 60/90, and 120
NOISES = (0.1, 0.3, 1.0)  # deg RMS: a good lab tracker, a headset, a poor calibration


def kappa(rate: float, noise: float, method: str = "gmm", config: SegmenterConfig | None = None,
          duration: float = 120.0, seed: int = 1) -> float:
    """Cohen's kappa of the pipeline's fixations against the truth on one recording."""
    r = record(duration, rate, noise, seed=seed)
    classes = segment_fixations(r.t, r.directions, r.valid, config or SegmenterConfig(),
                                seed=seed, method=method)
    return float(cohen_kappa_score((r.truth == TRUE_FIXATION)[r.valid],
                                   (classes == FIXATION)[r.valid]))


def variants(config: SegmenterConfig) -> dict[str, SegmenterConfig]:
    """The configuration with every step as given, and with each step that is on turned off."""
    out = {"all steps": config}
    for step, off in FILTERS_OFF.items():
        if any(getattr(config, k) != v for k, v in off.items()):
            out[f"no {step}"] = dc.replace(config, **off)
    out["no filters"] = without_filters(config)
    return out


def table(config: SegmenterConfig | None = None, duration: float = 120.0, seed: int = 1,
          rates=RATES, noises=NOISES) -> list[dict]:
    """Rows (variant, method, rate, noise, kappa) for the GMM pipeline and I-VT."""
    rows = []
    for name, cfg in variants(config or SegmenterConfig()).items():
        for method in ("gmm", "ivt"):
            for rate in rates:
                for noise in noises:
                    rows.append(dict(variant=name, method=method, rate=rate, noise=noise,
                                     kappa=kappa(rate, noise, method, cfg, duration, seed)))
    return rows


def markdown_table(title: str, rows: list[dict], name) -> str:
    """A markdown table of ``rows`` (rate, noise, kappa): a row per ``name(row)``, in the order
    first met, a column per rate and noise (the fixation tables of the README and its pages)."""
    cols = sorted({(r["rate"], r["noise"]) for r in rows})
    head = f"| {title} | " + " | ".join(f"{rate:g} Hz, {noise:g}°" for rate, noise in cols)
    lines = [head + " |", "|---|" + "---:|" * len(cols)]
    value = {(name(r), r["rate"], r["noise"]): r["kappa"] for r in rows}
    for row in dict.fromkeys(name(r) for r in rows):
        lines.append(f"| {row} | " + " | ".join(f"{value[(row, *c)]:.2f}" for c in cols) + " |")
    return "\n".join(lines)


def format_table(rows: list[dict]) -> str:
    """A markdown table: a row per variant and method, a column per rate and noise."""
    return markdown_table("pipeline", rows,
                          lambda r: f"{'GMM' if r['method'] == 'gmm' else 'I-VT'}, {r['variant']}")


def data_table(recordings: list[LabelledRecording], rates, noises,
               config: SegmenterConfig | None = None,
               ivt_threshold: float = DATA_IVT_THRESHOLD, seed: int = 0) -> list[dict]:
    """Rows (stimulus, method, rate, noise, kappa) of the GMM pipeline and I-VT on labelled
    recordings (``labelled_recordings.score``)."""
    rows = []
    for method in ("gmm", "ivt"):
        for rate in rates:
            for noise in noises:
                kappas = score(recordings, rate, noise, method, config, ivt_threshold, seed)
                rows += [dict(stimulus=stimulus, method=method, rate=rate, noise=noise,
                              kappa=kappa) for stimulus, kappa in kappas.items()]
    return rows


def format_data_table(rows: list[dict], ivt_threshold: float = DATA_IVT_THRESHOLD) -> str:
    """A markdown table: a row per stimulus kind and detector, a column per rate and noise."""
    detector = {"gmm": "GMM pipeline", "ivt": f"I-VT {ivt_threshold:g} deg/s"}
    rows = sorted(rows, key=lambda r: (r["stimulus"], r["method"] != "gmm"))
    return markdown_table("stimulus, detector", rows,
                          lambda r: f"{r['stimulus']}, {detector[r['method']]}")


def number_list(text: str) -> tuple[float, ...]:
    """An argparse type: numbers >= 0 separated by commas ("30,60,90")."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers separated by commas, "
                                         "e.g. 30,60,90") from None
    if not all(v >= 0 and v == v for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be >= 0")
    return values


def rate_list(text: str) -> tuple[float, ...]:
    """An argparse type: headset rates, numbers > 0 Hz separated by commas ("30,60,90")."""
    rates = number_list(text)
    if not all(r > 0 for r in rates):
        raise argparse.ArgumentTypeError(f"{text!r}: every rate must be > 0 Hz")
    return rates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ortho_drake.gaze.fixation_evaluation",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=str, default=None,
                        help="a folder of labelled recordings (<kind>/<name>_labelled_<coder>"
                             ".mat); without it, the synthetic eye's table")
    parser.add_argument("--rates", type=rate_list, default=(30.0, 60.0, 90.0),
                        help="headset rates, Hz (30,60,90)")
    parser.add_argument("--noises", type=number_list, default=(0.1, 0.3, 0.5),
                        help="added noise, deg RMS per axis (0.1,0.3,0.5)")
    parser.add_argument("--ivt-threshold", type=float, default=DATA_IVT_THRESHOLD,
                        help="the I-VT baseline's threshold on --data, deg/s "
                             f"({DATA_IVT_THRESHOLD:g})")
    args = parser.parse_args(argv)
    if args.data is None:
        print(format_table(table()))
        return 0
    try:
        recordings = load_recordings(args.data)
    except RecordingError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_data_table(data_table(recordings, args.rates, args.noises,
                                       ivt_threshold=args.ivt_threshold), args.ivt_threshold))
    note = one_class_note(recordings, args.rates)
    if note:
        print(f"\n{note}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
