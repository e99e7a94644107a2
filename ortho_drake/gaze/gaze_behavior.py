"""How a simulated participant looks: the fixation/saccade/blink process of their eyes.

``GazeBehavior`` is a plain class, evaluated at the headset's sample instants
(``EyeTrackerConfig.rate``) by the participant's Drake system
``systems/participant/surgeon_gaze.py``. It gives the truth: where the eye is, how the head is
turned, where the eye really looks. What the headset then reports (its accuracy and precision
errors) is the station's eye-tracker model,
``systems/station/eye_tracker.py``.

Behaviour (``GazeBehaviorConfig``; numbers from the eye-movement literature: fixations
~150-400 ms, saccades 20-80 ms with a main sequence, blinks):
- Fixations last a log-normal time (median ``fixation_median``, 350 ms by default, clipped
  to 80 ms - 2 s). While attending, each next target is a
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
  jitter (``jitter``).
- Blinks (``blink_rate``, ``blink_duration``) close the eye (the headset reports them invalid).
- The head sways a few mm (``head_sway``) and turns ``head_turn_share`` of the way toward the
  display when looking at it.

Ground truth per sample: its timestamp, class FIXATION 0 / SACCADE 1 / BLINK 2, the target's
label, and whether that target is a surgery object. A sample is SACCADE when the eye spent at
least half of the interval since the previous sample in a saccade: a velocity sample describes
that interval, so this is what a segmenter can see (at 30 Hz a short saccade falls between two
samples and shows in one; the slow tail of a saccade that ends just after a sample does not).

Random parts come from a numpy Generator seeded with ``seed``, so the same seed gives the same
gaze.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from ortho_drake.config.scenario import Scenario
from ortho_drake.gaze.sample import sample_period
from ortho_drake.gaze.scene import SURGERY_LABELS, GazeScene, is_surgery, label_id

TRUTH_FIXATION, TRUTH_SACCADE, TRUTH_BLINK = 0, 1, 2
MIN_SACCADE = 2.0  # deg: smaller gaze shifts are kept within the fixation
_OFFTASK = ("table", "haptic_device", "wall")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u x v for 3-vectors, with numpy's operations in numpy's order (``np.cross`` costs more
    than the rest of a gaze sample)."""
    u0, u1, u2 = u.tolist()
    v0, v1, v2 = v.tolist()
    return np.array([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0])


_Z, _X = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])


def perturb(d: np.ndarray, a: float, b: float) -> np.ndarray:
    """The unit vector d turned by small angles a, b (rad) about two axes normal to it."""
    e1 = _unit(_cross(d, _Z) if abs(d[2]) < 0.9 else _cross(d, _X))
    e2 = _cross(d, e1)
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
    """The generative gaze model; ``sample(t, distracted, x_Th)`` advances it to time t."""

    def __init__(self, scenario: Scenario, scene: GazeScene, seed: int):
        self.s = scenario
        self.scene = scene
        self.k_scale = scene.geometry.k_scale
        self.plan_length = scene.geometry.plan_length
        self.rng = np.random.default_rng(seed)
        g = scenario.gaze
        self.mean_fix = g.fixation_median * math.exp(g.fixation_log_sd**2 / 2)
        self.eye0 = np.asarray(scenario.scene.p_R_eye, dtype=float)
        self.R_head0 = RollPitchYaw(scenario.scene.rpy_R_head).ToRotationMatrix()
        self.sway_phase = self.rng.uniform(0, 2 * math.pi, 3)
        self.head_yaw = 0.0
        self.head_pitch = 0.0
        self.t_prev: float | None = None
        self.x_Th = np.zeros(3)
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
        k = self.k_scale
        if label == "vertebra":
            # Around the drilling site: entry, pedicle and the path into the body.
            return scene.X_RTh @ np.array([rng.normal(0, 0.006 * k), rng.normal(0, 0.006 * k),
                                           rng.uniform(-0.003, 0.035) * k])
        if label == "path":
            return scene.X_RTh @ np.array([0.0, 0.0, rng.uniform(0.0, self.plan_length) * k])
        if label == "drill":
            return scene.X_R_drill(self.x_Th) @ np.array([0.0, 0.0, -rng.uniform(0.0, 0.06 * k)])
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
        """A point on the object's surface that the eye can see: the first of up to 20
        candidates whose ray hits the object, else a 21st candidate."""
        eye = self.eye(t)
        want = label_id(label)
        point = self._candidate(label)
        hit, hit_label = self.scene.cast(eye, point - eye, self.x_Th)
        if hit is not None and hit_label == want:
            return hit
        # The other 19 rays in one Embree call (cast one by one they took up to 8 ms of a
        # 1 kHz hardware loop's tick). The random stream stays that of drawing candidates until
        # one is seen: rewound, and only the candidates up to the seen one drawn again.
        start = self.rng.bit_generator.state
        points = np.array([self._candidate(label) for _ in range(20)])
        seen = np.flatnonzero(self.scene.labels_hit(eye, points[:19] - eye, self.x_Th) == want)
        if seen.size == 0:
            return points[19]
        self.rng.bit_generator.state = start
        for _ in range(seen[0] + 1):
            self._candidate(label)
        hit, _ = self.scene.cast(eye, points[seen[0]] - eye, self.x_Th)
        return hit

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

    def sample(self, t: float, distracted: bool, x_Th) -> tuple[np.ndarray, np.ndarray]:
        """The eye state (``EYE_STATE_SIZE``, gaze/sample.py) and the truth [t, class,
        target label, on surgery] at time t."""
        self.x_Th = np.asarray(x_Th, dtype=float)
        dt = 0.0 if self.t_prev is None else t - self.t_prev
        self._advance_events(t, distracted)
        period = sample_period(self.s.eye_tracker.rate)
        if t >= self.blink_end and self.rng.random() < self.s.gaze.blink_rate * period:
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
        if self.sacc is None:
            jit = math.radians(self.s.gaze.jitter)
            d = perturb(d, self.rng.normal(0, jit), self.rng.normal(0, jit))
        R_head = self._head(d, target.label == label_id("display"), dt)
        self.t_prev = t
        q = R_head.ToQuaternion()
        state = np.concatenate([[t, 0.0 if blink else 1.0], eye,
                                [q.w(), q.x(), q.y(), q.z()], d])
        cls = TRUTH_BLINK if blink else (TRUTH_SACCADE if saccade else TRUTH_FIXATION)
        return state, np.array([t, cls, target.label, float(is_surgery(target.label))])

    def _head(self, d: np.ndarray, at_display: bool, dt: float) -> RotationMatrix:
        share = self.s.gaze.head_turn_share if at_display else 0.0
        yaw_t = share * math.atan2(-d[0], d[1])
        pitch_t = share * math.asin(max(-1.0, min(1.0, d[2])))
        k = 1.0 - math.exp(-dt / 0.3) if dt > 0 else 0.0
        self.head_yaw += k * (yaw_t - self.head_yaw)
        self.head_pitch += k * (pitch_t - self.head_pitch)
        return RollPitchYaw(self.head_pitch, 0.0, self.head_yaw).ToRotationMatrix() @ self.R_head0
