"""Online fixation segmentation and the attention level: plain algorithms, usable offline.

Both Drake systems in ``systems/controller/attention.py`` run these classes, and
:func:`segment_fixations` runs the same ``FixationPipeline`` over a recorded sequence, so a
researcher's offline mask equals what the Diagram computed.

Segmentation (paper Sec. III.B.1, after Tafaj et al.): a two-component
``sklearn.mixture.GaussianMixture`` models the gaze speed; samples of the component with the
larger mean are saccades, the others fixations. Decisions, documented:

- Speed: the angular speed of the gaze direction in the room, i.e. the angle between a gaze
  ray and the newest earlier valid one at least ``speed_window`` (33 ms) older, over the time
  between them (deg/s); at 30 Hz that is the previous sample, at 90-120 Hz three or four
  samples back (over one interval there the speed is mostly tracker noise: the README's kappa
  table, "no speed window"). A gaze point lies on its ray, so this is the
  speed of the gaze point as seen from the eye. The 3-D point speed is not used: it jumps when
  the hit object changes depth (an edge of the vertebra against the wall behind it) and grows
  with distance, while the angular speed does neither.
- Centred speed (``centred_speed``): where that window holds more than one sample interval
  (60 Hz and up), the pipeline holds a sample for the next one and classifies it on the
  geometric mean of its speed and the next sample's, a speed centred on it rather than
  trailing it (one sample period later). At 30 Hz each sample keeps its own, trailing speed:
  there the sample after a saccade is usually in the post-saccadic oscillation, which the
  coders of real recordings do not call fixation, and only the speed into it shows that
  (kappa 0.60 trailing, 0.51 centred at 30 Hz and 0.3 deg; 0.61 against 0.65 at 60 Hz).
- The GMM is fitted on the speed itself (deg/s), as the paper describes. (Fitted on log speed
  it separated 30 Hz data slightly better but at 90 Hz split the skewed fixation bulk in two
  and missed the saccades; on speed, the narrow fixation component and the wide saccade
  component separate at every headset rate: tests/test_attention.py measures it.)
- Refit schedule: at the first sample at or after each multiple of ``refit_interval`` (in
  sample time), on the samples of the last ``history`` seconds: warm-started from the last
  fit when that had two clusters, else a fresh fit started at the speeds' 25th and 95th
  percentiles (weights and widths those of the speeds' two-means partition), every component
  at least 1 deg/s wide; classification of a sample uses
  the model fitted so far (a refit at a sample happens before it is classified).
- A sample is a saccade if the saccade component is the more probable one and its speed is
  above the fixation component's mean: the saccade component is much wider, and without the
  second condition it would also claim the slowest fixation samples. Above ``saccade_speed``
  (60 deg/s) it is a saccade whatever the components say: fitted on a noisy history the
  crossing can rise above real saccades (on hand-labelled recordings at 30 Hz and 0.5 deg of
  noise, kappa 0.56 without this rule, 0.58 with it; docs/fixations.md).
- Before ``min_samples`` speeds exist, and whenever the fitted components are one cluster
  (means closer than ``min_separation`` deg/s, or a weight below ``min_weight``), the sample
  is classified by the speed threshold ``fallback_threshold`` (I-VT).
- Invalid samples (blinks, tracking loss) are ``INVALID``, never fixations, and do not enter
  the history. Gaze points exist only for valid samples, so the speed of a valid sample is
  taken from the previous valid one, across a blink, if that is at most ``max_gap`` earlier;
  after a longer gap (tracking lost) the first valid sample has no speed and is ``INVALID``.
- Timestamps must increase strictly: a duplicate or backwards timestamp raises ValueError naming
  the sample. A zero-length or non-finite direction of a sample marked valid raises too.

Around the classifier, ``FixationPipeline`` runs the event filters of real-data pipelines
(``fixation_filters.py``, Olsen 2012): gap fill-in and a moving median before, merging adjacent
fixations and discarding short ones after, each with an off switch in ``SegmenterConfig``.
They label a sample only once its class is final, a little later than it came
(``FixationPipeline.delays``); the README measures what each step is worth on eye data from
published statistics (``fixation_evaluation.py``) and what the delay does to w.

Attention level (paper eq. 1): alpha(t) = sum over gaze points p_i in [t - T, t] that are
fixations on surgery objects of (time(p_i) - time(p_{i-1})) / T, p_{i-1} the previous gaze
point (valid sample), counted only if that interval is at most ``max_gap`` (a blink inside a
fixation counts, lost tracking does not); then an exponential moving average with time
constant ``ema_time``: abar_k = abar_{k-1} + (1 - exp(-dt / ema_time)) (alpha_k - abar_{k-1}),
updated at every sample, valid or not, so alpha decays to 0 when the gaze is lost. The window
is closed at both ends, so the interval of its oldest sample reaches up to one sample period
before t - T; alpha is clipped to 1 for that.
"""

from __future__ import annotations

import collections
import dataclasses as dc
import math

import numpy as np
from sklearn.mixture import GaussianMixture

from ortho_drake.config.scenario import AttentionConfig, SegmenterConfig
from ortho_drake.gaze.fixation_filters import (
    FIXATION,
    INVALID,
    SACCADE,
    GapFill,
    MergeAndDiscard,
    MovingMedian,
    Sample,
)

GMM_REG_COVAR = 1.0  # (deg/s)^2 added to each component's variance: none narrower than 1 deg/s


def checked_sample(t: float, last_t: float | None, direction, valid: bool) -> np.ndarray | None:
    """The unit gaze direction of a sample (None if invalid); ValueError naming the sample if
    its timestamp is not finite or does not increase, or a valid one has no direction."""
    if not math.isfinite(t):
        raise ValueError(f"gaze sample at t = {t}: the timestamp is not finite")
    if last_t is not None and t <= last_t:
        raise ValueError(f"gaze sample at t = {t!r} s: timestamps must increase "
                         f"(previous {last_t!r} s)")
    if not valid:
        return None
    d = np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(d))
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"gaze sample at t = {t!r} s is marked valid but its direction "
                         f"{d} has no length or is not finite")
    return d / norm


def most_likely_component(model: GaussianMixture, x: float) -> int:
    """``model.predict([[x]])[0]`` without its input checks, which cost three times the
    prediction at every gaze sample: the same computation (scikit-learn's weighted log
    probabilities, their argmax) on an array that is already valid."""
    return int(model._estimate_weighted_log_prob(np.array([[float(x)]])).argmax(axis=1)[0])


def two_means_start(x: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The weights and precisions (2, 1, 1) the GMM starts from: those of the two-means
    partition of the 1-D speeds x, found by Lloyd's iteration from the two start means (in one
    dimension a partition is a threshold, the midpoint of its two means), each variance widened
    by ``GMM_REG_COVAR`` — what scikit-learn's ``init_params="kmeans"`` computes, without a
    KMeans fit. A side left empty (all speeds equal) takes the overall spread and half the
    weight."""
    lo, hi = float(start[0]), float(start[1])
    low = x <= 0.5 * (lo + hi)
    for _ in range(100):
        if low.all() or not low.any():
            break
        lo, hi = float(x[low].mean()), float(x[~low].mean())
        again = x <= 0.5 * (lo + hi)
        if np.array_equal(again, low):
            break
        low = again
    if low.all() or not low.any():
        weights = np.array([0.5, 0.5])
        var = np.full(2, x.var())
    else:
        weights = np.array([low.mean(), 1.0 - low.mean()])
        var = np.array([x[low].var(), x[~low].var()])
    return weights, (1.0 / (var + GMM_REG_COVAR)).reshape(2, 1, 1)


class OnlineFixationSegmenter:
    """Classifies gaze samples one at a time (see the module docstring)."""

    def __init__(self, config: SegmenterConfig, seed: int = 0):
        self.config = config
        self.seed = seed
        self.history: collections.deque[tuple[float, float]] = collections.deque()
        self.model: GaussianMixture | None = None
        self.saccade_component = 1
        self.fixation_mean = -np.inf
        self.single_cluster = True
        self.next_refit = 0.0
        self.last_t: float | None = None
        # The valid samples (time, unit direction) since tracking last resumed, the newest
        # last, trimmed to what the speed window needs.
        self.recent: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        self.span = 0
        self.refits = 0

    def push(self, t: float, direction, valid: bool) -> int:
        """The class of the sample at time t with gaze direction (3, any length > 0)."""
        speed = self.speed(t, direction, valid)
        return INVALID if speed is None else self._classify(t, speed)

    def speed(self, t: float, direction, valid: bool) -> float | None:
        """The sample's gaze speed, deg/s (None: it has none, and is ``INVALID``); ``span``
        is then how many sample intervals it was taken over."""
        d = checked_sample(t, self.last_t, direction, valid)
        self.last_t = t
        if d is None:
            return None
        recent = self.recent
        if not recent or t - recent[-1][0] > self.config.max_gap:
            recent.clear()
            recent.append((t, d))
            return None
        # The speed over the newest earlier valid sample at least speed_window older (or the
        # oldest since tracking resumed): at 90-120 Hz one sample interval is mostly noise.
        # (1 us of slack: 33 ms apart must count as 33 ms in floating point.)
        while len(recent) >= 2 and t - recent[1][0] >= self.config.speed_window - 1e-6:
            recent.popleft()
        ref_t, ref_dir = recent[0]
        self.span = len(recent)
        recent.append((t, d))
        angle = math.degrees(math.acos(max(-1.0, min(1.0, float(d @ ref_dir)))))
        return angle / (t - ref_t)

    def classify(self, t: float, speed: float) -> int:
        """The class of a valid sample at time t of gaze speed ``speed`` (deg/s)."""
        return self._classify(t, speed)

    def _classify(self, t: float, speed: float) -> int:
        cfg = self.config
        x = speed
        self.history.append((t, x))
        while self.history and self.history[0][0] < t - cfg.history:
            self.history.popleft()
        if t >= self.next_refit:
            self.next_refit = (math.floor(t / cfg.refit_interval) + 1) * cfg.refit_interval
            if len(self.history) >= cfg.min_samples:
                self._refit()
        if self.model is None or self.single_cluster:
            return SACCADE if speed > cfg.fallback_threshold else FIXATION
        if speed > cfg.saccade_speed:
            return SACCADE
        if x <= self.fixation_mean:
            return FIXATION
        return SACCADE if most_likely_component(self.model, x) == self.saccade_component \
            else FIXATION

    def _refit(self) -> None:
        cfg = self.config
        data = np.array([x for _, x in self.history])[:, None]
        if self.model is not None and not self.single_cluster:
            gmm = self.model  # warm start from the last fit: a few EM iterations suffice
        else:
            # Fresh, started at the fixation bulk and the saccade tail. (Started on the
            # extremes, or warm-started from such a fit, a component can collapse onto one
            # sample and stay there after it leaves the history: one cluster for good.)
            start = np.percentile(data[:, 0], [25.0, 95.0])
            weights, precisions = two_means_start(data[:, 0], start)
            # Every start parameter given, so scikit-learn's own initialisation (a KMeans fit,
            # 20-40 ms, a stall of the 1 kHz loop on hardware) has nothing to decide:
            # "random_from_data" is its cheapest, and its draw is overridden.
            gmm = GaussianMixture(n_components=2, random_state=self.seed, n_init=1,
                                  init_params="random_from_data", weights_init=weights,
                                  means_init=start[:, None], precisions_init=precisions,
                                  reg_covar=GMM_REG_COVAR, warm_start=True)
        gmm.fit(data)
        means = gmm.means_[:, 0]
        self.model = gmm
        self.saccade_component = int(np.argmax(means))
        self.fixation_mean = float(means.min())
        self.single_cluster = bool(abs(means[1] - means[0]) < cfg.min_separation
                                   or gmm.weights_.min() < cfg.min_weight)
        self.refits += 1


# Olsen 2012 ("The Tobii I-VT fixation filter", Tobii Technology): the filter's default
# velocity threshold, deg/s.
IVT_THRESHOLD = 30.0


class IvtSegmenter(OnlineFixationSegmenter):
    """The I-VT baseline (Salvucci & Goldberg 2000, "Identifying fixations and saccades in
    eye-tracking protocols", ETRA): a saccade above a fixed speed threshold. The same speed,
    validity and gap handling as the GMM segmenter, so the two differ only in the classifier."""

    def __init__(self, config: SegmenterConfig, seed: int = 0,
                 threshold: float = IVT_THRESHOLD):
        super().__init__(config, seed)
        self.threshold = threshold

    def _classify(self, t: float, speed: float) -> int:
        return SACCADE if speed > self.threshold else FIXATION


# Each event filter's off switch, by step (the SegmenterConfig values that turn it off).
FILTERS_OFF = {"speed window": dict(speed_window=0.0),
               "centred speed": dict(centred_speed=False), "gap fill-in": dict(gap_fill=0.0),
               "median": dict(median_window=1), "merge": dict(merge_time=0.0),
               "discard": dict(min_fixation=0.0)}


def without_filters(config: SegmenterConfig) -> SegmenterConfig:
    """``config`` with every event filter off: the paper's segmenter on raw samples."""
    return dc.replace(config, **{k: v for off in FILTERS_OFF.values() for k, v in off.items()})


class FixationPipeline:
    """Gaze samples to final classes: gap fill-in, moving median, the classifier (the GMM
    segmenter or I-VT), merging and discarding (fixation_filters.py), in that order (Olsen
    2012). ``push`` takes a sample and returns the samples whose class is now final, in time
    order (none, one, or several at the end of a held stretch); ``flush`` the rest. With every
    filter off a sample comes back at once with the classifier's class."""

    def __init__(self, config: SegmenterConfig, seed: int = 0, method: str = "gmm",
                 ivt_threshold: float = IVT_THRESHOLD):
        if method not in ("gmm", "ivt"):
            raise ValueError(f"method = {method!r}: must be 'gmm' or 'ivt'")
        self.classifier = (OnlineFixationSegmenter(config, seed) if method == "gmm"
                           else IvtSegmenter(config, seed, ivt_threshold))
        self.before = [GapFill(config.gap_fill), MovingMedian(config.median_window)]
        self.after = MergeAndDiscard(config.merge_time, config.merge_angle, config.min_fixation)
        self.config = config
        self.last_t: float | None = None
        self.pending: tuple[Sample, float] | None = None  # held for the next one's speed

    def delays(self, period: float) -> dict[str, float]:
        """Upper bounds of how long after a sample comes in its class is final, s, for samples
        ``period`` s apart: ``saccade`` for a sample after a fixation (the start of a
        distraction: merging waits merge_time for the fixation to resume), ``fixation`` for
        the first sample of a fixation (it must last min_fixation), ``any`` for every sample
        (a fixation too short to keep, a gap filled in). The median adds half its window."""
        c = self.config
        # The median waits for half its window; a centred speed for the next sample.
        median = (c.median_window // 2) * period
        if c.centred_speed and c.speed_window - 1e-6 > period:
            median += period
        gap = c.gap_fill + period if c.gap_fill > 0.0 else 0.0
        return dict(saccade=median + c.merge_time,
                    fixation=median + max(c.min_fixation - period, 0.0),
                    any=gap + median + c.min_fixation + c.merge_time)

    def push(self, t: float, direction, valid: bool, label: int = -1) -> list[Sample]:
        # Checked here, where the sample comes in, not when a filter lets it through.
        d = checked_sample(t, self.last_t, direction, valid)
        self.last_t = t
        return self._through([Sample(t, d, bool(valid), int(label))], flush=False)

    def flush(self) -> list[Sample]:
        return self._through([], flush=True)

    def _through(self, samples: list[Sample], flush: bool) -> list[Sample]:
        for stage in self.before:
            samples = [o for s in samples for o in stage.push(s)]
            if flush:
                samples += stage.flush()
        samples = [o for s in samples for o in self._classify(s)]
        if flush:
            samples += self._release(None)
        out = [o for s in samples for o in self.after.push(s)]
        return out + self.after.flush() if flush else out

    def _release(self, next_speed: float | None) -> list[Sample]:
        """The held sample, classified on the geometric mean of its speed and the next
        sample's (on its own when the next has none, or at the end); none if none is held."""
        if self.pending is None:
            return []
        held, speed = self.pending
        self.pending = None
        if next_speed is not None:
            speed = math.sqrt(speed * next_speed)
        held.cls = self.classifier.classify(held.t, speed)
        return [held]

    def _classify(self, sample: Sample) -> list[Sample]:
        """The samples classified now: with ``centred_speed``, a sample whose speed spans more
        than one sample interval waits for the next one, and is classified on the geometric
        mean of the two speeds (module docstring)."""
        classifier = self.classifier
        speed = classifier.speed(sample.t, sample.direction, sample.valid)
        done = self._release(speed)
        if speed is None:
            sample.cls = INVALID
            done.append(sample)
        elif self.config.centred_speed and classifier.span > 1:
            self.pending = (sample, speed)
        else:
            sample.cls = classifier.classify(sample.t, speed)
            done.append(sample)
        return done


def segment_fixations(timestamps, directions, valid=None, config: SegmenterConfig | None = None,
                      seed: int = 0, eye_positions=None, method: str = "gmm",
                      ivt_threshold: float = IVT_THRESHOLD) -> np.ndarray:
    """Classes (FIXATION 0, SACCADE 1, INVALID -1) of a recorded gaze sequence.

    ``timestamps`` (N, s, strictly increasing); ``directions`` (N x 3) gaze directions, or gaze
    points if ``eye_positions`` (N x 3, the eye in the same frame) is given; ``valid`` (N, bool,
    default all). Runs the same ``FixationPipeline`` (event filters, online algorithm and refit
    schedule) as the FixationSegmenter system (``method="ivt"``: the I-VT baseline instead of
    the GMM, at ``ivt_threshold`` deg/s). Returns an int array, one class per sample;
    ``== FIXATION`` is the fixation mask. Gap fill-in gives filled samples a class of their
    own: the mask counts them.
    """
    t = np.asarray(timestamps, dtype=float)
    d = np.asarray(directions, dtype=float)
    if d.ndim != 2 or d.shape[1] != 3 or len(d) != len(t):
        raise ValueError(f"directions must be N x 3 with N = {len(t)} timestamps, got {d.shape}")
    if eye_positions is not None:
        d = d - np.asarray(eye_positions, dtype=float)
    ok = np.ones(len(t), bool) if valid is None else np.asarray(valid, dtype=bool)
    pipeline = FixationPipeline(config or SegmenterConfig(), seed, method, ivt_threshold)
    out = [s for i in range(len(t)) for s in pipeline.push(float(t[i]), d[i], bool(ok[i]))]
    out += pipeline.flush()
    return np.array([s.cls for s in out], int)


class AttentionLevel:
    """alpha(t) over the window T and its moving average (paper eq. 1)."""

    def __init__(self, config: AttentionConfig, max_gap: float):
        self.T = config.T
        self.ema_time = config.ema_time
        self.max_gap = max_gap
        self.window: collections.deque[tuple[float, float]] = collections.deque()
        self.sum = 0.0
        self.last_t: float | None = None
        self.last_valid_t: float | None = None
        self.alpha = 0.0
        self.alpha_bar = 0.0

    def push(self, t: float, valid: bool, fixation_on_surgery: bool) -> tuple[float, float]:
        """Adds the sample at t; returns (alpha, filtered alpha)."""
        if self.last_t is not None and t <= self.last_t:
            raise ValueError(f"attention sample at t = {t!r} s: timestamps must increase "
                             f"(previous {self.last_t!r} s)")
        dt = 0.0 if self.last_t is None else t - self.last_t
        self.last_t = t
        contribution = 0.0
        if valid:
            gap = None if self.last_valid_t is None else t - self.last_valid_t
            if fixation_on_surgery and gap is not None and gap <= self.max_gap:
                contribution = gap
            self.last_valid_t = t
        self.window.append((t, contribution))
        self.sum += contribution
        while self.window and self.window[0][0] < t - self.T:
            self.sum -= self.window.popleft()[1]
        self.alpha = min(max(self.sum / self.T, 0.0), 1.0)
        if self.ema_time == 0.0:
            self.alpha_bar = self.alpha
        else:
            self.alpha_bar += (1.0 - math.exp(-dt / self.ema_time)) * (self.alpha - self.alpha_bar)
        return self.alpha, self.alpha_bar


def _select(condition, if_true, if_false):
    return if_true if condition else if_false


def allocation_weight(alpha_bar, alpha0: float, alpha1: float, select=_select):
    """Paper eq. 2: 0 below alpha0, 1 above alpha1, linear between (NaN stays NaN). ``alpha_bar``
    is a float, or a symbolic expression with ``select`` = ``pydrake.symbolic.if_then_else``
    (systems/controller/weight.py builds the C++ system from this)."""
    return select(alpha_bar < alpha0, 0.0, select(
        alpha_bar > alpha1, 1.0, (alpha_bar - alpha0) / (alpha1 - alpha0)))
