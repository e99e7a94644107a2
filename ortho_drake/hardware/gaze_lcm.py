"""The headset's gaze over LCM: ``lcmt_gaze_sample`` messages (``lcmtypes/lcmt_gaze_sample.lcm``)
to the station's ``gaze.sample`` port.

``GazeLcmReceiver`` reads the subscribed messages (raw bytes, ``raw_lcm.py``) every ``period``
and holds the newest good one as a ``gaze.sample`` vector (``gaze/sample.py``): the
headset's own timestamp, so the segmenter follows the headset's clock as with the simulated one.
A message that does not decode, or whose sample is marked valid but has a non-finite or
zero-length quaternion or direction, or non-finite positions, is counted as bad and dropped (the
ray caster would otherwise stop the loop); so is one whose timestamp does not increase.
``status`` = [age (s since the newest good sample arrived), good, bad, 0, 0] (the last two,
uncalibrated and unlocated, are what hl2ss's stream says and an LCM message does not:
``hardware/hl2ss_eet.py``). Before the first sample the port holds the placeholder (invalid,
stamped -1 s).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ortho_drake.gaze.sample import placeholder_sample, sample_ray
from ortho_drake.hardware.clock import Clock, WallClock
from ortho_drake.hardware.lcmtypes.ortho_drake_lcm import lcmt_gaze_sample
from ortho_drake.hardware.raw_lcm import DECODE_ERRORS, RawLcmMessage


def gaze_message(sample: np.ndarray, utime: int = 0) -> lcmt_gaze_sample:
    """The message for a ``gaze.sample`` vector (what the headset's app sends)."""
    message = lcmt_gaze_sample()
    message.utime = int(utime)
    message.timestamp = float(sample[0])
    message.valid = bool(sample[1] > 0.5)
    message.head_position = [float(v) for v in sample[2:5]]
    message.head_orientation = [float(v) for v in sample[5:9]]
    message.eye_origin = [float(v) for v in sample[9:12]]
    message.gaze_direction = [float(v) for v in sample[12:15]]
    return message


def decode_gaze(data: bytes) -> np.ndarray | None:
    """The ``gaze.sample`` vector of a message, or None if it is not a usable one."""
    try:
        m = lcmt_gaze_sample.decode(data)
    except DECODE_ERRORS:
        return None
    sample = np.array([m.timestamp, 1.0 if m.valid else 0.0, *m.head_position,
                       *m.head_orientation, *m.eye_origin, *m.gaze_direction], dtype=float)
    if not math.isfinite(sample[0]):
        return None
    if m.valid:
        try:
            sample_ray(sample)
        except ValueError:
            return None
    return sample


class GazeLcmReceiver(LeafSystem):
    """Input ``gaze_message`` (RawLcmMessage of ``lcmt_gaze_sample``). State outputs ``sample``
    (15, ``gaze/sample.py``) and ``status`` (5: age s, good, bad, 0, 0), aged on ``clock``
    (default the wall clock, ``hardware/clock.py``)."""

    def __init__(self, period: float, clock: Clock | None = None):
        super().__init__()
        self.clock = clock or WallClock()
        self._message = self.DeclareAbstractInputPort("gaze_message",
                                                      AbstractValue.Make(RawLcmMessage()))
        self._sample = self.DeclareDiscreteState(placeholder_sample())
        self._status = self.DeclareDiscreteState(np.array([math.inf, 0.0, 0.0, 0.0, 0.0]))
        self._seen = self.DeclareDiscreteState(np.array([0.0, -math.inf]))  # serial, arrived
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclareStateOutputPort("sample", self._sample)
        self.DeclareStateOutputPort("status", self._status)

    def _poll(self, context, discrete_state):
        message = self._message.Eval(context)
        serial, arrived = context.get_discrete_state(self._seen).value()
        _, good, bad, _, _ = context.get_discrete_state(self._status).value()
        t = self.clock.now(context)
        if message.serial != serial:
            serial = message.serial
            sample = decode_gaze(message.data)
            last = context.get_discrete_state(self._sample).value()[0]
            if sample is None or not sample[0] > last:
                bad += 1
            else:
                good, arrived = good + 1, self.clock.received(message, context)
                discrete_state.set_value(self._sample, sample)
        discrete_state.set_value(self._seen, [serial, arrived])
        discrete_state.set_value(self._status, [t - arrived, good, bad, 0.0, 0.0])
