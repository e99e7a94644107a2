"""Hand-labelled recordings in the Lund 2013 layout: the loader, the headset view, the scoring
rule, the command line; on files the tests write with scipy.io.savemat."""

import math
import warnings

import numpy as np
import pytest
import scipy.io
from sklearn.metrics import cohen_kappa_score

from ortho_drake.config.scenario import SegmenterConfig
from ortho_drake.gaze.fixation import FIXATION, segment_fixations
from ortho_drake.gaze.fixation_evaluation import main
from ortho_drake.gaze.labelled_recordings import (
    RecordingError,
    headset_view,
    load_recordings,
    one_class_labellings,
    recording_kappa,
    score,
    stimulus_means,
)

SCREEN = dict(sampFreq=500.0, screenDim=np.array([0.38, 0.30]),
              screenRes=np.array([1024.0, 768.0]), viewDist=0.67)


def _write(path, x, y, labels, **fields):
    pos = np.column_stack([np.full(len(x), np.nan), np.zeros(len(x)), np.zeros(len(x)), x, y,
                           labels])
    path.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(path, {"ETdata": {"pos": pos, **{**SCREEN, **fields}}})


def _viewing(seed: int, seconds: float = 20.0):
    """Free viewing at 500 Hz: fixations of 0.2-0.6 s on points of the screen (px, 0.05 px of
    jitter), 30-60 ms saccades between them; labels 1 and 2; a 0.1 s loss (0, 0) mid-way."""
    rng = np.random.default_rng(seed)
    x, y, labels = [], [], []
    at = rng.uniform([100, 100], [924, 668])
    while len(x) < seconds * 500:
        for _ in range(int(rng.uniform(0.2, 0.6) * 500)):
            p = at + rng.normal(0, 0.05, 2)
            x.append(p[0]), y.append(p[1]), labels.append(1)
        to = rng.uniform([100, 100], [924, 668])
        n = int(rng.uniform(0.03, 0.06) * 500)
        for k in range(1, n + 1):
            p = at + (to - at) * (0.5 - 0.5 * math.cos(math.pi * k / n))
            x.append(p[0]), y.append(p[1]), labels.append(2)
        at = to
    x, y, labels = (np.array(v[:int(seconds * 500)]) for v in (x, y, labels))
    lost = slice(len(x) // 2, len(x) // 2 + 50)
    x[lost], y[lost], labels[lost] = 0.0, 0.0, 5
    return x, y, labels


def test_pixels_become_rays_from_the_eye_and_lost_samples_are_invalid(tmp_path):
    x = np.array([512.0, 1024.0, 0.0, 512.0, 256.0])
    y = np.array([384.0, 384.0, 0.0, 768.0, 192.0])
    _write(tmp_path / "img" / "A1_labelled_RA.mat", x, y, [1, 1, 5, 2, 4])
    (rec,) = load_recordings(tmp_path)
    assert (rec.name, rec.stimulus, rec.rate, list(rec.labels)) == ("A1", "img", 500.0, ["RA"])
    np.testing.assert_array_equal(rec.valid, [True, True, False, True, True])
    np.testing.assert_allclose(rec.t, np.arange(5) / 500.0)
    # The screen's centre is straight ahead; its right edge 0.19 m to the side at 0.67 m.
    np.testing.assert_allclose(rec.directions[0], [0, 0, 1], atol=1e-15)
    assert math.degrees(math.atan2(rec.directions[1][0], rec.directions[1][2])) == \
        pytest.approx(math.degrees(math.atan(0.19 / 0.67)))
    np.testing.assert_allclose(rec.directions[3], np.array([0, 0.15, 0.67]) / math.hypot(
        0.15, 0.67))
    np.testing.assert_allclose(rec.directions[4], np.array([-0.095, -0.075, 0.67]) / np.linalg.norm(
        [-0.095, -0.075, 0.67]))
    np.testing.assert_array_equal(rec.labels["RA"], [1, 1, 5, 2, 4])


def test_two_coders_join_on_the_samples_they_share(tmp_path):
    x, y, labels = _viewing(0, 2.0)
    other = np.where(labels == 1, 1, 3)
    _write(tmp_path / "dots" / "B2_trial1_labelled_MN.mat", x, y, labels)
    _write(tmp_path / "dots" / "B2_trial1_labelled_RA.mat", x[:-1], y[:-1], other[:-1])
    (rec,) = load_recordings(tmp_path)
    assert sorted(rec.labels) == ["MN", "RA"] and len(rec.t) == len(x) - 1
    np.testing.assert_array_equal(rec.labels["RA"], other[:-1])
    # Different gaze in the two files is not one recording.
    _write(tmp_path / "dots" / "B2_trial1_labelled_RA.mat", x + 1.0, y, other)
    with pytest.raises(RecordingError, match="B2_trial1_labelled_RA.mat: not the same gaze "
                                             "samples as coder MN's file of B2_trial1"):
        load_recordings(tmp_path)


def test_the_headset_view_keeps_every_kth_sample_with_the_stated_noise(tmp_path):
    x, y, labels = _viewing(1, 10.0)
    _write(tmp_path / "img" / "C3_labelled_RA.mat", x, y, labels)
    (rec,) = load_recordings(tmp_path)
    index, t, d, valid = headset_view(rec, 30.0, 0.0)
    np.testing.assert_array_equal(index, np.arange(0, 5000, 17))  # 29.4 Hz
    np.testing.assert_allclose(d, rec.directions[index], atol=1e-15)  # no noise: the same
    index, t, d, valid = headset_view(rec, 30.0, 0.5, seed=3)
    angle = np.degrees(np.arccos(np.clip(np.sum(d * rec.directions[index], 1), -1, 1)))
    # Two axes of 0.5 deg RMS each: the angle's RMS is 0.5 * sqrt(2).
    assert np.sqrt(np.mean(angle ** 2)) == pytest.approx(0.5 * math.sqrt(2), rel=0.1)
    again = headset_view(rec, 30.0, 0.5, seed=3)[2]
    np.testing.assert_array_equal(d, again)  # seeded: the same noise in every process


def test_the_score_is_the_sample_weighted_mean_of_each_recordings_coder_mean(tmp_path):
    recordings = []
    for k, seconds in enumerate((6.0, 14.0)):
        x, y, labels = _viewing(10 + k, seconds)
        second = labels.copy()
        second[::50] = 3  # the second coder disagrees here and there
        _write(tmp_path / "img" / f"D{k}_labelled_MN.mat", x, y, labels)
        _write(tmp_path / "img" / f"D{k}_labelled_RA.mat", x, y, second)
    recordings = load_recordings(tmp_path)
    config = SegmenterConfig()
    expected, weights = [], []
    for rec in recordings:
        index, t, d, valid = headset_view(rec, 30.0, 0.3)
        found = (segment_fixations(t, d, valid, config) == FIXATION)[valid]
        expected.append(np.mean([cohen_kappa_score(lab[index][valid] == 1, found)
                                 for lab in rec.labels.values()]))
        weights.append(valid.sum())
    result = score(recordings, 30.0, 0.3, "gmm", config)
    assert list(result) == ["img"]
    assert result["img"] == pytest.approx(np.average(expected, weights=weights), rel=1e-12)
    # The detectors find the saccades (at 29.4 Hz one sample or two of each); the I-VT baseline
    # at 45 deg/s through the same path, and at 1000 deg/s, where it finds none: kappa ~ 0.
    assert result["img"] > 0.5
    assert score(recordings, 30.0, 0.3, "ivt")["img"] > 0.5
    assert abs(score(recordings, 30.0, 0.3, "ivt", ivt_threshold=1000.0)["img"]) < 0.1


def test_the_command_line_prints_a_row_per_kind_and_detector(tmp_path, capsys):
    for kind in ("img", "video"):
        x, y, labels = _viewing(20, 6.0)
        _write(tmp_path / kind / f"E_{kind}_labelled_RA.mat", x, y, labels)
    assert main(["--data", str(tmp_path), "--rates", "30,60", "--noises", "0.3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| stimulus, detector | 30 Hz, 0.3° | 60 Hz, 0.3° |"
    assert [line.split(" |")[0] for line in lines[2:]] == [
        "| img, GMM pipeline", "| img, I-VT 45 deg/s", "| video, GMM pipeline",
        "| video, I-VT 45 deg/s"]


@pytest.mark.parametrize("make, message", [
    (lambda d: None, "no <name>_labelled_<coder>.mat files"),
    (lambda d: (d / "img").mkdir() or (d / "img" / "F_labelled_RA.mat").write_text("no"),
     "F_labelled_RA.mat: not a readable MATLAB file"),
    (lambda d: _write(d / "img" / "G_labelled_RA.mat", [1.0, 2.0], [1.0, 2.0], [1, 1],
                      viewDist=0.0), "G_labelled_RA.mat: ETdata.viewDist = 0.0, must be > 0"),
    (lambda d: (d / "img").mkdir() or scipy.io.savemat(d / "img" / "H_labelled_RA.mat",
                                                       {"ETdata": {"pos": np.zeros((3, 6))}}),
     "H_labelled_RA.mat: ETdata has no field 'sampFreq'"),
    (lambda d: (d / "img").mkdir() or scipy.io.savemat(d / "img" / "J_labelled_RA.mat",
                                                       {"other": np.zeros(3)}),
     "J_labelled_RA.mat: no ETdata struct in it"),
])
def test_a_bad_folder_or_file_is_named_with_what_is_wrong(tmp_path, capsys, make, message):
    make(tmp_path)
    with pytest.raises(RecordingError, match=message):
        load_recordings(tmp_path)
    assert main(["--data", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_bad_rates_and_a_missing_folder_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--data", str(tmp_path), "--rates", "thirty"])
    assert stop.value.code == 2 and "'thirty': expected numbers" in capsys.readouterr().err
    from ortho_drake.gaze.fixation_bound import main as bound_main

    for command in (main, bound_main):  # a rate of 0 Hz keeps no sample: refused by both
        with pytest.raises(SystemExit) as stop:
            command(["--data", str(tmp_path), "--rates", "30,0"])
        assert stop.value.code == 2
        assert "'30,0': every rate must be > 0 Hz" in capsys.readouterr().err
    assert main(["--data", str(tmp_path / "none")]) == 2
    assert "not a folder" in capsys.readouterr().err


def _participants(tmp_path, n: int = 5, shuffled: bool = False, second_coder=None):
    """``n`` participants' free viewing in img/ (P<i>_img_labelled_RA.mat); ``shuffled``: the
    labels in a random order, nothing to do with the gaze."""
    rng = np.random.default_rng(7)
    for i in range(n):
        x, y, labels = _viewing(seed=20 + i)
        if shuffled:
            labels = rng.permutation(labels)
        _write(tmp_path / "img" / f"P{i}_img_labelled_RA.mat", x, y, labels)
        if second_coder is not None:
            _write(tmp_path / "img" / f"P{i}_img_labelled_MN.mat", x, y, second_coder(labels))


@pytest.mark.parametrize("rate", [30.0, 120.0])
def test_the_bound_learns_the_coders_labels_from_the_gaze_and_nothing_from_noise(tmp_path, rate):
    """The learner, trained on the other participants, finds the fixations of labels that
    follow the gaze, and none of labels that do not: it learns from the samples."""
    from ortho_drake.gaze.fixation_bound import bound

    _participants(tmp_path / "real")
    _participants(tmp_path / "shuffled", shuffled=True)
    learned = bound(load_recordings(tmp_path / "real"), rate, 0.1, look_ahead=1 / 30)["img"]
    chance = bound(load_recordings(tmp_path / "shuffled"), rate, 0.1, look_ahead=1 / 30)["img"]
    assert learned > 0.8 and abs(chance) < 0.15, (learned, chance)


@pytest.mark.parametrize("rate", [30.0, 90.0, 150.0])
def test_the_learners_context_is_the_same_span_of_time_at_every_rate(rate):
    """A gaze that jumps once: the speed over the longest window back stays raised for five
    periods of 33 ms after the jump at every rate (not five samples), the neighbour two periods
    ahead sees it 67 ms early; above 30 Hz the one-sample speeds are columns too."""
    from ortho_drake.gaze.fixation_bound import features

    n, jump = int(rate), int(rate) // 2  # one second, the jump half-way
    d = np.tile([0.0, 0.0, 1.0], (n, 1))
    d[jump:, 0] = 0.01
    d /= np.linalg.norm(d, axis=1)[:, None]
    unit = round(rate / 30)
    f = features(d, np.ones(n, bool), rate, look_ahead=0.1)
    raised = np.flatnonzero(np.nan_to_num(f[:, 4]) > 1.0)  # speed over 5 periods back
    assert (raised[0], len(raised)) == (jump, 5 * unit)
    ahead_2 = np.flatnonzero(np.nan_to_num(f[:, 5 + 3 + 1]) > 1.0)  # 33 ms speed 2 periods on
    assert ahead_2[0] == jump - 2 * unit
    assert f.shape[1] == 15 + (2 * unit + 1 + 2 if unit > 1 else 0)


def test_the_coders_agreement_is_their_kappa_on_the_samples_the_rate_keeps(tmp_path):
    from ortho_drake.gaze.fixation_bound import coder_agreement

    flip = np.zeros(10000, bool)
    flip[::7] = True  # the second coder differs on every 7th sample at 500 Hz
    _participants(tmp_path, n=2, second_coder=lambda labels: np.where(
        flip[:len(labels)], np.where(labels == 1, 2, 1), labels))
    expected, n = 0.0, 0
    for rec in load_recordings(tmp_path):
        index = np.arange(0, len(rec.t), 17)
        keep = rec.valid[index]
        a, b = (rec.labels[c][index][keep] == 1 for c in ("MN", "RA"))
        expected += cohen_kappa_score(a, b) * keep.sum()
        n += keep.sum()
    agreement = coder_agreement(load_recordings(tmp_path), 30.0)["img"]
    assert agreement == pytest.approx(expected / n) and 0.3 < agreement < 0.95


def test_the_bound_needs_a_participant_for_each_fold_and_says_how_many_it_has(tmp_path, capsys):
    from ortho_drake.gaze.fixation_bound import main as bound_main

    _participants(tmp_path, n=3)
    assert bound_main(["--data", str(tmp_path), "--noises", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "img: 3 participants (['P0', 'P1', 'P2'])" in err and "at least 4" in err


def test_the_scoring_rule_weights_recordings_by_samples_and_leaves_undefined_kappas_out():
    rows = [("img", [0.5, math.nan], 100), ("img", [0.8, 0.6], 300), ("dots", [math.nan], 50),
            ("dots", [0.2], 10), ("video", [math.nan, math.nan], 20)]
    means = stimulus_means(rows)
    assert list(means) == ["dots", "img", "video"]
    assert means["img"] == pytest.approx((100 * 0.5 + 300 * 0.7) / 400)
    assert means["dots"] == pytest.approx(0.2)  # the undefined recording weighs nothing
    assert math.isnan(means["video"])


def test_a_kappa_is_sklearns_where_defined_and_quietly_nan_where_both_give_one_class():
    rng = np.random.default_rng(3)
    a, b = rng.random(200) < 0.6, rng.random(200) < 0.4
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning from scikit-learn on any of these
        assert recording_kappa(a, b) == pytest.approx(cohen_kappa_score(a, b), abs=1e-15)
        none, every = np.zeros(50, bool), np.ones(50, bool)
        assert math.isnan(recording_kappa(none, none)) and math.isnan(recording_kappa(every, every))
        assert math.isnan(recording_kappa(none[:0], none[:0]))
        # One class each but not the same one: the expected agreement is 0, kappa is 0.
        assert recording_kappa(none, every) == 0.0
        assert recording_kappa(none, a[:50]) == pytest.approx(cohen_kappa_score(none, a[:50]))


def test_the_command_line_names_the_labellings_with_one_class_only(tmp_path, capsys):
    x, y, labels = _viewing(21, 6.0)
    _write(tmp_path / "img" / "K_img_labelled_RA.mat", x, y, labels)
    # A coder who called nothing a fixation (as in moving-dot recordings): a detector that
    # finds none either has an undefined kappa there, which the rule leaves out and says.
    _write(tmp_path / "dots" / "L_dots_labelled_MN.mat", x, y, np.where(labels == 1, 4, labels))
    recordings = load_recordings(tmp_path)
    assert one_class_labellings(recordings, 30.0) == [("dots", "L_dots", "MN")]
    assert main(["--data", str(tmp_path), "--rates", "30", "--noises", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "At 30 Hz, 1 labelling(s) hold one class only" in out and "dots/L_dots (MN)" in out
    _write(tmp_path / "dots" / "L_dots_labelled_MN.mat", x, y, labels)
    assert one_class_labellings(load_recordings(tmp_path), 30.0) == []
    assert main(["--data", str(tmp_path), "--rates", "30", "--noises", "0.3"]) == 0
    assert "one class only" not in capsys.readouterr().out


def test_the_evaluation_runs_by_its_short_name_too(tmp_path, capsys, monkeypatch):
    import runpy

    x, y, labels = _viewing(22, 6.0)
    _write(tmp_path / "img" / "M_img_labelled_RA.mat", x, y, labels)
    monkeypatch.setattr("sys.argv", ["fixation_evaluation", "--data", str(tmp_path), "--rates",
                                     "30", "--noises", "0.3"])
    with pytest.raises(SystemExit) as stop:
        runpy.run_module("ortho_drake.fixation_evaluation", run_name="__main__")
    assert stop.value.code == 0
    assert "| img, GMM pipeline |" in capsys.readouterr().out


def test_features_of_a_recording_shorter_than_the_look_ahead_are_missing_not_an_error():
    from ortho_drake.gaze.fixation_bound import features

    d = np.tile([0.0, 0.0, 1.0], (5, 1))
    d[:, 0] = np.linspace(0, 0.01, 5)
    d /= np.linalg.norm(d, axis=1)[:, None]
    f = features(d, np.ones(5, bool), 30.0, look_ahead=10 / 30)
    near = features(d, np.ones(5, bool), 30.0, look_ahead=2 / 30)
    # The speeds 5 to 10 samples ahead: none in 5 samples; the nearer ones as with 2 ahead.
    assert f.shape[0] == 5 and np.isnan(f[:, 5 + 3 + 4:5 + 3 + 10]).all()
    np.testing.assert_array_equal(f[:, :5 + 3 + 2], near[:, :5 + 3 + 2])


def test_the_bound_prints_a_table_row_per_kind_and_bound(tmp_path, capsys):
    from ortho_drake.gaze.fixation_bound import main as bound_main

    _participants(tmp_path, n=4, second_coder=lambda labels: labels)
    assert bound_main(["--data", str(tmp_path), "--noises", "0.1,0.3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| stimulus | 30 Hz, 0.1° | 30 Hz, 0.3° |"
    assert [line.split(" |")[0] for line in lines[2:4]] == ["| img, the learner",
                                                            "| img, the coders"]
    # Two coders who agree on every sample: kappa 1 in both columns; the learner well above 0.
    assert lines[3] == "| img, the coders | 1.00 | 1.00 |"
    assert all(float(v) > 0.8 for v in lines[2].strip(" |").split(" | ")[1:])


def test_the_learner_is_given_the_pipelines_answer_and_so_starts_from_it(tmp_path):
    """Coders who labelled exactly what the pipeline finds (at the kept samples, through the same
    headset view): the learner, which sees the pipeline's answer, agrees with them (kappa ~ 1),
    whatever the gaze features alone would make of it."""
    from ortho_drake.gaze.fixation_bound import bound, pipeline_columns

    for i in range(4):
        x, y, labels = _viewing(seed=40 + i)
        _write(tmp_path / "img" / f"Q{i}_img_labelled_RA.mat", x, y, labels)
    for rec in load_recordings(tmp_path):
        index, t, d, valid = headset_view(rec, 30.0, 0.3)
        found = segment_fixations(t, d, valid, SegmenterConfig()) == FIXATION
        x, y, labels = _viewing(seed=40 + int(rec.name[1]))
        labels[index] = np.where(found, 1, 2)  # the pipeline's answer where the view looks
        _write(tmp_path / "img" / f"{rec.name}_labelled_RA.mat", x, y, labels)
    assert bound(load_recordings(tmp_path), 30.0, 0.3, look_ahead=0.0)["img"] > 0.99
    # Its columns: the answer two samples back to (here) two ahead, NaN past the ends.
    columns = pipeline_columns(np.array([True, False, True, True]), 30.0, look_ahead=0.1)
    np.testing.assert_array_equal(columns[1], [np.nan, 1.0, 0.0, 1.0, 1.0])
    assert pipeline_columns(np.ones(4, bool), 30.0, look_ahead=0.0).shape == (4, 3)
