"""The study's paired statistics (ortho_drake/analysis/statistics.py) against hand-computed values
and scipy's own tests."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import wilcoxon

from ortho_drake.analysis.metrics import METRICS
from ortho_drake.analysis.statistics import holm, mean_interval, paired_comparison, rank_biserial
from ortho_drake.study.study import SETTINGS, format_table, json_safe, summarize


def test_rank_biserial_by_hand():
    # |d| ranks 1, 2, 3, 4; W+ = 1 + 3 + 4 = 8, W- = 2: r = (8 - 2) / 10.
    assert rank_biserial(np.array([1.0, -2.0, 3.0, 4.0])) == pytest.approx(0.6)
    assert rank_biserial(np.array([0.5, 1.0, 2.0])) == 1.0
    assert rank_biserial(np.array([-1.0, 1.0])) == 0.0
    assert rank_biserial(np.array([0.0, -3.0, 0.0])) == -1.0  # zeros dropped
    assert math.isnan(rank_biserial(np.zeros(4)))


def test_paired_comparison_matches_scipy_and_exact_values():
    d = np.array([0.3, 1.2, 0.8, 2.0, 0.1, 0.9])
    out = paired_comparison(d)
    assert out["wilcoxon_p"] == pytest.approx(2.0 / 64.0)  # exact: all 6 signs positive
    assert out["wilcoxon_p"] == wilcoxon(d).pvalue and out["rank_biserial"] == 1.0
    assert out["median"] == pytest.approx(0.85) and out["n"] == 6
    low, high = out["median_ci95"]
    assert 0.1 <= low <= 0.85 <= high <= 2.0
    assert paired_comparison(d)["median_ci95"] == out["median_ci95"]  # seeded
    # A known shift under noise: 30 participants, the interval holds it.
    rng = np.random.default_rng(5)
    shifted = paired_comparison(1.5 + rng.normal(0.0, 0.5, 30))
    assert shifted["median_ci95"][0] < 1.5 < shifted["median_ci95"][1]
    assert shifted["wilcoxon_p"] < 1e-5
    # Too few non-zero differences for a test: NaN, not an error.
    assert math.isnan(paired_comparison(np.array([0.0, 0.0, 1.0]))["wilcoxon_p"])


def test_holm_by_hand():
    # Sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> monotone
    # 0.02, 0.03, 0.06, 0.06.
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    adjusted = holm([0.02, float("nan"), 0.5])  # two comparisons, not three
    assert adjusted[0] == pytest.approx(0.04) and math.isnan(adjusted[1])
    assert adjusted[2] == pytest.approx(0.5)
    assert holm([0.6, 0.7]) == [1.0, 1.0]


def _rows(seed: int, offset: float) -> list[dict]:
    """8 participants whose every metric is about offset + the setting's index (robot 0,
    human 1, shared 2), with a little noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(8):
        for k, setting in enumerate(SETTINGS):
            row = {"participant": p, "setting": setting, "order": k, "seed": p}
            row.update({m: float(rng.normal(k + offset, 0.1)) for m in METRICS})
            rows.append(row)
    return rows


def test_summary_carries_every_statistic_and_writes_strict_json():
    rows = _rows(seed=2, offset=0.0)
    summary = summarize(rows)
    entry = summary["shared_minus"]["robot"][METRICS[0]]
    assert {"wilcoxon_p", "holm_p", "rank_biserial", "median_ci95"} <= set(entry)
    # shared (k = 2) exceeds robot (k = 0) for every participant: r = 1, p exact 2 / 2^8.
    assert entry["rank_biserial"] == 1.0 and entry["wilcoxon_p"] == pytest.approx(2 / 256)
    assert entry["holm_p"] == pytest.approx(min(1.0, len(METRICS) * 2 / 256))
    assert " p=" in format_table(summary)
    few = summarize([r for r in rows if r["participant"] < 3])
    constant = summarize([{**r, METRICS[0]: 1.0} for r in rows])  # no differences: NaN stats
    assert math.isnan(constant["shared_minus"]["robot"][METRICS[0]]["wilcoxon_p"])
    text = json.dumps(json_safe(constant), allow_nan=False)  # strict JSON: NaN as null
    assert json.loads(text)["shared_minus"]["robot"][METRICS[0]]["wilcoxon_p"] is None
    assert " p=" not in format_table(few)  # the printed table shows p from 6 participants on


def test_mean_interval_covers_the_mean_and_narrows_with_participants():
    rng = np.random.default_rng(3)
    small, large = rng.normal(5.0, 1.0, 6), rng.normal(5.0, 1.0, 60)
    a, b = mean_interval(small), mean_interval(large)
    for v, out in ((small, a), (large, b)):
        lo, hi = out["mean_ci95"]
        assert lo < out["mean"] < hi and out["mean"] == pytest.approx(np.mean(v))
        assert out["sd"] == pytest.approx(np.std(v, ddof=1)) and out["n"] == len(v)
    # The 95 % interval of a mean is about +-1.96 SD / sqrt(n) wide (normal data, n = 60).
    assert b["mean_ci95"][1] - b["mean_ci95"][0] == pytest.approx(
        2 * 1.96 * np.std(large, ddof=1) / np.sqrt(60), rel=0.2)
    assert b["mean_ci95"][1] - b["mean_ci95"][0] < a["mean_ci95"][1] - a["mean_ci95"][0]
    assert mean_interval(small) == a  # seeded
    assert mean_interval(np.full(4, 2.0))["mean_ci95"] == [2.0, 2.0]
    assert all(math.isnan(x) for x in mean_interval(np.array([1.0]))["mean_ci95"])


def test_an_unfinished_hole_drops_out_of_the_completion_time_and_its_pairs():
    rows = _rows(seed=4, offset=1.0)
    slow = next(r for r in rows if r["participant"] == 3 and r["setting"] == "human")
    slow["completion_time_s"] = float("nan")  # not finished within protocol.duration
    summary = summarize(rows)
    human = summary["settings"]["human"]["completion_time_s"]
    finished = [r["completion_time_s"] for r in rows if r["setting"] == "human" and r is not slow]
    assert human["n"] == 7 and human["mean"] == pytest.approx(np.mean(finished))
    pair = summary["shared_minus"]["human"]["completion_time_s"]
    assert (pair["n"], pair["dropped"]) == (7, 1) and np.isfinite(pair["wilcoxon_p"])
    assert summary["shared_minus"]["robot"]["completion_time_s"]["dropped"] == 0
    table = format_table(summary)
    assert "nan" not in table
    assert "not finished within protocol.duration: robot 0 of 8, human 1 of 8, shared 0 of 8" \
        in table
    assert "not finished" not in format_table(summarize([{**r, "completion_time_s": 1.0 + i}
                                                         for i, r in enumerate(rows)]))
    interval = mean_interval(np.array([1.0, np.nan, 3.0, 2.0]))
    assert (interval["n"], interval["dropped"], interval["mean"]) == (3, 1, 2.0)
