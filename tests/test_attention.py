"""Fixation segmentation, attention level, allocation weight, simulated gaze (paper Sec. III.B)."""

import os
import time

import numpy as np
import pytest
from sklearn.metrics import cohen_kappa_score
from sklearn.mixture import GaussianMixture

from ortho_drake.builders.attention_pipeline import run_gaze_only
from ortho_drake.config.scenario import AttentionConfig, SegmenterConfig, load_scenario
from ortho_drake.gaze.fixation import (
    FIXATION,
    GMM_REG_COVAR,
    INVALID,
    SACCADE,
    AttentionLevel,
    FixationPipeline,
    OnlineFixationSegmenter,
    allocation_weight,
    most_likely_component,
    segment_fixations,
    two_means_start,
)
from ortho_drake.gaze.gaze_behavior import TRUTH_FIXATION
from ortho_drake.gaze.sample import sample_period
from ortho_drake.gaze.scene import label_id
from ortho_drake.systems.controller.weight import AllocationWeight


def _aligned(logs):
    """Truth class and segmenter class for the same samples (by timestamp)."""
    truth = {round(r[0], 9): r for r in logs["truth"]}
    rows = [(truth[round(c[0], 9)], c) for c in logs["classified"] if round(c[0], 9) in truth]
    return (np.array([r[0][1] for r in rows]), np.array([r[1][1] for r in rows]),
            np.array([r[0] for r in rows]))


@pytest.mark.parametrize("rate", [30.0, 90.0])
def test_segmenter_agrees_with_ground_truth(rate):
    s = load_scenario(scenario_text=f"{{eye_tracker: {{rate: {rate}}}, protocol: "
                                    "{distraction_onset: time, distraction_start: 20.0, "
                                    "distraction_duration: 20.0}}")
    logs = run_gaze_only(s, 60.0)
    truth, seg, _ = _aligned(logs)
    assert len(truth) >= 0.99 * 60 * rate
    kappa = cohen_kappa_score(truth == TRUTH_FIXATION, seg == FIXATION)
    assert kappa >= 0.8, kappa
    assert np.sum(truth == 1) > 0.03 * len(truth)  # there are saccades to find


def test_plain_function_and_system_give_the_same_mask():
    s = load_scenario(scenario_text="{eye_tracker: {rate: 60.0}}")
    logs = run_gaze_only(s, 20.0)
    g = logs["gaze"]
    offline = segment_fixations(g[:, 0], g[:, 6:9], g[:, 1] > 0.5, s.segmenter, seed=s.seed)
    online = {round(c[0], 9): c[1] for c in logs["classified"]}
    system = np.array([online[round(t, 9)] for t in g[:, 0] if round(t, 9) in online])
    # Only the last samples may lack their class: those still inside the event filters when
    # the run ends, each also one poll of the ray caster and one of the segmenter behind.
    period = sample_period(s.eye_tracker.rate)
    latency = FixationPipeline(s.segmenter).delays(period)["any"] + 2 / s.segmenter.poll_rate
    classified = np.array([round(t, 9) in online for t in g[:, 0]])
    assert np.all(classified[:len(system)]), "a sample inside the run has no class"
    assert np.all(g[~classified, 0] > 20.0 - latency), g[~classified, 0]
    np.testing.assert_array_equal(offline[:len(system)], system)
    # Gaze points + eye positions give the same classes as directions.
    eye = g[:, 3:6] - g[:, 6:9]  # any point on each ray minus its direction
    ok = ~np.isnan(g[:, 3])
    a = segment_fixations(g[ok, 0], g[ok, 3:6], None, s.segmenter, eye_positions=eye[ok])
    b = segment_fixations(g[ok, 0], g[ok, 6:9], None, s.segmenter)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("weights, disengaged", [([1.0, 0.0, 0.0], False),
                                                 ([0.6, 0.2, 0.2], True)])
def test_alpha_matches_the_truth_share_of_fixation_time_on_surgery(weights, disengaged):
    # Steady patterns: on task throughout; or distracted throughout, half the fixations on the
    # display. The truth share counts the inter-sample time of truth fixations on surgery.
    text = (f"{{gaze: {{target_weights: {weights}, offtask_glance_rate: 0.0, "
            f"disengagement: 0.5}}, protocol: ")
    text += ("{distraction_onset: time, distraction_start: 0.0, distraction_duration: 100.0}}"
             if disengaged else "{distraction_duration: 0.0}}")
    s = load_scenario(scenario_text=text)
    logs = run_gaze_only(s, 40.0)
    tr = logs["truth"]
    dt = np.diff(tr[:, 0], prepend=tr[0, 0])
    # The AR drill is shown 16 mm across, 1.5 deg at the eye: at the headset's 1.5 deg RMS
    # accuracy its fixations land on the haptic device behind it, off the field, as they would
    # on a real headset; the share counts the vertebra and the path.
    seen = np.isin(tr[:, 2], [label_id("vertebra"), label_id("path")])
    on = (tr[:, 1] == TRUTH_FIXATION) & (tr[:, 3] == 1.0) & seen
    steady = tr[:, 0] > 5.0
    share = np.sum(dt[steady & on]) / np.sum(dt[steady])
    alpha = logs["alpha_raw"][logs["t_alpha_raw"] > 5.0, 0]
    assert np.mean(alpha) == pytest.approx(share, abs=0.05)


def test_attention_level_follows_eq_1_on_a_known_sequence():
    level = AttentionLevel(AttentionConfig(T=1.0, ema_time=0.0), max_gap=0.3)
    times = np.arange(0, 2.0001, 0.1)
    for t in times:
        alpha, alpha_bar = level.push(t, True, bool(t < 1.05))
    # W(T) = [t - T, t] is closed: the sample at 1.0 s (interval 0.9-1.0 s) is in it.
    assert alpha == pytest.approx(0.1)
    level = AttentionLevel(AttentionConfig(T=1.0, ema_time=0.0), max_gap=0.3)
    for t in times:
        alpha, _ = level.push(t, True, True)
    # 11 samples in [1, 2]: 1.1 by the sum, clipped to 1 (one interval straddles the edge).
    assert alpha == 1.0
    ema = AttentionLevel(AttentionConfig(T=1.0, ema_time=0.5), max_gap=0.3)
    for t in times:
        _, alpha_bar = ema.push(t, True, True)
    assert 0.0 < alpha_bar < 1.0


def test_weight_is_eq_2_exactly():
    c = AttentionConfig(alpha0=0.1, alpha1=0.9)
    system = AllocationWeight(c)
    ctx = system.CreateDefaultContext()
    for a in np.linspace(-0.1, 1.1, 49):
        system.get_input_port().FixValue(ctx, [a])
        w = system.get_output_port().Eval(ctx)[0]
        expected = 0.0 if a < 0.1 else 1.0 if a > 0.9 else (a - 0.1) / 0.8
        assert w == expected == allocation_weight(a, 0.1, 0.9)
    system.get_input_port().FixValue(ctx, [np.nan])  # passed on: the haptic law faults on it
    assert np.isnan(system.get_output_port().Eval(ctx)[0])


def test_all_invalid_gaze_drives_alpha_and_w_to_zero_without_error():
    s = load_scenario()
    samples = np.zeros((300, 15))
    samples[:, 0] = np.arange(300) / 30.0
    samples[:, 5] = 1.0  # valid = 0 everywhere
    logs = run_gaze_only(s, 10.0, samples=samples)
    assert np.all(logs["classified"][:, 1] == INVALID)
    assert np.max(logs["alpha"]) == 0.0 and np.max(logs["w"]) == 0.0


def test_segmenter_rejects_bad_timestamps_and_directions():
    seg = OnlineFixationSegmenter(SegmenterConfig())
    assert seg.push(0.0, [0, 1, 0], True) == INVALID  # no speed yet
    assert seg.push(0.033, [0, 1, 0.001], True) == FIXATION  # fallback threshold (no GMM)
    assert seg.push(0.066, [1, 0, 0], True) == SACCADE
    with pytest.raises(ValueError, match=r"t = 0\.066 s: timestamps must increase"):
        seg.push(0.066, [0, 1, 0], True)
    with pytest.raises(ValueError, match=r"t = 0\.05 s: timestamps must increase"):
        seg.push(0.05, [0, 1, 0], True)
    with pytest.raises(ValueError, match="has no length"):
        seg.push(0.1, [0, 0, 0], True)
    with pytest.raises(ValueError, match="has no length or is not finite"):
        seg.push(0.2, [np.nan, 1, 0], True)
    assert seg.push(0.3, [np.nan, np.nan, np.nan], False) == INVALID  # invalid: not looked at
    with pytest.raises(ValueError, match="N x 3"):
        segment_fixations([0.0, 0.1], np.zeros((3, 3)))


def test_gmm_refits_on_schedule_and_detects_a_single_cluster():
    rng = np.random.default_rng(0)
    cfg = SegmenterConfig(refit_interval=1.0, min_samples=30)
    seg = OnlineFixationSegmenter(cfg)
    d = np.array([0.0, 1.0, 0.0])
    for k in range(1, 301):  # 10 s of pure fixation noise at 30 Hz
        d = d + rng.normal(0, 0.002, 3)
        seg.push(k / 30.0, d, True)
    assert seg.refits == 9  # at 1 s (30 samples there), 2 s, ..., 9 s: each >= min_samples
    assert seg.single_cluster  # one cluster: classified by the fallback threshold
    # Saccades begin: the next fresh fit finds the two clusters.
    for k in range(301, 601):
        d = d + (rng.normal(0, 0.1, 3) if k % 9 == 0 else rng.normal(0, 0.002, 3))
        seg.push(k / 30.0, d, True)
    assert not seg.single_cluster


def test_the_segmenters_prediction_is_scikit_learns():
    # Fixation and saccade speeds (deg/s), as the segmenter fits them; every speed from 0 to
    # 600 deg/s and the boundary between the clusters, where a different computation of the
    # log probabilities would first disagree.
    rng = np.random.default_rng(3)
    speeds = np.r_[rng.gamma(4.0, 2.5, 500), rng.normal(180.0, 60.0, 80)][:, None]
    model = GaussianMixture(2, reg_covar=1.0, random_state=0).fit(speeds)
    xs = np.r_[np.linspace(0.0, 600.0, 6001), rng.uniform(20.0, 80.0, 2000)]
    ours = [most_likely_component(model, x) for x in xs]
    theirs = model.predict(xs[:, None])
    assert np.array_equal(ours, theirs)
    assert 0 < np.sum(theirs == theirs[0]) < len(xs)  # both components win somewhere


def test_the_gmm_finds_two_clusters_on_the_surgeons_gaze_and_keeps_them():
    # A fit started on the extremes put a component on the one fastest sample, with zero
    # variance; warm-started, it stayed there (weight -> 0 once the sample left the history)
    # and the segmenter fell back to its fixed threshold for the rest of the trial.
    s = load_scenario(scenario_text="{gaze: {offtask_glance_rate: 0.0}, protocol: {"
                      "distraction_onset: time, distraction_start: 10.0, "
                      "distraction_duration: 12.0}}")
    g = run_gaze_only(s, 25.0)["gaze"]
    seg = OnlineFixationSegmenter(s.segmenter, s.seed)
    fits = []
    for row in g:
        refits = seg.refits
        seg.push(float(row[0]), row[6:9], row[1] > 0.5)
        if seg.refits > refits:
            fits.append((seg.single_cluster, seg.fixation_mean,
                         float(seg.model.means_.max()), float(seg.model.weights_.min())))
    assert len(fits) >= 22  # once a second from the first 30 samples on
    for single, fixation_mean, saccade_mean, weight in fits:
        assert not single and 3.0 < fixation_mean < 20.0 and saccade_mean > 80.0
        assert weight > 0.05


def test_a_fresh_fit_starts_from_the_two_means_partition_without_a_kmeans_fit(monkeypatch):
    """The fresh GMM's start: the speeds' two-means partition (a threshold at the midpoint of
    its two means), found directly; scikit-learn's KMeans (20-40 ms, a stall of a hardware
    run's 1 kHz loop) is not called."""
    rng = np.random.default_rng(5)
    x = np.r_[rng.gamma(2.0, 3.0, 560), rng.normal(180.0, 60.0, 40)].clip(0.1)
    weights, precisions = two_means_start(x, np.percentile(x, [25.0, 95.0]))
    low_share = weights[0]
    threshold = np.sort(x)[int(round(low_share * len(x))) - 1]
    low = x <= threshold
    # A fixed point of Lloyd's iteration: the threshold is the midpoint of the two means.
    assert x[low].max() <= 0.5 * (x[low].mean() + x[~low].mean()) < x[~low].min()
    np.testing.assert_allclose(precisions[:, 0, 0], 1.0 / (np.array(
        [x[low].var(), x[~low].var()]) + GMM_REG_COVAR))
    # All speeds equal: no partition, half the weight and the overall spread each.
    w, p = two_means_start(np.full(50, 3.0), np.array([3.0, 3.0]))
    np.testing.assert_array_equal(w, [0.5, 0.5])
    np.testing.assert_array_equal(p[:, 0, 0], [1.0 / GMM_REG_COVAR] * 2)

    import sklearn.mixture._base

    def no_kmeans(*args, **kwargs):
        raise AssertionError("a fresh fit ran KMeans")

    monkeypatch.setattr(sklearn.mixture._base.cluster, "KMeans", no_kmeans)
    segmenter = OnlineFixationSegmenter(SegmenterConfig(), seed=0)
    for k, speed in enumerate(x):
        segmenter._classify(k / 30.0, float(speed))
    assert segmenter.refits >= 19 and not segmenter.single_cluster
    means = np.sort(segmenter.model.means_[:, 0])
    assert means[0] < 15.0 and 120.0 < means[1] < 240.0



def _segmenter_classes(rows, background: bool, after_row=None,
                       extra_polls: int = 50) -> list[tuple]:
    """The FixationSegmenter alone, fed the logged ``gaze`` rows (30 Hz) each for 8 of its
    polls (250 Hz): the distinct samples it puts out, in order; ``after_row(k, output)`` is
    called after row k's polls. A background segmenter's worker is drained before the last
    polls."""
    from pydrake.systems.analysis import Simulator

    from ortho_drake.systems.controller.attention import FixationSegmenter

    s = load_scenario()
    segmenter = FixationSegmenter(s.segmenter, s.seed, background=background)
    sim = Simulator(segmenter)
    context = sim.get_mutable_context()
    period = 1.0 / s.segmenter.poll_rate
    out = []

    def poll(k, row):
        segmenter.get_input_port().FixValue(context, row)
        sim.AdvanceTo(k * period + 1e-9)  # the poll at k * period done
        value = tuple(segmenter.get_output_port().Eval(context))
        if not out or value != out[-1]:
            out.append(value)
        return value

    for k, row in enumerate(rows):
        for j in range(8 * k, 8 * k + 8):
            value = poll(j, row)
        if after_row is not None:
            after_row(k, segmenter, value)
    j = 8 * len(rows)
    while background and segmenter.process.outstanding:  # the process's last pushes
        time.sleep(0.001)
        poll(j, rows[-1])
        j += 1
    # One sample out per poll: a background pipeline's backlog (pushes not done within
    # PUSH_WAIT come out later, in a burst) needs a poll for each.
    drained = j
    for j in range(drained, drained + extra_polls + (len(rows) if background else 0)):
        poll(j, rows[-1])
    if background:
        segmenter.close()
    return out[1:]  # (the initial placeholder left out)


@pytest.fixture(scope="module")
def gaze_rows():
    """8 s of the simulated surgeon's gaze through the ray caster, a row per headset sample
    (refits at every second from the first)."""
    s = load_scenario(scenario_text="{protocol: {distraction_onset: time, "
                                    "distraction_start: 3.0, distraction_duration: 3.0}}")
    return run_gaze_only(s, 8.0)["gaze"]


def test_a_background_segmenter_puts_out_the_same_classes_in_the_same_order(gaze_rows):
    """A run paced at real time pushes each sample on the segmenter's worker thread (the
    refit off the 1 kHz loop): the samples and classes that come out are those of the
    segmenter that runs inside its poll, in the same order."""
    inside = _segmenter_classes(gaze_rows, background=False)
    assert len(inside) > 150 and {c[1] for c in inside} >= {FIXATION, SACCADE}
    assert _segmenter_classes(gaze_rows, background=True) == inside


def test_a_slow_push_does_not_hold_the_loop(gaze_rows):
    """The pipeline's process stopped (SIGSTOP) for 0.4 s of polls, as a slow refit would hold
    it: the polls go on, nothing sent after the stop comes out (the order is kept), and once it
    goes on (SIGCONT) everything comes out as it would have. Run inside the poll, a slow push
    holds the poll itself."""
    import signal

    inside = _segmenter_classes(gaze_rows, background=False)
    k_stop = 60
    held = float(gaze_rows[k_stop, 0])

    seen = []

    def stop_and_go(k, segmenter, output):
        pid = segmenter.process.process.pid
        if k == k_stop - 1:
            time.sleep(0.2)  # it answers everything sent so far (0.1 ms a sample)
            os.kill(pid, signal.SIGSTOP)
        elif k == k_stop + 12:
            seen.append(output)
            os.kill(pid, signal.SIGCONT)  # (before any check: a stopped child never ends)

    assert _segmenter_classes(gaze_rows, background=True, after_row=stop_and_go) == inside
    # Nothing from the stop on was out after 0.4 s of polls: still a sample before it.
    assert seen[0][0] < held and seen[0] in inside

