"""The evaluation eye data (ortho_drake/gaze/eye_movements.py) against the published statistics it
is built from, and the I-VT baseline."""

import numpy as np
import pytest

from ortho_drake.config.scenario import SegmenterConfig
from ortho_drake.gaze.eye_movements import (
    BLINK,
    DT,
    FIXATION,
    SACCADE,
    pink_noise,
    record,
    simulate_eye,
)
from ortho_drake.gaze.fixation import FIXATION as FIX
from ortho_drake.gaze.fixation import INVALID, IVT_THRESHOLD, segment_fixations, without_filters
from ortho_drake.gaze.fixation import SACCADE as SAC


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(m == 1), np.flatnonzero(m == -1), strict=True))


@pytest.fixture(scope="module")
def eye():
    return simulate_eye(600.0, seed=2)


def test_saccades_follow_the_main_sequence(eye):
    angles, label, _ = eye
    checked = 0
    for a, b in _runs(label == SACCADE):
        if a == 0 or b >= len(label) or (label[a - 1] == BLINK) or (label[b] == BLINK):
            continue
        amplitude = float(np.linalg.norm(angles[b - 1] - angles[a - 1]))
        duration_ms = (b - a) * DT * 1e3
        assert duration_ms == pytest.approx(2.2 * amplitude + 21, abs=1.0)  # Carpenter 1988
        speed = np.linalg.norm(np.diff(angles[a - 1:b], axis=0), axis=1).max() / DT
        assert speed == pytest.approx(1.875 * amplitude / (duration_ms * 1e-3), rel=0.05)
        checked += 1
    assert checked > 500


def test_fixation_durations_and_blinks_have_the_published_rates(eye):
    _, label, closed = eye
    blinks = _runs(label == BLINK)
    assert len(blinks) / 10.0 == pytest.approx(15.0, rel=0.25)  # per minute
    assert all(0.1 - 2 * DT <= (b - a) * DT <= 0.4 + 4 * DT for a, b in blinks)
    # Fixations between two gaze shifts (a blink cuts some short): median near 250 ms.
    fixations = [(b - a) * DT for a, b in _runs(label == FIXATION)]
    assert np.median(fixations) == pytest.approx(0.25, rel=0.25)
    assert np.all(label[closed] == BLINK)


def test_tracker_noise_is_1_over_f_with_the_asked_rms():
    x = pink_noise(2**14, 0.3, np.random.default_rng(0))
    assert np.sqrt(np.mean(x**2)) == pytest.approx(0.3)
    power = np.abs(np.fft.rfft(x))[1:] ** 2
    f = np.arange(1, len(power) + 1)
    slope = np.polyfit(np.log(f), np.log(power), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.15)


def test_recordings_sample_one_eye_at_every_rate_with_truth_and_validity():
    a, b = record(20.0, 30.0, 0.1, seed=4), record(20.0, 120.0, 0.1, seed=4)
    again = record(20.0, 30.0, 0.1, seed=4)
    np.testing.assert_array_equal(a.directions, again.directions)
    assert len(b.t) == 4 * len(a.t)
    # The same eye: at the common sample times the two differ only by the trackers' noise.
    gap = np.degrees(np.arccos(np.clip(np.sum(a.directions * b.directions[::4], axis=1), -1, 1)))
    assert np.median(gap[a.valid & b.valid[::4]]) < 0.5
    assert np.allclose(np.linalg.norm(b.directions, axis=1), 1.0)
    assert not b.valid.all() and set(np.unique(b.truth[~b.valid])) == {BLINK}
    assert (b.truth == FIXATION).mean() == pytest.approx(0.74, abs=0.1)


def test_ivt_splits_at_its_threshold_with_the_gmm_segmenters_validity_rules():
    # The classifier alone (no event filters: gap fill-in would fill the blink sample).
    raw = without_filters(SegmenterConfig())
    rate = 100.0
    t = np.arange(40) / rate
    speed = np.where(np.arange(40) < 20, 0.5 * IVT_THRESHOLD, 2.0 * IVT_THRESHOLD)
    angle = np.radians(np.cumsum(speed / rate))
    directions = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(40)])
    valid = np.ones(40, bool)
    valid[10] = False
    labels = segment_fixations(t, directions, valid, raw, method="ivt")
    assert labels[0] == INVALID and labels[10] == INVALID  # no speed yet; a blink sample
    assert np.all(labels[1:10] == FIX) and np.all(labels[11:20] == FIX)
    assert np.all(labels[21:] == SAC)
    with pytest.raises(ValueError, match="method = 'hmm': must be 'gmm' or 'ivt'"):
        segment_fixations(t, directions, valid, method="hmm")
