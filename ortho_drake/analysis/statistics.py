"""Paired comparisons of two settings over the same participants: the statistics a reviewer
asks for.

For the per-participant differences d = a - b of one metric:

- the Wilcoxon signed-rank test (scipy's ``wilcoxon``, exact for small samples without ties);
- the matched-pairs rank-biserial correlation r = (W+ - W-) / (W+ + W-), W+/W- the sums of
  the ranks of |d| over the positive/negative differences (Kerby 2014, "The simple difference
  formula", Comprehensive Psychology 3: 11.IT.3.1): +1 when every participant has a > b;
- a bootstrap 95 % interval of the median difference (scipy's ``bootstrap``, percentile
  method, resampling participants, seeded; BCa degenerates on the few participants of a
  small study).

Across metrics, :func:`holm` adjusts the p-values for the multiple comparisons
(Holm-Bonferroni, step-down). scipy has no Holm adjustment (its ``false_discovery_control``
controls the false discovery rate, a different error); the step-down formula is four lines,
so it is written here rather than pulling in statsmodels for it.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import bootstrap, rankdata, wilcoxon

BOOTSTRAP_RESAMPLES = 2000


def rank_biserial(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation of the differences (zeros dropped, as the
    Wilcoxon test drops them); NaN if every difference is zero."""
    d = np.asarray(d, dtype=float)
    d = d[d != 0.0]
    if d.size == 0:
        return float("nan")
    ranks = rankdata(np.abs(d))
    positive, negative = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((positive - negative) / (positive + negative))


def paired_comparison(d: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean, SD and median of the differences, the Wilcoxon p-value, the rank-biserial
    correlation and the bootstrap 95 % interval of the median; the tests need at least 2
    non-zero differences (else NaN). A NaN difference (a metric undefined for one of the pair:
    the completion time of a hole not finished in the protocol's time) drops the pair; ``n``
    counts the pairs used, ``dropped`` the others."""
    d = np.asarray(d, dtype=float)
    dropped = int(np.count_nonzero(np.isnan(d)))
    d = d[~np.isnan(d)]
    if d.size == 0:
        return {"n": 0, "dropped": dropped, "mean": float("nan"), "sd": float("nan"),
                "median": float("nan"), "wilcoxon_p": float("nan"),
                "rank_biserial": float("nan"), "median_ci95": [float("nan"), float("nan")]}
    out = {"n": int(d.size), "dropped": dropped, "mean": float(np.mean(d)),
           "sd": float(np.std(d, ddof=1)) if d.size > 1 else 0.0,
           "median": float(np.median(d)), "wilcoxon_p": float("nan"),
           "rank_biserial": rank_biserial(d), "median_ci95": [float("nan"), float("nan")]}
    if not np.all(np.isfinite(d)) or np.count_nonzero(d) < 2:
        return out
    out["wilcoxon_p"] = float(wilcoxon(d).pvalue)
    if np.ptp(d) > 0.0:
        interval = bootstrap((d,), np.median, n_resamples=BOOTSTRAP_RESAMPLES,
                             confidence_level=0.95, method="percentile",
                             rng=np.random.default_rng(seed)).confidence_interval
        out["median_ci95"] = [float(interval.low), float(interval.high)]
    return out


def mean_interval(values: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean, SD and a bootstrap 95 % interval of the mean (percentile method, seeded) of one
    metric over participants: a sweep's error bars. The interval is the value itself when
    every participant has the same value, NaN with fewer than 2. NaN values (undefined for
    that trial) are left out: ``n`` counts the values used, ``dropped`` the others."""
    v = np.asarray(values, dtype=float)
    dropped = int(np.count_nonzero(np.isnan(v)))
    v = v[~np.isnan(v)]
    if v.size == 0:
        return {"n": 0, "dropped": dropped, "mean": float("nan"), "sd": float("nan"),
                "mean_ci95": [float("nan"), float("nan")]}
    out = {"n": int(v.size), "dropped": dropped, "mean": float(np.mean(v)),
           "sd": float(np.std(v, ddof=1)) if v.size > 1 else 0.0,
           "mean_ci95": [float("nan"), float("nan")]}
    if v.size < 2 or not np.all(np.isfinite(v)):
        return out
    if np.ptp(v) == 0.0:
        out["mean_ci95"] = [out["mean"], out["mean"]]
        return out
    interval = bootstrap((v,), np.mean, n_resamples=BOOTSTRAP_RESAMPLES, confidence_level=0.95,
                         method="percentile", rng=np.random.default_rng(seed)
                         ).confidence_interval
    out["mean_ci95"] = [float(interval.low), float(interval.high)]
    return out


def holm(p_values: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the given order (NaNs stay NaN and do not count
    among the comparisons)."""
    p = np.asarray(p_values, dtype=float)
    adjusted = np.full(p.shape, np.nan)
    valid = np.flatnonzero(np.isfinite(p))
    order = valid[np.argsort(p[valid], kind="stable")]
    m, running = len(order), 0.0
    for k, index in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[index]))
        adjusted[index] = running
    return adjusted.tolist()
