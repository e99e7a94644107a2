"""The event filters around the fixation classifier (ortho_drake/gaze/fixation_filters.py), the
pipeline that chains them, its decision delay, and the GMM pipeline against I-VT on eye data
from published statistics (ortho_drake/gaze/eye_movements.py)."""

import dataclasses as dc
import math

import numpy as np
import pytest

from ortho_drake.builders.attention_pipeline import run_gaze_only
from ortho_drake.config.scenario import SegmenterConfig, load_scenario
from ortho_drake.gaze.eye_movements import record
from ortho_drake.gaze.fixation import (
    FIXATION,
    INVALID,
    SACCADE,
    AttentionLevel,
    FixationPipeline,
    OnlineFixationSegmenter,
    allocation_weight,
    without_filters,
)
from ortho_drake.gaze.fixation_evaluation import RATES, kappa
from ortho_drake.gaze.fixation_filters import GapFill, MergeAndDiscard, MovingMedian, Sample
from ortho_drake.gaze.scene import is_surgery

P = 1.0 / 30.0  # the HoloLens 2's sample period


def _dir(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([np.cos(a), np.sin(a), 0.0])


def _stream(stage, samples):
    """Every sample through the stage, with the time each came out (None: at flush)."""
    out = []
    for s in samples:
        out += [(o, s.t) for o in stage.push(s)]
    out += [(o, None) for o in stage.flush()]
    return out


def test_gap_fill_interpolates_short_losses_only():
    samples = [Sample(k * P, _dir(0.1 * k), True, label=3) for k in range(4)]
    samples += [Sample(k * P, None, False) for k in (4, 5)]  # 67 ms lost: a gap
    samples += [Sample(k * P, _dir(0.1 * k), True, label=3) for k in (6, 7)]
    samples += [Sample(k * P, None, False) for k in (8, 9, 10)]  # 100 ms: tracking lost
    samples += [Sample(11 * P, _dir(1.1), True, label=3)]
    out = _stream(GapFill(0.075), samples)
    assert [o.t for o, _ in out] == [s.t for s in samples]  # each once, in order
    by_t = {round(o.t / P): (o, when) for o, when in out}
    for k in (4, 5):
        o, when = by_t[k]
        assert o.valid and o.filled and o.label == 3 and when == pytest.approx(6 * P)
        np.testing.assert_allclose(o.direction, _dir(0.1 * k), atol=1e-6)  # on the line
    for k in (8, 9, 10):
        assert not by_t[k][0].valid and not by_t[k][0].filled
    assert by_t[10][1] == pytest.approx(10 * P)  # let go once the loss was too long
    assert [o.t for o, _ in _stream(GapFill(0.0), samples[:6])] == [s.t for s in samples[:6]]


def test_moving_median_removes_a_one_sample_spike_and_holds_one_sample():
    angles = [0.0, 0.0, 2.0, 0.0, 0.0]
    out = _stream(MovingMedian(3), [Sample(k * P, _dir(a), True) for k, a in enumerate(angles)])
    np.testing.assert_allclose(out[2][0].direction, _dir(0.0), atol=1e-12)
    assert [when for _, when in out[:4]] == pytest.approx([P, 2 * P, 3 * P, 4 * P])
    assert MovingMedian(1).push(Sample(0.0, _dir(2.0), True))[0].direction[1] > 0.03  # off


def _classified(classes, angles=None, dt=P):
    angles = angles or [0.0] * len(classes)
    return [Sample(k * dt, _dir(a), c != INVALID, cls=c)
            for k, (c, a) in enumerate(zip(classes, angles, strict=True))]


def _classes(classes, angles=None, **kw):
    stage = MergeAndDiscard(**{**dict(max_time=0.075, max_angle=0.5, min_duration=0.06), **kw})
    out = _stream(stage, _classified(classes, angles))
    assert [o.t for o, _ in out] == pytest.approx([k * P for k in range(len(classes))])
    return [o.cls for o, _ in out]


F, S, X = FIXATION, SACCADE, INVALID


def test_merge_joins_fixations_a_short_small_gap_apart():
    # One or two saccade samples (33 or 67 ms from the end of a fixation to the next): merged.
    assert _classes([S, F, F, S, F, F, S]) == [S, F, F, F, F, F, S]
    assert _classes([S, F, F, S, X, F, F, S]) == [S, F, F, F, X, F, F, S]  # invalid stays
    # Three (100 ms): not merged; and a gap of one sample but 1 deg apart: not merged.
    assert _classes([F, F, S, S, S, F, F]) == [F, F, S, S, S, F, F]
    assert _classes([F, F, S, F, F], [0, 0, 0.5, 1.0, 1.0]) == [F, F, S, F, F]
    assert _classes([F, F, S, F, F], max_time=0.0) == [F, F, S, F, F]  # merging off


def test_discard_drops_fixations_shorter_than_the_minimum():
    # One sample (33 ms) is not a fixation, two (67 ms) are; merged ones count together.
    assert _classes([S, F, S, S, S, F, F, S, S, S]) == [S, S, S, S, S, F, F, S, S, S]
    assert _classes([S, F, S, F, S, S, S]) == [S, F, F, F, S, S, S]
    assert _classes([S, F, S, S, S], min_duration=0.0) == [S, F, S, S, S]  # discarding off
    assert _classes([F, S, S, S]) == [S, S, S, S]  # one at the start too


def test_merge_and_discard_hold_samples_only_as_long_as_stated():
    # 30 Hz: a fixation's first sample comes out with its second (the one making it 60 ms);
    # a saccade sample after a fixation when the next sample cannot resume it any more.
    stage = MergeAndDiscard(0.075, 0.5, 0.06)
    out = _stream(stage, _classified([F, F, F, S, S, S, S]))
    when = {round(o.t / P): w for o, w in out}
    assert when[0] == pytest.approx(P) and when[1] == pytest.approx(P)
    assert when[2] == pytest.approx(2 * P)  # once it is a fixation, at once
    assert when[3] == pytest.approx(5 * P) and when[4] == pytest.approx(5 * P)  # 100 ms > 75
    assert when[5] == pytest.approx(5 * P) and when[6] == pytest.approx(6 * P)


def test_pipeline_with_filters_off_is_the_classifier_sample_by_sample():
    r = record(20.0, 90.0, 0.3, seed=2)
    raw = without_filters(SegmenterConfig())
    pipeline, classifier = FixationPipeline(raw), OnlineFixationSegmenter(raw)
    for t, d, v in zip(r.t, r.directions, r.valid, strict=True):
        out = pipeline.push(t, d, v)
        assert len(out) == 1 and out[0].t == t and out[0].cls == classifier.push(t, d, v)


@pytest.mark.parametrize("rate", [30.0, 120.0])
def test_every_sample_comes_out_once_in_order_within_the_stated_delay(rate):
    r = record(30.0, rate, 0.3, seed=3)
    pipeline = FixationPipeline(SegmenterConfig())
    bound = pipeline.delays(float(np.max(np.diff(r.t))))["any"]
    out, worst = [], 0.0
    for t, d, v in zip(r.t, r.directions, r.valid, strict=True):
        for s in pipeline.push(t, d, v):
            out.append(s.t)
            worst = max(worst, t - s.t)
    out += [s.t for s in pipeline.flush()]
    np.testing.assert_array_equal(out, r.t)
    assert 0.0 < worst <= bound + 1e-9, (worst, bound)


def test_gmm_pipeline_is_not_worse_than_ivt_at_any_rate():
    # The README's table at the headset's noise (0.3 deg), on 60 s of each rate.
    for rate in RATES:
        gmm, ivt = kappa(rate, 0.3, "gmm", duration=60.0), kappa(rate, 0.3, "ivt", duration=60.0)
        assert gmm >= ivt, (rate, gmm, ivt)
    # ... and the filters are what makes it hold at 60-120 Hz: without them I-VT wins at 120.
    raw = without_filters(SegmenterConfig())
    assert kappa(120.0, 0.1, "gmm", raw, 60.0) < kappa(120.0, 0.1, "ivt", raw, 60.0)


def _distracted_at_5s(seed: int, rate: float):
    """The surgeon at home, looking away from 5 s to 10 s, through a headset at ``rate``."""
    return load_scenario(scenario_text=f"{{seed: {seed}, eye_tracker: {{rate: {rate}}}, "
                                       "protocol: {distraction_onset: time, distraction_start: "
                                       "5.0, distraction_duration: 5.0}}")


@pytest.mark.parametrize("rate", [30.0, 90.0])
def test_the_delay_alone_slows_w_by_at_most_the_stated_bound(rate):
    # The online w against w from the same final classes at the samples' own times: the
    # difference is the delay alone, whatever the filters did to the classes.
    s = _distracted_at_5s(seed=1, rate=rate)
    logs = run_gaze_only(s, 8.0)
    t, w = logs["t_w"], logs["w"][:, 0]
    level, c = AttentionLevel(s.attention, s.segmenter.max_gap), logs["classified"]
    undelayed = np.array([allocation_weight(level.push(
        ti, valid > 0.5, cls == FIXATION and is_surgery(int(label)))[1], s.attention.alpha0,
        s.attention.alpha1) for ti, cls, label, valid in c])
    online = t[(t > 5.0) & (w < 0.5)][0]
    at_once = c[(c[:, 0] > 5.0) & (undelayed < 0.5), 0][0]
    stated = FixationPipeline(s.segmenter).delays(1.0 / rate)["saccade"]
    assert 0.0 < online - at_once <= stated, (online, at_once, stated)


def _fall(scenario, start: float) -> float:
    logs = run_gaze_only(scenario, start + 4.0, log_period=0.004)
    t, w = logs["t_w"], logs["w"][:, 0]
    return float(t[(t > start) & (w < 0.5)][0] - start)


@pytest.mark.parametrize("seed", [0, 1])
def test_w_answers_a_distraction_late_by_at_most_the_stated_delay(seed):
    s = _distracted_at_5s(seed, 30.0)
    stated = FixationPipeline(s.segmenter).delays(1.0 / s.eye_tracker.rate)["saccade"]
    filtered = _fall(s, 5.0)
    unfiltered = _fall(dc.replace(s, segmenter=without_filters(s.segmenter)), 5.0)
    assert filtered - unfiltered <= stated, (filtered, unfiltered, stated)
    assert filtered < 2.5  # and it does answer: w falls within about the window T


@pytest.mark.parametrize("rate", [30.0, 60.0, 90.0])
def test_the_centred_speed_waits_one_sample_above_30_hz_and_uses_both_speeds(rate):
    """The speed window and the centred speed on (the filters off): at 30 Hz each sample is
    classified as it comes, on its own trailing speed; at 60 and 90 Hz it comes out with the
    next sample, classified on the geometric mean of its speed and the next one's."""
    r = record(20.0, rate, 0.3, seed=2)
    config = dc.replace(without_filters(SegmenterConfig()), centred_speed=True,
                        speed_window=SegmenterConfig().speed_window)
    pipeline = FixationPipeline(config)
    speeds = OnlineFixationSegmenter(config)  # the same speeds, computed alongside
    reference = OnlineFixationSegmenter(config)  # classifies on the centred speeds itself
    trailing, classes, late = [], {}, []
    for t, d, v in zip(r.t, r.directions, r.valid, strict=True):
        trailing.append((t, speeds.speed(t, d, v), speeds.span))
        for s in pipeline.push(t, d, v):
            classes[s.t] = s.cls
            late.append(t - s.t)
    for s in pipeline.flush():
        classes[s.t] = s.cls
    assert list(classes) == list(r.t)
    period = 1.0 / rate
    assert max(late) == (0.0 if rate == 30.0 else pytest.approx(period, abs=1e-3))
    for (t, speed, span), (_, after, _) in zip(trailing, trailing[1:] + [(None, None, 0)],
                                                strict=True):
        if speed is None:
            assert classes[t] == INVALID
            continue
        centred = math.sqrt(speed * after) if span > 1 and after is not None else speed
        assert classes[t] == reference.classify(t, centred), t
    assert pipeline.delays(period)["saccade"] - FixationPipeline(
        dc.replace(config, centred_speed=False)).delays(period)["saccade"] == pytest.approx(
        0.0 if rate == 30.0 else period)
