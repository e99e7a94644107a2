"""The simulated surgeon's gaze, sampled as the HoloLens 2 gives it.

A fixation/saccade/blink process (``GazeBehavior``, a plain class) wrapped as a Drake source
(``SurgeonGaze``) that emits one sample per headset period (``EyeTrackerConfig.rate``).

Behaviour (``GazeBehaviorConfig``; numbers from the eye-movement literature the design notes
cite: fixations ~150-400 ms, saccades 20-80 ms with a main sequence, blinks; HoloLens 2
accuracy ~1.5 deg):
- Fixations last a log-normal time (median 250 ms). While attending, each next target is a
  surgery object (vertebra, drill, path by ``target_weights``), or with probability
  ``offtask_glance_rate`` x (mean fixation time) an off-task glance (table, device, wall).
  While distracted (mental arithmetic) a fixation lands on the external display with
  probability ``disengagement``, otherwise it is a glance back to the surgery scene. The point
  fixated is drawn on the object's surface (checked by casting a ray to it).
- Gaze shifts under 2 deg (``MIN_SACCADE``, the scale of microsaccades and of the tracker's
  own error) continue the current fixation; larger ones are saccades, which follow the main
  sequence: duration 21 ms + 2.2 ms/deg x amplitude, a minimum-jerk
  profile (peak speed ~1.9 x mean; several hundred deg/s for large shifts).
- Within a fixation the gaze holds the point (the eyes compensate head motion) with fixational
  jitter (``jitter``); the tracker adds a per-fixation bias of RMS ``accuracy`` and per-sample
  noise of RMS ``precision``.
- Blinks (``blink_rate``, ``blink_duration``) give invalid samples, as does the tracker.
- The head sways a few mm (``head_sway``) and turns ``head_turn_share`` of the way toward the
  display when looking at it.

Ground truth per sample, on its own port: its timestamp, class FIXATION 0 / SACCADE 1 / BLINK 2,
the target's
label, and whether that target is a surgery object. A sample is SACCADE when the eye spent at
least half of the interval since the previous sample in a saccade: a velocity sample describes
that interval, so this is what a segmenter can see (at 30 Hz a short saccade falls between two
samples and shows in one; the slow tail of a saccade that ends just after a sample does not).

Random parts come from a numpy Generator seeded with ``seed`` when the simulation initializes,
so the same seed gives the same gaze.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import Scenario
from ortho_drake.scene import SURGERY_LABELS, GazeScene, is_surgery, label_id
from ortho_drake.systems.gaze import GAZE_SAMPLE_SIZE, make_sample
from ortho_drake.systems.shared_state import SharedHandle

TRUTH_FIXATION, TRUTH_SACCADE, TRUTH_BLINK = 0, 1, 2
MIN_SACCADE = 2.0  # deg: smaller gaze shifts are kept within the fixation
_OFFTASK = ("table", "haptic_device", "wall")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perturb(d: np.ndarray, a: float, b: float) -> np.ndarray:
    """d turned by small angles a, b (rad) about two axes normal to it."""
    e1 = _unit(np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0, 0]))
    e2 = np.cross(d, e1)
    return _unit(d + a * e1 + b * e2)


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _slerp(d0: np.ndarray, d1: np.ndarray, s: float) -> np.ndarray:
    angle = math.acos(max(-1.0, min(1.0, float(d0 @ d1))))
    if angle < 1e-9:
        return d1
    return (math.sin((1 - s) * angle) * d0 + math.sin(s * angle) * d1) / math.sin(angle)


@dc.dataclass
class _Fixation:
    label: int
    point: np.ndarray


class GazeBehavior:
    """The generative gaze model; ``sample(t, distracted, x_T)`` advances it to time t."""

    def __init__(self, scenario: Scenario, scene: GazeScene, seed: int):
        self.s = scenario
        self.scene = scene
        self.rng = np.random.default_rng(seed)
        g = scenario.gaze
        self.mean_fix = g.fixation_median * math.exp(g.fixation_log_sd**2 / 2)
        self.eye0 = np.asarray(scenario.scene.p_R_eye, dtype=float)
        self.R_head0 = RollPitchYaw(scenario.scene.rpy_R_head).ToRotationMatrix()
        self.sway_phase = self.rng.uniform(0, 2 * math.pi, 3)
        # Accuracy error: a smooth random field over gaze direction (calibration error varies
        # slowly across the visual field), RMS `accuracy` per direction.
        self.bias_k = self.rng.normal(0.0, 2.0, (2, 3, 3))  # wave vectors, rad^-1
        self.bias_phase = self.rng.uniform(0, 2 * math.pi, (2, 3))
        self.head_yaw = 0.0
        self.head_pitch = 0.0
        self.t_prev: float | None = None
        self.x_T = np.zeros(3)
        self.fix = self._choose(0.0, distracted=False)
        self.fix_end = self._duration()
        self.sacc: tuple[float, float, np.ndarray, np.ndarray, _Fixation] | None = None
        self.last_sacc = (-1.0, -1.0)  # (start, end) of the last saccade
        self.blink_end = -1.0

    # -- targets ------------------------------------------------------------------------------

    def eye(self, t: float) -> np.ndarray:
        a = self.s.gaze.head_sway
        f = np.array([0.21, 0.33, 0.47])
        return self.eye0 + a * np.sin(2 * math.pi * f * t + self.sway_phase)

    def _candidate(self, label: str) -> np.ndarray:
        rng, scene = self.rng, self.scene
        k = self.s.map.k_scale
        if label == "vertebra":
            # Around the drilling site: entry, pedicle and the path into the body.
            return scene.X_RTh @ np.array([rng.normal(0, 0.006 * k), rng.normal(0, 0.006 * k),
                                           rng.uniform(-0.003, 0.035) * k])
        if label == "path":
            return scene.X_RTh @ np.array([0.0, 0.0, rng.uniform(0.0, 0.04) * k])
        if label == "drill":
            return scene.X_R_drill(self.x_T) @ np.array([0.0, 0.0, -rng.uniform(0.0, 0.06 * k)])
        if label == "display":
            X = RigidTransform(RollPitchYaw(self.s.scene.rpy_RD), self.s.scene.p_RD)
            return X @ np.array([rng.uniform(-0.25, 0.25), -0.02, rng.uniform(-0.15, 0.15)])
        if label == "table":
            return np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.45), 0.9])
        if label == "haptic_device":
            p = np.asarray(self.s.scene.p_RH)
            return p + np.array([rng.uniform(-0.08, 0.08), 0.1, rng.uniform(-0.05, 0.05)])
        return np.array([rng.uniform(-1.5, 1.5), 2.49, rng.uniform(0.8, 2.0)])  # wall

    def _point_on(self, label: str, t: float) -> np.ndarray:
        """A point on the object's surface that the eye can see (up to 20 tries)."""
        eye = self.eye(t)
        want = label_id(label)
        point = self._candidate(label)
        for _ in range(20):
            hit, hit_label = self.scene.cast(eye, point - eye, self.x_T)
            if hit is not None and hit_label == want:
                return hit
            point = self._candidate(label)
        return point

    def _choose(self, t: float, distracted: bool) -> _Fixation:
        g, rng = self.s.gaze, self.rng
        if distracted:
            label = "display" if rng.random() < g.disengagement else None
        else:
            label = (_OFFTASK[rng.integers(len(_OFFTASK))]
                     if rng.random() < g.offtask_glance_rate * self.mean_fix else None)
        if label is None:
            w = np.asarray(g.target_weights, dtype=float)
            label = SURGERY_LABELS[rng.choice(len(w), p=w / w.sum())]
        return _Fixation(label_id(label), self._point_on(label, t))

    def _duration(self) -> float:
        g = self.s.gaze
        return float(np.clip(g.fixation_median * math.exp(self.rng.normal(0, g.fixation_log_sd)),
                             0.08, 2.0))

    # -- the process --------------------------------------------------------------------------

    def _bias(self, d: np.ndarray) -> tuple[float, float]:
        amp = math.radians(self.s.eye_tracker.accuracy) / math.sqrt(2.0) * math.sqrt(2.0 / 3.0)
        return tuple(amp * float(np.sum(np.sin(self.bias_k[i] @ d + self.bias_phase[i])))
                     for i in range(2))

    def _true_direction(self, t: float) -> np.ndarray:
        if self.sacc is not None and t < self.sacc[1]:
            t0, t1, d0, d1, _ = self.sacc
            return _unit(_slerp(d0, d1, _min_jerk((t - t0) / (t1 - t0))))
        return _unit(self.fix.point - self.eye(t))

    def _advance_events(self, t: float, distracted: bool) -> None:
        # Process every transition up to t, in time order.
        while True:
            if self.sacc is not None:
                if self.sacc[1] > t:
                    return
                t1 = self.sacc[1]
                self.fix = self.sacc[4]
                self.sacc = None
                self.fix_end = t1 + self._duration()
                continue
            if self.fix_end > t:
                return
            t0 = self.fix_end
            nxt = self._choose(t0, distracted)
            d0 = _unit(self.fix.point - self.eye(t0))
            d1 = _unit(nxt.point - self.eye(t0))
            amplitude = math.degrees(math.acos(max(-1.0, min(1.0, float(d0 @ d1)))))
            if amplitude < MIN_SACCADE:
                # A refixation this close is part of the same fixation (microsaccade scale).
                self.fix_end = t0 + self._duration()
                continue
            t1 = t0 + 0.021 + 0.0022 * amplitude  # main sequence
            self.sacc = (t0, t1, d0, d1, nxt)
            self.last_sacc = (t0, t1)

    def sample(self, t: float, distracted: bool, x_T) -> tuple[np.ndarray, np.ndarray]:
        """The gaze sample (15) and the truth [t, class, target label, on surgery] at time t."""
        self.x_T = np.asarray(x_T, dtype=float)
        dt = 0.0 if self.t_prev is None else t - self.t_prev
        self._advance_events(t, distracted)
        rate = self.s.eye_tracker.rate
        if t >= self.blink_end and self.rng.random() < self.s.gaze.blink_rate / rate:
            self.blink_end = t + self.s.gaze.blink_duration
        target = self.sacc[4] if self.sacc is not None else self.fix
        saccade = False
        if self.t_prev is not None and t > self.t_prev:
            # Most of the interval since the previous sample spent in a saccade.
            start, end = self.last_sacc
            overlap = max(0.0, min(end, t) - max(start, self.t_prev))
            saccade = overlap >= 0.5 * (t - self.t_prev)
        blink = t < self.blink_end
        eye = self.eye(t)
        d = self._true_direction(t)
        b = self._bias(d)
        jit = math.radians(self.s.gaze.jitter) if self.sacc is None else 0.0
        d = _perturb(d, b[0] + self.rng.normal(0, jit), b[1] + self.rng.normal(0, jit))
        prec = math.radians(self.s.eye_tracker.precision)
        d = _perturb(d, self.rng.normal(0, prec), self.rng.normal(0, prec))
        R_head = self._head(d, target.label == label_id("display"), dt)
        self.t_prev = t
        sample = make_sample(t, not blink, eye, R_head, np.zeros(3), R_head.inverse() @ d)
        cls = TRUTH_BLINK if blink else (TRUTH_SACCADE if saccade else TRUTH_FIXATION)
        return sample, np.array([t, cls, target.label, float(is_surgery(target.label))])

    def _head(self, d: np.ndarray, at_display: bool, dt: float) -> RotationMatrix:
        share = self.s.gaze.head_turn_share if at_display else 0.0
        yaw_t = share * math.atan2(-d[0], d[1])
        pitch_t = share * math.asin(max(-1.0, min(1.0, d[2])))
        k = 1.0 - math.exp(-dt / 0.3) if dt > 0 else 0.0
        self.head_yaw += k * (yaw_t - self.head_yaw)
        self.head_pitch += k * (pitch_t - self.head_pitch)
        return RollPitchYaw(self.head_pitch, 0.0, self.head_yaw).ToRotationMatrix() @ self.R_head0


class SurgeonGaze(LeafSystem):
    """Input ports ``distracted`` (1, 1 during the distraction phase) and ``x_T`` (3, handle,
    where the AR drill is). Outputs ``gaze_sample`` (15, at the headset rate, held) and
    ``truth`` (4): [timestamp, class, target label, target is a surgery object]."""

    def __init__(self, scenario: Scenario, scene: GazeScene, seed: int | None = None):
        super().__init__()
        self.scenario = scenario
        self.scene = scene
        self.seed = scenario.seed if seed is None else seed
        self.period = 1.0 / scenario.eye_tracker.rate
        self._distracted = self.DeclareVectorInputPort("distracted", 1)
        self._x = self.DeclareVectorInputPort("x_T", 3)
        self._behavior = self.DeclareAbstractState(AbstractValue.Make(SharedHandle()))
        # Until the first sample (t = 0): an invalid placeholder stamped -1 s.
        placeholder = np.zeros(GAZE_SAMPLE_SIZE)
        placeholder[0], placeholder[5] = -1.0, 1.0
        self._sample = self.DeclareDiscreteState(placeholder)
        self._truth = self.DeclareDiscreteState(np.array([-1.0, TRUTH_BLINK, -1.0, 0.0]))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._reset)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("gaze_sample", self._sample)
        self.DeclareStateOutputPort("truth", self._truth)

    def _reset(self, context, state):
        state.get_mutable_abstract_state(self._behavior).set_value(
            SharedHandle(GazeBehavior(self.scenario, self.scene, self.seed)))

    def _update(self, context, state):
        behavior = state.get_abstract_state(self._behavior).get_value().obj
        sample, truth = behavior.sample(context.get_time(),
                                        self._distracted.Eval(context)[0] > 0.5,
                                        self._x.Eval(context))
        state.get_mutable_discrete_state(self._sample).set_value(sample)
        state.get_mutable_discrete_state(self._truth).set_value(truth)
